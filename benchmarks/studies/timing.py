"""The timing both studies' tables use: a jitted call's first run (compile included) and its best of
`repeats` further runs."""

import time

import jax


def first_and_best(f, args: tuple, repeats: int) -> tuple[float, float]:
    """Seconds of the first `f(*args)` (with compilation) and the fastest of `repeats` more."""
    t0 = time.perf_counter()
    jax.block_until_ready(f(*args))
    first = time.perf_counter() - t0
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(f(*args))
        best = min(best, time.perf_counter() - t0)
    return first, best

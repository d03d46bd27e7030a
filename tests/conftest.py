"""Test-session settings, applied before any test touches JAX.

- The library's XLA flags (see jaxrl_ag/_xla_flags.py).
- XLA compiles without its expensive optimisation passes (`JAX_DISABLE_MOST_OPTIMIZATIONS`, unless the
  environment sets it): most tests compile far longer than they run, and on a 2-core CPU this takes about a
  fifth off the suite. Tests marked `optimized` run with the full passes: those that run long (learning
  curves, thousands of rays), and those that compare bits with a run outside this process's choice (jitted
  against eager, a stored result), since the passes may fuse float32 arithmetic in another order. The
  setting reaches subprocesses (notebooks, multi-device runs) through the environment.
- JAX's persistent compilation cache in `.pytest_cache/jax-compilation` (or `$JAXRL_AG_TEST_CACHE`): many
  tests build the same programs (an env's step at one batch shape, a training loop cut into chunks for a
  resume) and would otherwise compile each again. Entries are keyed by the program and the JAX version, so
  a stale entry is never used; the xdist workers share it.
"""

import os

os.environ.setdefault("JAX_DISABLE_MOST_OPTIMIZATIONS", "1")

import jax  # noqa: E402
import pytest  # noqa: E402

from jaxrl_ag import _xla_flags  # noqa: E402

_xla_flags.apply()

_CACHE = os.environ.get("JAXRL_AG_TEST_CACHE",
                        os.path.join(os.path.dirname(__file__), "..", ".pytest_cache", "jax-compilation"))
if _CACHE:
    jax.config.update("jax_compilation_cache_dir", os.path.abspath(_CACHE))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)


_FLAG = "jax_disable_most_optimizations"


def _set_optimizations(disabled: bool) -> None:
    # The flag is read when a program is compiled and is not part of jit's in-memory cache key: clear
    # those caches so that no program compiled under the other setting is reused.
    jax.config.update(_FLAG, disabled)
    os.environ["JAX_DISABLE_MOST_OPTIMIZATIONS"] = "1" if disabled else "0"
    jax.clear_caches()


@pytest.fixture(autouse=True)
def _optimized_when_marked(request):
    if not (request.node.get_closest_marker("optimized") and jax.config.read(_FLAG)):
        yield
        return
    _set_optimizations(False)
    try:
        yield
    finally:
        _set_optimizations(True)


def pytest_collection_modifyitems(config, items):
    """Keep the tests that share a module-scoped fixture on one xdist worker (`--dist loadgroup`), so that
    an expensive fixture (a learning run, a subprocess with 8 devices) is built once, not once a worker."""
    for item in items:
        defs = getattr(item, "_fixtureinfo", None)
        if defs is None:
            continue
        if any(d and d[-1].scope == "module" for d in defs.name2fixturedefs.values()):
            item.add_marker(pytest.mark.xdist_group(item.module.__name__))

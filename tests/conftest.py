"""Test-session settings, applied before any test touches JAX.

- The library's XLA flags (see jaxrl_ag/_xla_flags.py).
- XLA compiles without its expensive optimisation passes (`JAX_DISABLE_MOST_OPTIMIZATIONS`, unless the
  environment sets it): most tests compile far longer than they run, and on a 2-core CPU this takes about a
  fifth off the suite. With it, XLA:CPU emits fused loops with its plain loop emitters rather than its
  fusion emitters (the DebugOptions field `xla_cpu_use_fusion_emitters = false`, unless `XLA_FLAGS` names
  the option), which roughly halves the compile time of the larger programs (the greenhouse's 48 h
  schedule test). Both reach subprocesses (multi-device and multi-process runs) through the environment;
  neither changes what users get: the library sets neither.
- Tests marked `optimized` compile as users' programs do, with XLA's defaults (full passes, fusion
  emitters): those that run long (learning curves, thousands of rays), and those that assert bit identity
  between two programs or two places of one program (jitted against eager, a batched step against a
  vmapped one, a resumed run against the uncut one, a stored hash, s' in the replay against the next
  observation acted on). The library guarantees those identities under XLA's defaults; the loop emitters
  duplicate and order float32 arithmetic otherwise and break them by an ulp, so those tests are exempt
  rather than loosened. A module fixture is built before its test's marker applies: one whose program
  carries such an identity passes `xla_cpu_use_fusion_emitters=True` as its compiler option.
- JAX's persistent compilation cache in `.pytest_cache/jax-compilation` (or `$JAXRL_AG_TEST_CACHE`): many
  tests build the same programs (an env's step at one batch shape, a training loop cut into chunks for a
  resume) and would otherwise compile each again. Entries are keyed by the program, its compile options,
  `XLA_FLAGS` and the JAX version, so a stale entry is never used; the xdist workers share it.
"""

import os

os.environ.setdefault("JAX_DISABLE_MOST_OPTIMIZATIONS", "1")

import jax  # noqa: E402
import pytest  # noqa: E402
from jax._src import compiler  # noqa: E402

from jaxrl_ag import _xla_flags  # noqa: E402

_xla_flags.apply()

_FLAG = "jax_disable_most_optimizations"
_EMITTERS = "--xla_cpu_use_fusion_emitters=false"
_ADDED = "JAXRL_AG_TEST_ADDED_XLA_FLAG"  # set where this file added _EMITTERS (xdist's workers inherit it)
if os.environ.get(_ADDED) == "1":
    os.environ["XLA_FLAGS"] = " ".join(f for f in os.environ.get("XLA_FLAGS", "").split() if f != _EMITTERS)
# Ours to switch only if the environment did not name the option itself.
_OWN_EMITTERS = jax.config.read(_FLAG) and "--xla_cpu_use_fusion_emitters" not in os.environ.get("XLA_FLAGS", "")
# XLA reads XLA_FLAGS once a process, at its first compile (here), and parts of XLA:CPU read the flag
# rather than a program's options: in this process the option is set per compile (below), so that an
# `optimized` test compiles exactly as with XLA's defaults; subprocesses get it through XLA_FLAGS.
jax.jit(lambda x: x + 1)(0).block_until_ready()
if _OWN_EMITTERS:
    os.environ["XLA_FLAGS"] = f"{os.environ.get('XLA_FLAGS', '')} {_EMITTERS}".strip()
    os.environ[_ADDED] = "1"

_CACHE = os.environ.get("JAXRL_AG_TEST_CACHE",
                        os.path.join(os.path.dirname(__file__), "..", ".pytest_cache", "jax-compilation"))
if _CACHE:
    jax.config.update("jax_compilation_cache_dir", os.path.abspath(_CACHE))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)


_get_compile_options = compiler.get_compile_options


def _get_compile_options_for_tests(*args, env_options_overrides=None, **kwargs):
    # The loop emitters for every compile of this process outside `optimized` tests (a test's own
    # compiler_options still win).
    if _OWN_EMITTERS and jax.config.read(_FLAG):
        env_options_overrides = {"xla_cpu_use_fusion_emitters": False, **(env_options_overrides or {})}
    return _get_compile_options(*args, env_options_overrides=env_options_overrides, **kwargs)


compiler.get_compile_options = _get_compile_options_for_tests


def _set_optimizations(disabled: bool) -> None:
    # The flag is read when a program is compiled and is not part of jit's in-memory cache key: clear
    # those caches so that no program compiled under the other setting is reused.
    jax.config.update(_FLAG, disabled)
    os.environ["JAX_DISABLE_MOST_OPTIMIZATIONS"] = "1" if disabled else "0"
    if _OWN_EMITTERS:
        flags = os.environ.get("XLA_FLAGS", "").replace(_EMITTERS, "").split()
        os.environ["XLA_FLAGS"] = " ".join(flags + [_EMITTERS] if disabled else flags)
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

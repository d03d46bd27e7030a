"""Test-session settings, applied before any test touches JAX.

- The library's XLA flags (see jaxrl_ag/_xla_flags.py).
- XLA compiles without its expensive optimisation passes (`JAX_DISABLE_MOST_OPTIMIZATIONS`, unless the
  environment sets it): most tests compile far longer than they run, and on a 2-core CPU this takes about a
  fifth off the suite. With it, XLA:CPU emits its fused loops with the plain loop emitters rather than the
  fusion emitters (`--xla_cpu_use_fusion_emitters=false` in `XLA_FLAGS`, unless `XLA_FLAGS` already names
  the option), which halves the compile time of the larger programs. Both settings reach subprocesses
  (notebooks, multi-device runs) through the environment, and neither changes what users get: the library
  sets neither.
- Tests marked `optimized` run as users' programs compile, with XLA's defaults (full passes, fusion
  emitters): those that run long (learning curves, thousands of rays), and those that compare bits between
  two programs compiled apart (jitted against eager, a resumed run against an uncut one, a stored result).
  The library guarantees those identities under XLA's defaults; the settings above may fuse or order
  float32 arithmetic differently in two programs and so break them by an ulp.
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
# Ours to switch only if the environment did not name the option itself.
_OWN_EMITTERS = jax.config.read(_FLAG) and "--xla_cpu_use_fusion_emitters" not in os.environ.get("XLA_FLAGS", "")
if _OWN_EMITTERS:
    os.environ["XLA_FLAGS"] = f"{os.environ.get('XLA_FLAGS', '')} {_EMITTERS}".strip()

_CACHE = os.environ.get("JAXRL_AG_TEST_CACHE",
                        os.path.join(os.path.dirname(__file__), "..", ".pytest_cache", "jax-compilation"))
if _CACHE:
    jax.config.update("jax_compilation_cache_dir", os.path.abspath(_CACHE))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)


_get_compile_options = compiler.get_compile_options


def _get_compile_options_for_tests(*args, env_options_overrides=None, **kwargs):
    # XLA reads XLA_FLAGS once per process, so an `optimized` test switches the fusion emitters back on
    # per compile (a user's own compiler_options still win).
    if _OWN_EMITTERS and not jax.config.read(_FLAG):
        env_options_overrides = {"xla_cpu_use_fusion_emitters": True, **(env_options_overrides or {})}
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

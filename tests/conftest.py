"""Test-session settings, applied before any test touches JAX.

- The library's XLA flags (see jaxrl_ag/_xla_flags.py).
- JAX's persistent compilation cache in `.pytest_cache/jax-compilation` (or `$JAXRL_AG_TEST_CACHE`): many
  tests build the same programs (an env's step at one batch shape, a training loop cut into chunks for a
  resume) and would otherwise compile each again. Entries are keyed by the program and the JAX version, so
  a stale entry is never used; the xdist workers share it.
"""

import os

import jax

from jaxrl_ag import _xla_flags

_xla_flags.apply()

_CACHE = os.environ.get("JAXRL_AG_TEST_CACHE",
                        os.path.join(os.path.dirname(__file__), "..", ".pytest_cache", "jax-compilation"))
if _CACHE:
    jax.config.update("jax_compilation_cache_dir", os.path.abspath(_CACHE))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)


def pytest_collection_modifyitems(config, items):
    """Keep the tests that share a module-scoped fixture on one xdist worker (`--dist loadgroup`), so that
    an expensive fixture (a learning run, a subprocess with 8 devices) is built once, not once a worker."""
    import pytest

    for item in items:
        defs = getattr(item, "_fixtureinfo", None)
        if defs is None:
            continue
        if any(d and d[-1].scope == "module" for d in defs.name2fixturedefs.values()):
            item.add_marker(pytest.mark.xdist_group(item.module.__name__))

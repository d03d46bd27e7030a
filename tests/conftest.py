"""Test-session settings: the library's XLA flags before any test touches JAX (see jaxrl_ag/_xla_flags.py)."""

from jaxrl_ag import _xla_flags

_xla_flags.apply()

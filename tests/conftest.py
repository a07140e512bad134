"""Test-session settings: a persistent JAX compilation cache shared by the xdist workers and the
subprocesses tests start, so a program compiled by one test loads from disk in the next (the
tests' quick pipeline runs compile the same PPO programs many times). ``RBIL_TEST_JAX_CACHE``
names the folder (default: ``rbil_jax_test_cache`` in the system's temporary folder); ``off``
disables it."""

from __future__ import annotations

import os
import tempfile

import jax

_CACHE = os.environ.get("RBIL_TEST_JAX_CACHE",
                        os.path.join(tempfile.gettempdir(), "rbil_jax_test_cache"))
if _CACHE != "off":
    os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", _CACHE)  # for test subprocesses
    os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0")
    jax.config.update("jax_compilation_cache_dir", _CACHE)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0)

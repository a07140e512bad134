"""Test-session settings: a persistent JAX compilation cache shared by the xdist workers and the
subprocesses tests start, so a program compiled by one test loads from disk in the next (the
tests' quick pipeline runs compile the same PPO programs many times). ``RBIL_TEST_JAX_CACHE``
names the folder (default: ``rbil_jax_test_cache`` in the system's temporary folder); ``off``
disables it.

The session also asks XLA for its cheapest CPU code generation (``benchmarks.common
.SMOKE_XLA_FLAGS``: no backend optimisation, no expensive LLVM passes), for the tests and the
subprocesses they start: the suite's cost is compiling, not running, and this about halves a
compile. ``RBIL_TEST_FAST_XLA=0`` keeps XLA's defaults."""

from __future__ import annotations

import os
import sys
import tempfile
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks/ is not installed
from benchmarks.common import SMOKE_XLA_FLAGS  # noqa: E402 - stdlib only, no jax

if os.environ.get("RBIL_TEST_FAST_XLA", "1") != "0" and SMOKE_XLA_FLAGS not in os.environ.get(
        "XLA_FLAGS", ""):  # before jax starts its backend
    os.environ["XLA_FLAGS"] = f"{os.environ.get('XLA_FLAGS', '')} {SMOKE_XLA_FLAGS}".strip()

import jax  # noqa: E402

_CACHE = os.environ.get("RBIL_TEST_JAX_CACHE",
                        os.path.join(tempfile.gettempdir(), "rbil_jax_test_cache"))
if _CACHE == "off":
    os.environ.setdefault("RBIL_COMPILE_CACHE", "off")  # the CLI's own cache stays off too
else:
    os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", _CACHE)  # for test subprocesses
    os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0")
    jax.config.update("jax_compilation_cache_dir", _CACHE)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0)


@pytest.fixture
def crashing_learner(monkeypatch):
    """``stages.train_learner`` replaced by a simulated crash; returns the real one (for the
    resume that follows)."""
    from rbil_jax.pipeline import stages

    real = stages.train_learner

    def crash(*args, **kwargs):
        raise RuntimeError("simulated crash in the learner stage")

    monkeypatch.setattr(stages, "train_learner", crash)
    return real


@pytest.fixture
def line_game():
    """The toy ``line`` game (``test_games.line_game``) registered for one test; yields its
    name."""
    from test_games import line_game

    from rbil_jax.pipeline import games

    games.register_game(line_game())
    yield "line"
    games._GAMES.pop("line", None)

"""rbil_jax: imitation learning over heterogeneous agents with Restraining Bolts, in JAX.

The public API is importable from the top level; submodules are imported lazily so that
``import rbil_jax`` stays cheap.
"""

from __future__ import annotations

import importlib
from typing import Any

__version__ = "0.1.0"

# public name -> module that defines it (one obvious home per concept)
_LAZY: dict[str, str] = {
    # automata core
    "DFA": "rbil_jax.automata.dfa",
    "symbol": "rbil_jax.automata.dfa",
    "minimize": "rbil_jax.automata.dfa",
    "equivalent": "rbil_jax.automata.dfa",
    "product": "rbil_jax.automata.dfa",
    "intersection": "rbil_jax.automata.dfa",
    "union": "rbil_jax.automata.dfa",
    "complement": "rbil_jax.automata.dfa",
    "distance_to_accept": "rbil_jax.automata.dfa",
    "ignore_failures": "rbil_jax.automata.dfa",
    "is_sink": "rbil_jax.automata.dfa",
    "stop_at_accept": "rbil_jax.automata.dfa",
    "compile_ltlf": "rbil_jax.automata.logic",
    "compile_ldlf": "rbil_jax.automata.logic",
    # traces and DFA learning
    "TraceSet": "rbil_jax.automata.traces",
    "learn_dfa": "rbil_jax.automata.learn",
    "dfa_report": "rbil_jax.automata.learn",
    # environments
    "make": "rbil_jax.envs.base",
    "registered_envs": "rbil_jax.envs.base",
    "LogWrapper": "rbil_jax.envs.wrappers",
    # bolt and PPO
    "RestrainingBolt": "rbil_jax.bolt",
    "BoltWrapper": "rbil_jax.bolt",
    "PPOConfig": "rbil_jax.learners.ppo",
    "make_train": "rbil_jax.learners.ppo",
    "PRESETS": "rbil_jax.learners.presets",
    # pipeline
    "imitate": "rbil_jax.pipeline.run",
    "ImitationConfig": "rbil_jax.pipeline.config",
    "evaluate": "rbil_jax.pipeline.rollout",
    "sweep": "rbil_jax.pipeline.sweep",
}

__all__ = sorted(_LAZY) + ["__version__"]


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'rbil_jax' has no attribute {name!r}")


def __dir__() -> list[str]:
    return __all__

"""The learners an agent of the pipeline can use, by name: the one home of the choice.

Each learner is one module of :mod:`rbil_jax.learners` with the same shape,
``make_train(config, env, params) -> Trainer`` (:class:`rbil_jax.learners.ppo.Trainer`), its
config a frozen dataclass with ``total_timesteps``, ``num_updates``, ``env_steps``, ``gamma``
and ``replace``:

- ``"ppo"``: PPO over the bolted observation (:mod:`rbil_jax.learners.ppo`);
- ``"sarsa_lambda"``: tabular Sarsa(lambda), the original code's learner
  (:mod:`rbil_jax.learners.sarsa_lambda`);
- ``"q_crm"``: tabular Q-learning with counterfactual updates over the bolt's DFA states
  (:mod:`rbil_jax.learners.q_crm`);
- ``"dqn_crm"``: DQN with the same counterfactual updates, for feature spaces too large for a
  table (:mod:`rbil_jax.learners.dqn_crm`);
- ``"rmax_crm"``: the same counterfactual updates by value iteration on a learned model of a
  deterministic env, exploring by optimism (:mod:`rbil_jax.learners.rmax_crm`).

The tabular learners (:data:`TABULAR`) need the env's tabular protocol (``tabular_size``,
``tabular_index(obs)``, :mod:`rbil_jax.envs.base`).
"""

from __future__ import annotations

import importlib
from typing import Any

#: every learner's name (``ImitationConfig.expert_algo`` / ``learner_algo``, the CLI's
#: ``--expert-algo`` / ``--learner-algo``)
ALGOS = ("ppo", "sarsa_lambda", "q_crm", "dqn_crm", "rmax_crm")
#: the learners over a table, which need the env's tabular protocol
TABULAR = ("sarsa_lambda", "q_crm", "rmax_crm")


def check_algo(algo: str, what: str = "learner") -> None:
    """Raise ``ValueError`` unless ``algo`` is one of :data:`ALGOS` (``what`` names the
    option in the message)."""
    if algo not in ALGOS:
        raise ValueError(f"unknown {what} {algo!r}; valid: {list(ALGOS)}")


def has_tabular(env: Any) -> bool:
    """Whether ``env`` has the tabular protocol (``tabular_index``, ``tabular_size``)."""
    return hasattr(env, "tabular_index") and hasattr(env, "tabular_size")


def check_env(algo: str, env: Any, env_name: str) -> None:
    """Raise ``ValueError`` when ``algo`` is tabular and ``env`` lacks the tabular protocol."""
    if algo in TABULAR and not has_tabular(env):
        raise ValueError(f"learner {algo!r} is tabular and needs the env's tabular_index / "
                         f"tabular_size, which {env_name!r} has not; use one of "
                         f"{[a for a in ALGOS if a not in TABULAR]}")


def make_train(algo: str, config: Any, env: Any, params: Any = None) -> Any:
    """``algo``'s ``make_train(config, env, params)``: its trainer.

    Raises:
      ValueError: an unknown ``algo``, or what the learner's ``make_train`` raises.
    """
    check_algo(algo)
    return importlib.import_module(f"rbil_jax.learners.{algo}").make_train(config, env, params)

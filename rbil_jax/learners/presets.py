"""Learner presets per env (PPO's, and the value-based learners'), and overrides applied to
them: the one home of every learner's configuration per env.

Chosen with the pipeline's bolt (progress shaping, goal reward 30, terminate on accept),
judged by the true DFA; ``benchmarks/presets.py`` measures each preset and the ablation of the
variant-B pieces (per-DFA-state heads, the uniform term), figures in ``benchmarks/RESULTS.md``.
``total_timesteps`` is a maximum: the pipeline stops earlier once training success stops
rising (:class:`rbil_jax.pipeline.training.Budget`), so one preset serves every task of a
game's family.

The variant-B learners (turning robots, a ball) need both pieces, and so do the experts on
the longer tasks of their families (Sapientino's sequences of 4 to 7 colours: with one
shared head the expert learns never to beep). The Minecraft learner needs a novelty bonus
to find its longer plans (without it, it stops after the first few items); breakout-ball
needs one too, and precise aiming (a small entropy bonus and uniform term, a polishing
phase). The Sapientino robot's polishing phase starts where its training success plateaus
(the budget's rule), as on the seven-colour sequence, where the regularised policy swung
between 0.4 and 0.9 while its greedy policy always succeeded.

The value-based learners' presets (:data:`LEARNER_PRESETS`, by learner, then env): Sarsa(lambda)
takes the original code's ``*_config.yaml`` per variant (``nb_steps`` as ``total_timesteps``,
``alpha``, ``lambda_``, ``gamma``, epsilon from 1.0 for experts and 0.8 for learners down to
``min_eps`` over ``nb_exploration_steps`` visits, its test policy's epsilon); Q-learning with
counterfactual updates keeps those budgets with Toro Icarte's exploration (constant 0.1,
random ties) where it is enough; ``"craft"`` is his craft setting (``gamma`` 0.9, epsilon
0.1, ``q_init`` 2, 2M steps) with ``lr`` 1 instead of his 0.5: the craft world is
deterministic, and on map M0, which ``benchmarks/craft_crm.py`` leaves out, it halved the
steps to his CRM's final level. :func:`learner_preset` looks a learner's preset up.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from rbil_jax.learners.dqn_crm import DQNCRMConfig
from rbil_jax.learners.networks import Network
from rbil_jax.learners.novelty import Novelty
from rbil_jax.learners.ppo import Polish, PPOConfig
from rbil_jax.learners.q_crm import QCRMConfig
from rbil_jax.learners.registry import check_algo
from rbil_jax.learners.rmax_crm import RMaxCRMConfig
from rbil_jax.learners.sarsa_lambda import SarsaLambdaConfig

_HEADS = Network(hidden_sizes=(128, 128), dfa_heads=True)


def _grid(**kw: Any) -> PPOConfig:
    return PPOConfig(num_envs=128, num_steps=64, lr=1e-3, **kw)


PRESETS: dict[str, PPOConfig] = {
    "default": PPOConfig(),
    "sapientino-omni": _grid(total_timesteps=4_000_000, ent_coef=0.05, network=_HEADS,
                             uniform_coef=0.03),
    "sapientino-diff": _grid(total_timesteps=8_000_000, ent_coef=0.05, network=_HEADS,
                             uniform_coef=0.03, polish=Polish(share=0.1)),
    "minecraft-teleport": _grid(total_timesteps=2_000_000, ent_coef=0.03, network=_HEADS,
                                uniform_coef=0.03),
    "minecraft-diff": _grid(total_timesteps=10_000_000, ent_coef=0.05, network=_HEADS,
                            uniform_coef=0.03, novelty=Novelty(coef=1.0)),
    "breakout-bullets": _grid(total_timesteps=4_000_000, ent_coef=0.03, network=_HEADS,
                              uniform_coef=0.03),
    "breakout-ball": _grid(total_timesteps=20_000_000, ent_coef=0.003, network=_HEADS,
                           uniform_coef=0.01, polish=Polish(share=0.2),
                           novelty=Novelty(coef=4.0)),
}

_PIECES = {"network": Network, "polish": Polish, "novelty": Novelty}


def _sarsa(steps: int, gamma: float, lam: float, eps_start: float, eps_end: float,
           eps_steps: int, **kw: Any) -> SarsaLambdaConfig:
    return SarsaLambdaConfig(num_envs=8, num_steps=32, total_timesteps=steps, gamma=gamma,
                             lr=0.1, lam=lam, eps_start=eps_start, eps_end=eps_end,
                             eps_steps=eps_steps, **kw)


def _crm(steps: int, **kw: Any) -> QCRMConfig:
    return QCRMConfig(num_envs=8, num_steps=32, total_timesteps=steps, **kw)


#: the value-based learners' presets: learner -> env -> config (``"default"`` for the others)
LEARNER_PRESETS: dict[str, dict[str, Any]] = {
    "sarsa_lambda": {
        "default": SarsaLambdaConfig(),
        "sapientino-omni": _sarsa(75_000, 0.99, 0.05, 1.0, 0.05, 10_000),
        "sapientino-diff": _sarsa(75_000, 0.9, 0.05, 0.8, 0.01, 10_000),
        "minecraft-teleport": _sarsa(30_000, 0.99, 0.0, 1.0, 0.1, 3_000),
        "minecraft-diff": _sarsa(100_000, 0.99, 0.05, 0.8, 0.1, 15_000),
        "breakout-bullets": _sarsa(75_000, 0.99, 0.0, 1.0, 0.01, 10_000, eval_epsilon=0.01),
        "breakout-ball": _sarsa(75_000, 0.99, 0.99, 0.8, 0.01, 10_000, eval_epsilon=0.001),
    },
    "q_crm": {
        "default": QCRMConfig(),
        "sapientino-omni": _crm(75_000),
        "sapientino-diff": _crm(75_000, gamma=0.9),
        "minecraft-teleport": _crm(30_000),
        "minecraft-diff": _crm(100_000),
        # a smaller step and horizon than the grid games': the paddle is all the table sees,
        # so at lr 0.5 the frozen greedy table loops where online learning had moved on
        "breakout-bullets": _crm(75_000, gamma=0.95, lr=0.05, eps_start=1.0, eps_end=0.01,
                                 eps_steps=10_000, eval_epsilon=0.01),
        "breakout-ball": _crm(75_000, eps_start=0.8, eps_end=0.01, eps_steps=10_000,
                              eval_epsilon=0.001),
        "craft": QCRMConfig(num_envs=16, num_steps=64, total_timesteps=2_000_000, gamma=0.9,
                            lr=1.0, eps_start=0.1, eps_end=0.1, q_init=2.0),
    },
    "dqn_crm": {"default": DQNCRMConfig()},
    "rmax_crm": {"default": RMaxCRMConfig()},
}


def preset(env_name: str) -> PPOConfig:
    """The PPO preset of ``env_name`` (``PRESETS["default"]`` for an env without one)."""
    return PRESETS.get(env_name, PRESETS["default"])


def learner_preset(learner: str, env_name: str) -> Any:
    """The preset config of ``learner`` (one of :data:`rbil_jax.learners.registry.ALGOS`:
    ``"ppo"`` or a key of :data:`LEARNER_PRESETS`) for ``env_name`` (the learner's
    ``"default"`` for an env without one).

    Raises:
      ValueError: an unknown learner (the valid ones named).
    """
    check_algo(learner)
    if learner == "ppo":
        return preset(env_name)
    table = LEARNER_PRESETS[learner]
    return table.get(env_name, table["default"])


def with_overrides(config: Any, overrides: dict[str, Any]) -> Any:
    """``config`` (any learner's config) with ``overrides`` applied: top-level fields by name;
    for PPO, a dict for a piece (``network``, ``polish``, ``novelty``) updates that piece's
    fields (creating it when the config has none); ``None`` for ``polish`` or ``novelty``
    removes it. Lists become tuples (JSON round trips).

    Raises:
      ValueError: an unknown field (the valid ones named) or a bad value.
    """
    label = "PPO" if isinstance(config, PPOConfig) else type(config).__name__
    fields = {f.name for f in dataclasses.fields(config)}
    bad = sorted(set(overrides) - fields)
    if bad:
        raise ValueError(f"unknown {label} option(s) {bad}; valid: {sorted(fields)}")
    changes: dict[str, Any] = {}
    for name, value in overrides.items():
        if name in _PIECES and isinstance(value, dict) and isinstance(config, PPOConfig):
            changes[name] = _piece(name, getattr(config, name), value)
        else:
            changes[name] = tuple(value) if isinstance(value, list) else value
    try:
        return config.replace(**changes)
    except TypeError as e:
        raise ValueError(f"bad {label} option: {e}") from e


def _piece(name: str, current: Any, changes: dict[str, Any]) -> Any:
    kind = _PIECES[name]
    valid = {f.name for f in dataclasses.fields(kind)}
    bad = sorted(set(changes) - valid)
    if bad:
        raise ValueError(f"unknown {name} option(s) {bad}; valid: {sorted(valid)}")
    values = {k: tuple(v) if isinstance(v, list) else v for k, v in changes.items()}
    try:
        return dataclasses.replace(current, **values) if current is not None else kind(**values)
    except TypeError as e:
        raise ValueError(f"bad {name} options {changes}: {e}") from e

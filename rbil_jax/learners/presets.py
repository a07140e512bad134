"""PPO presets per env, and overrides applied to them.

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
phase).
"""

from __future__ import annotations

import dataclasses
from typing import Any

from rbil_jax.learners.networks import Network
from rbil_jax.learners.novelty import Novelty
from rbil_jax.learners.ppo import Polish, PPOConfig

_HEADS = Network(hidden_sizes=(128, 128), dfa_heads=True)


def _grid(**kw: Any) -> PPOConfig:
    return PPOConfig(num_envs=128, num_steps=64, lr=1e-3, **kw)


PRESETS: dict[str, PPOConfig] = {
    "default": PPOConfig(),
    "sapientino-omni": _grid(total_timesteps=4_000_000, ent_coef=0.05, network=_HEADS,
                             uniform_coef=0.03),
    "sapientino-diff": _grid(total_timesteps=8_000_000, ent_coef=0.05, network=_HEADS,
                             uniform_coef=0.03),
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


def preset(env_name: str) -> PPOConfig:
    """The preset of ``env_name`` (``PRESETS["default"]`` for an env without one)."""
    return PRESETS.get(env_name, PRESETS["default"])


def with_overrides(config: PPOConfig, overrides: dict[str, Any]) -> PPOConfig:
    """``config`` with ``overrides`` applied: top-level fields by name; a dict for a piece
    (``network``, ``polish``, ``novelty``) updates that piece's fields (creating it when the
    config has none); ``None`` for ``polish`` or ``novelty`` removes it. Lists become tuples
    (JSON round trips).

    Raises:
      ValueError: an unknown field (the valid ones named) or a bad value.
    """
    fields = {f.name for f in dataclasses.fields(PPOConfig)}
    bad = sorted(set(overrides) - fields)
    if bad:
        raise ValueError(f"unknown PPO option(s) {bad}; valid: {sorted(fields)}")
    changes: dict[str, Any] = {}
    for name, value in overrides.items():
        if name in _PIECES and isinstance(value, dict):
            changes[name] = _piece(name, getattr(config, name), value)
        else:
            changes[name] = tuple(value) if isinstance(value, list) else value
    try:
        return config.replace(**changes)
    except TypeError as e:
        raise ValueError(f"bad PPO option: {e}") from e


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

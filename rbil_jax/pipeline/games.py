"""The games of the pipeline: an expert variant, a learner variant and their tasks."""

from __future__ import annotations

import dataclasses
import importlib
from typing import Any


@dataclasses.dataclass(frozen=True)
class Game:
    """A game of the paper: expert variant A, learner variant B, the module with its tasks.

    Attributes:
      name: the game's name (``rbil run NAME``).
      expert_env, learner_env: :func:`rbil_jax.make` names of the two variants.
      module: the module holding ``TASKS`` (name -> :class:`~rbil_jax.envs.base.Task`),
        ``DEFAULT_TASK``, and optionally ``TASK_MAPS`` (task -> the ``map`` it is meant for)
        and ``TASK_LEARNER_PPO`` (task -> learner ``PPOConfig`` overrides).
      defaults: the game's own values of :data:`rbil_jax.pipeline.config.LEARNING_DEFAULTS`
        fields (chosen from the configuration table of ``benchmarks/pipeline.py``).
    """

    name: str
    expert_env: str
    learner_env: str
    module: str
    defaults: dict = dataclasses.field(default_factory=dict)

    def _module(self) -> Any:
        return importlib.import_module(self.module)

    def tasks(self) -> dict[str, Any]:
        return self._module().TASKS

    def default_task(self) -> str:
        return self._module().DEFAULT_TASK

    def task_env_overrides(self, task: str) -> dict[str, Any]:
        """``make`` overrides a task needs (Minecraft's craft tasks: ``map="craft"``, the map
        whose items are their fluents); ``{}`` for the others."""
        m = getattr(self._module(), "TASK_MAPS", {}).get(task, "default")
        return {} if m == "default" else {"map": m}

    def task_learner_ppo(self, task: str) -> dict[str, Any]:
        """``PPOConfig`` overrides the learner of ``task`` needs on top of the variant-B preset
        (``{}`` for most tasks)."""
        return dict(getattr(self._module(), "TASK_LEARNER_PPO", {}).get(task, {}))


GAMES: dict[str, Game] = {
    g.name: g
    for g in (
        # L* with the closed oracle on "recover" traces learns sapientino's task exactly up to
        # acceptance; every passive learner leaves a loophole after a wrong first beep
        Game("sapientino", "sapientino-omni", "sapientino-diff", "rbil_jax.envs.sapientino",
             defaults={"algorithm": "lstar", "oracle": "closed", "trace_stop": "recover"}),
        Game("minecraft", "minecraft-teleport", "minecraft-diff", "rbil_jax.envs.minecraft"),
        Game("breakout", "breakout-bullets", "breakout-ball", "rbil_jax.envs.breakout"),
    )
}


def get_game(name: str) -> Game:
    """The registered game ``name``.

    Raises:
      ValueError: an unknown name (the valid ones listed).
    """
    if name not in GAMES:
        raise ValueError(f"unknown game {name!r}; valid: {sorted(GAMES)}")
    return GAMES[name]

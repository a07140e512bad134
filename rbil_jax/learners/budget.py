"""A learner config's step budget: ``num_envs`` envs stepping ``num_steps`` steps per update,
``total_timesteps`` env steps at most; shared by every learner's config (PPO, Sarsa(lambda),
Q-learning and DQN with counterfactual updates)."""

from __future__ import annotations

import dataclasses
from typing import Any


class StepBudget:
    """Mixin of a frozen dataclass with ``num_envs``, ``num_steps`` and ``total_timesteps``
    (ints): the sizes the trainers derive from them, and ``replace``."""

    @property
    def batch_size(self) -> int:
        """Env steps per update: ``num_envs * num_steps``."""
        return self.num_envs * self.num_steps

    @property
    def num_updates(self) -> int:
        """Updates a run makes: ``total_timesteps // batch_size``."""
        return self.total_timesteps // self.batch_size

    @property
    def env_steps(self) -> int:
        """Env steps a run simulates: :attr:`num_updates` updates of :attr:`batch_size`."""
        return self.num_updates * self.batch_size

    def replace(self, **changes: Any) -> Any:
        """A copy with ``changes`` (validated again by the dataclass)."""
        return dataclasses.replace(self, **changes)

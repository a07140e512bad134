"""Two small gymnax-API envs without sensors of their own, for the game API's tests: a line of
cells where the agent teleports (the expert's variant) or steps left and right (the
learner's), with a button at each end; labellers read the fluents ``left`` / ``right`` (a
button pressed) from the transition."""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from rbil_jax.envs.base import Box, Discrete

N = 5


@struct.dataclass
class LineState:
    pos: jax.Array
    pressed: jax.Array  # int32[]: 0 none, 1 left button, 2 right button
    time: jax.Array


@struct.dataclass
class LineParams:
    max_steps_in_episode: int = 30


class _Line:
    n_actions = 3

    @property
    def default_params(self) -> LineParams:
        return LineParams()

    def reset_env(self, key, params):
        s = LineState(jnp.int32(N // 2), jnp.int32(0), jnp.int32(0))
        return self.obs(s), s

    def obs(self, s):
        return jax.nn.one_hot(s.pos, N)

    def is_truncated(self, s, params):
        return s.time >= params.max_steps_in_episode

    def action_space(self, params=None):
        return Discrete(self.n_actions)

    def observation_space(self, params=None):
        return Box(0.0, 1.0, (N,), jnp.float32)

    def _press(self, pos, press):
        return jnp.where(press & (pos == 0), 1, jnp.where(press & (pos == N - 1), 2, 0))


class TeleportLine(_Line):
    """Actions: 0 go to the left end, 1 go to the right end, 2 press."""

    def step_env(self, key, s, action, params):
        pos = jnp.where(action == 0, 0, jnp.where(action == 1, N - 1, s.pos)).astype(jnp.int32)
        new = LineState(pos, self._press(pos, action == 2).astype(jnp.int32), s.time + 1)
        return self.obs(new), new, jnp.float32(0.0), jnp.bool_(False), {}


class WalkLine(_Line):
    """Actions: 0 left, 1 right, 2 press; its observation also tells the time."""

    def step_env(self, key, s, action, params):
        pos = jnp.clip(s.pos + jnp.where(action == 0, -1, jnp.where(action == 1, 1, 0)), 0,
                       N - 1).astype(jnp.int32)
        new = LineState(pos, self._press(pos, action == 2).astype(jnp.int32), s.time + 1)
        return self.obs(new), new, jnp.float32(-0.01), jnp.bool_(False), {}

    def obs(self, s):
        return jnp.concatenate([jax.nn.one_hot(s.pos, N), jnp.atleast_1d(s.time / 30.0)])

    def observation_space(self, params=None):
        return Box(0.0, 1.0, (N + 1,), jnp.float32)


def buttons(state, action, next_state, params):
    """The labeller: ``[left, right]`` pressed on this transition."""
    return jnp.stack([next_state.pressed == 1, next_state.pressed == 2])

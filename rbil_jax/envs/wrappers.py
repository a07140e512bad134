"""Env wrappers (gymnax >= 1.0 API): :class:`LogWrapper`, the episode statistics.

PureJaxRL's ``LogWrapper``: the wrapper keeps the running return and length of each episode in
its state and reports them in ``info`` on every step, so a trainer needs to know nothing about
the env to log returns, lengths, goal success and failure. The return sums
``info["unshaped_reward"]`` where the env gives one (a restraining bolt: env + goal reward,
without shaping), else the reward itself. Success and failure are read from the env's
``info["success"]`` / ``info["failure"]`` (a bolt sets both) and are false for other envs.
"""

from __future__ import annotations

from functools import partial
from typing import Any

import jax
import jax.numpy as jnp
from flax import struct


@struct.dataclass
class LogState:
    """State of a :class:`LogWrapper`: the wrapped env's state and the running statistics of
    the current episode (``episode_return`` float32[], ``episode_length`` int32[]; both 0 at
    the start of an episode)."""

    env_state: Any
    episode_return: jax.Array
    episode_length: jax.Array


class LogWrapper:
    """An env (gymnax >= 1.0 API) whose ``step`` reports episode statistics in ``info``.

    Args:
      env: the wrapped env, with auto-resetting ``reset(key, params)`` and
        ``step(key, state, action, params) -> (obs, state, reward, terminated, truncated,
        info)`` (ours, a :class:`~rbil_jax.bolt.BoltWrapper`, or gymnax's own envs).

    ``step`` calls the wrapped env's ``step`` and adds to its ``info``:

    - ``returned_episode`` bool[]: the episode ended on this step (terminated or truncated);
    - ``returned_episode_return`` float32[]: the episode's return so far, this step included
      (the sum of ``info["unshaped_reward"]`` if the env gives it, else of the reward); final
      when ``returned_episode``;
    - ``returned_episode_length`` int32[]: its length so far, this step included;
    - ``returned_episode_success`` / ``returned_episode_failure`` bool[]: the episode ended on
      this step and the env's ``info["success"]`` / ``info["failure"]`` (false without them).

    Observations, rewards, termination and every draw are the wrapped env's. Every other
    attribute is the wrapped env's (``fluent_names``, ``fluents``, ``dfa_one_hot_size``,
    ``default_params``, ``action_space``, ``observation_space``, ``is_truncated``, ``render``,
    ...); ``reset_env`` / ``step_env`` too, so they take and return the *wrapped* env's state
    and keep no statistics.
    """

    def __init__(self, env: Any):
        self._env = env

    def __getattr__(self, name: str) -> Any:
        if name == "_env":  # not set yet (copy, pickle): no recursion
            raise AttributeError(name)
        return getattr(self._env, name)

    @property
    def name(self) -> str:
        return f"Log({getattr(self._env, 'name', type(self._env).__name__)})"

    @partial(jax.jit, static_argnums=(0,))
    def reset(self, key: jax.Array, params: Any = None) -> tuple[jax.Array, LogState]:
        """``(obs, LogState)`` of a fresh episode (statistics 0)."""
        obs, env_state = self._env.reset(key, params)
        return obs, LogState(env_state, jnp.float32(0.0), jnp.int32(0))

    @partial(jax.jit, static_argnums=(0,))
    def step(
        self, key: jax.Array, state: LogState, action: jax.Array, params: Any = None
    ) -> tuple[jax.Array, LogState, jax.Array, jax.Array, jax.Array, dict[str, Any]]:
        """One auto-resetting step of the wrapped env; ``(obs, state, reward, terminated,
        truncated, info)`` with the statistics above in ``info``."""
        obs, env_state, reward, terminated, truncated, info = self._env.step(
            key, state.env_state, action, params
        )
        logged = jnp.asarray(info.get("unshaped_reward", reward), jnp.float32)
        ret = state.episode_return + logged
        length = state.episode_length + 1
        done = jnp.logical_or(jnp.asarray(terminated, bool), jnp.asarray(truncated, bool))
        new_state = LogState(
            env_state=env_state,
            episode_return=jnp.where(done, jnp.float32(0.0), ret),
            episode_length=jnp.where(done, jnp.int32(0), length),
        )
        info = {
            **info,
            "returned_episode": done,
            "returned_episode_return": ret,
            "returned_episode_length": length,
            "returned_episode_success": done & jnp.asarray(info.get("success", False), bool),
            "returned_episode_failure": done & jnp.asarray(info.get("failure", False), bool),
        }
        return obs, new_state, reward, terminated, truncated, info

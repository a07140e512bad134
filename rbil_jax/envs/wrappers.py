"""Env wrappers (gymnax >= 1.0 API): :class:`LogWrapper`, the episode statistics, and
:class:`Labelled`, the bolt's sensors on any env.

PureJaxRL's ``LogWrapper``: the wrapper keeps the running return and length of each episode in
its state and reports them in ``info`` on every step, so a trainer needs to know nothing about
the env to log returns, lengths, goal success and failure. The return sums
``info["unshaped_reward"]`` where the env gives one (a restraining bolt: env + goal reward,
without shaping), else the reward itself. Success and failure are read from the env's
``info["success"]`` / ``info["failure"]`` (a bolt sets both) and are false for other envs.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from functools import partial
from typing import Any

import jax
import jax.numpy as jnp
from flax import struct


class Wrapper:
    """Base of an env wrapper: the wrapped env is ``_env``, and every attribute the wrapper
    does not define is the wrapped env's."""

    def __init__(self, env: Any):
        self._env = env

    def __getattr__(self, name: str) -> Any:
        if name == "_env":  # not set yet (copy, pickle): no recursion
            raise AttributeError(name)
        return getattr(self._env, name)


@struct.dataclass
class LogState:
    """State of a :class:`LogWrapper`: the wrapped env's state and the running statistics of
    the current episode (``episode_return`` float32[], ``episode_length`` int32[]; both 0 at
    the start of an episode)."""

    env_state: Any
    episode_return: jax.Array
    episode_length: jax.Array


class LogWrapper(Wrapper):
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


#: ``labeller(state, action, next_state, params) -> bool[k]``: the fluents of a transition
Labeller = Callable[[Any, Any, Any, Any], jax.Array]


@struct.dataclass
class LabelledState:
    """State of a :class:`Labelled` env: the wrapped env's state and ``fluents`` (``bool[k]``),
    the fluents of the transition that led to it (all false after a reset)."""

    env_state: Any
    fluents: jax.Array


class Labelled(Wrapper):
    """Any gymnax-API env with the bolt's sensors: ``fluent_names`` and ``fluents(state)``.

    Args:
      env: the wrapped env (``reset_env``, ``step_env`` returning ``(obs, state, reward,
        terminated, info)``, ``default_params``; gymnax's envs, ours, a third party's).
      fluent_names: the names of the ``k`` fluents, in bit order.
      labeller: ``labeller(state, action, next_state, params) -> bool[k]``, jittable; ``None``
        reads ``info["fluents"]`` of the wrapped ``step_env`` instead.

    ``step_env`` / ``reset_env`` keep the transition's fluents in the state
    (:class:`LabelledState`); ``step`` / ``reset`` auto-reset as :class:`rbil_jax.envs.base
    .Environment` does, with ``info["fluents"]`` the fluents of the transition taken.
    ``is_truncated`` is the wrapped env's (or ``time >= max_steps_in_episode`` when it has
    none); the spaces, ``default_params`` and everything else pass through, ``render`` on the
    wrapped state.
    """

    def __init__(self, env: Any, fluent_names: Sequence[str], labeller: Labeller | None = None):
        names = tuple(fluent_names)
        if not names or len(set(names)) != len(names) or not all(
                isinstance(f, str) and f for f in names):
            raise ValueError(f"fluent names must be distinct non-empty strings, got {names}")
        self._env = env
        self.fluent_names = names
        self.labeller = labeller

    @property
    def name(self) -> str:
        return getattr(self._env, "name", type(self._env).__name__)

    @property
    def env(self) -> Any:
        return self._env

    def _params(self, params: Any) -> Any:
        return self._env.default_params if params is None else params

    def reset_env(self, key: jax.Array, params: Any) -> tuple[Any, LabelledState]:
        obs, state = self._env.reset_env(key, params)
        return obs, LabelledState(state, jnp.zeros(len(self.fluent_names), bool))

    def step_env(self, key: jax.Array, state: LabelledState, action: jax.Array, params: Any):
        obs, nxt, reward, terminated, info = self._env.step_env(key, state.env_state, action,
                                                                 params)
        if self.labeller is None:
            fl = info["fluents"]
        else:
            fl = self.labeller(state.env_state, action, nxt, params)
        return obs, LabelledState(nxt, fl), reward, terminated, {**info, "fluents": fl}

    def fluents(self, state: LabelledState) -> jax.Array:
        """``bool[k]``: the fluents of the transition that led to ``state``."""
        return state.fluents

    def is_truncated(self, state: LabelledState, params: Any) -> jax.Array:
        inner = getattr(self._env, "is_truncated", None)
        if inner is not None:
            return jnp.asarray(inner(state.env_state, params), bool)
        limit = getattr(params, "max_steps_in_episode", None)
        time = getattr(state.env_state, "time", None)
        if limit is None or time is None:
            return jnp.bool_(False)
        return time >= limit

    def render(self, state: LabelledState, params: Any = None) -> Any:
        """The wrapped env's picture of the state.

        Raises:
          NotImplementedError: the wrapped env has no ``render``.
        """
        if not hasattr(self._env, "render"):
            raise NotImplementedError(f"{type(self._env).__name__} does not render")
        return self._env.render(state.env_state, self._params(params))

    @partial(jax.jit, static_argnums=(0,))
    def reset(self, key: jax.Array, params: Any = None) -> tuple[Any, LabelledState]:
        return self.reset_env(key, self._params(params))

    @partial(jax.jit, static_argnums=(0,))
    def step(self, key: jax.Array, state: LabelledState, action: jax.Array, params: Any = None):
        """One auto-resetting transition: ``(obs, state, reward, terminated, truncated,
        info)``; ``info["final_observation"]`` is the observation before a reset."""
        params = self._params(params)
        key_step, key_reset = jax.random.split(key)
        obs_st, st, reward, terminated, info = self.step_env(key_step, state, action, params)
        terminated = jnp.asarray(terminated, bool)
        truncated = jnp.logical_and(jnp.logical_not(terminated), self.is_truncated(st, params))
        done = jnp.logical_or(terminated, truncated)
        obs_re, st_re = self.reset_env(key_reset, params)
        state_out = jax.tree.map(lambda r, s: jax.lax.select(done, r, s), st_re, st)
        obs_out = jax.tree.map(lambda r, s: jax.lax.select(done, r, s), obs_re, obs_st)
        info = {**info, "terminated": terminated, "truncated": truncated,
                "final_observation": obs_st}
        return obs_out, state_out, reward, terminated, truncated, info

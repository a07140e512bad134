"""The environment API (gymnax >= 1.0 compatible), spaces, and the ``make`` registry.

An environment is a stateless object whose methods are pure functions of
``(key, state, action, params)``:

- ``reset(key, params) -> (obs, state)``
- ``step(key, state, action, params) -> (obs, state, reward, terminated, truncated, info)``
  with auto-reset: when the episode ends, ``obs``/``state`` are those of a fresh episode and
  ``info["final_observation"]`` holds the last observation of the finished one;
  ``info["fluents"]`` holds the fluents of the transition just taken (``bool[k]``), so they
  survive the auto-reset.
- ``step_env`` / ``reset_env``: the same without auto-reset (as gymnax).
- ``fluent_names: tuple[str, ...]`` and ``fluents(state) -> bool[k]``: the bolt's sensors, the
  events produced by the transition that led to ``state``.
- the tabular protocol (optional; the tabular learners of :mod:`rbil_jax.learners` need it):
  ``tabular_size: int`` and ``tabular_index(obs [..., D]) -> int32[...]`` in
  ``[0, tabular_size)``, a discrete index of the observation's features. It reads the
  observation, not the state, so it works through any wrapper that keeps the observation (a
  bolt appends its DFA state: :meth:`rbil_jax.bolt.BoltWrapper.tabular_index`).
  :func:`one_hot_index` builds it from one-hot blocks.
- the Markov index (optional; :mod:`rbil_jax.learners.rmax_crm`, which models the env, uses it
  when there): ``markov_size: int`` and ``markov_index(obs [..., D]) -> int32[...]``, an index
  of the env's whole state that matters to its future (the tabular features and whatever they
  leave out, e.g. breakout-ball's bricks), read from the observation like ``tabular_index``.
  An env whose tabular features are already its state need not define it.

Subclasses implement ``reset_env``, ``step_env`` (returning ``obs, state, reward, terminated,
info``), ``fluents``, ``action_space``, ``observation_space``, ``render`` and
``default_params``. States must carry ``time`` and params ``max_steps_in_episode`` (truncation).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from functools import partial
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from rbil_jax.envs.wrappers import Wrapper

# --------------------------------------------------------------------------------------------
# spaces (duck-compatible with gymnax.environments.spaces)
# --------------------------------------------------------------------------------------------


class Discrete:
    """``n`` integer actions ``0..n-1`` (``int32``)."""

    def __init__(self, n: int):
        if n < 1:
            raise ValueError(f"Discrete needs n >= 1, got {n}")
        self.n = int(n)
        self.shape: tuple[int, ...] = ()
        self.dtype = jnp.int32

    def sample(self, key: jax.Array) -> jax.Array:
        return jax.random.randint(key, (), 0, self.n, dtype=jnp.int32)

    def contains(self, x: jax.Array) -> jax.Array:
        return jnp.logical_and(x >= 0, x < self.n)

    def __repr__(self) -> str:
        return f"Discrete({self.n})"


class Box:
    """A box ``[low, high]^shape`` of ``dtype`` values."""

    def __init__(self, low: Any, high: Any, shape: tuple[int, ...], dtype: Any = jnp.float32):
        self.low = low
        self.high = high
        self.shape = tuple(shape)
        self.dtype = dtype

    def sample(self, key: jax.Array) -> jax.Array:
        return jax.random.uniform(
            key, self.shape, minval=self.low, maxval=self.high
        ).astype(self.dtype)

    def contains(self, x: jax.Array) -> jax.Array:
        return jnp.logical_and(jnp.all(x >= self.low), jnp.all(x <= self.high))

    def __repr__(self) -> str:
        return f"Box(low={self.low}, high={self.high}, shape={self.shape}, dtype={self.dtype})"


# --------------------------------------------------------------------------------------------
# the tabular protocol
# --------------------------------------------------------------------------------------------


def one_hot_index(obs: jax.Array, sizes: tuple[int, ...], offset: int = 0) -> jax.Array:
    """``int32[...]``: the mixed-radix index of consecutive one-hot blocks of ``obs``.

    Args:
      obs: ``float32[..., D]`` (or bool) observations; block ``i`` of length ``sizes[i]``
        starts after ``offset + sum(sizes[:i])`` values.
      sizes: the blocks' lengths; block 0 is the least significant digit:
        ``b0 + sizes[0] * (b1 + sizes[1] * (b2 + ...))`` with ``bi`` the block's argmax.
      offset: values of ``obs`` before the first block.

    Returns:
      ``int32[...]`` in ``[0, prod(sizes))``.
    """
    obs = jnp.asarray(obs)
    index = jnp.zeros(obs.shape[:-1], jnp.int32)
    starts = np.concatenate([[0], np.cumsum(sizes)]) + offset
    for i in reversed(range(len(sizes))):
        block = obs[..., int(starts[i]): int(starts[i + 1])]
        index = index * int(sizes[i]) + jnp.argmax(block, axis=-1).astype(jnp.int32)
    return index


# --------------------------------------------------------------------------------------------
# base state/params and the Environment class
# --------------------------------------------------------------------------------------------


@struct.dataclass
class EnvState:
    """Minimal state: ``time`` (``int32[]``) is the step count in the episode."""

    time: jax.Array


@struct.dataclass
class EnvParams:
    """Minimal params: the horizon after which an episode is truncated."""

    max_steps_in_episode: int = 100


class Environment:
    """Base class of rbil_jax environments (gymnax >= 1.0 API plus the bolt's sensors)."""

    fluent_names: tuple[str, ...] = ()
    #: True if at most one fluent is true on any transition (one event per step); the bolt's
    #: shaping then measures DFA distances over those symbols only
    exclusive_fluents: bool = False
    #: True if each fluent is true on at most one step of an episode (an event that cannot
    #: recur, as a Breakout column emptied); :func:`rbil_jax.bolt.feasible_words` uses it
    once_fluents: bool = False

    @property
    def name(self) -> str:
        return type(self).__name__

    @property
    def default_params(self) -> Any:
        return EnvParams()

    # --------------------------------------------------------------- public, auto-resetting
    @partial(jax.jit, static_argnums=(0,))
    def reset(self, key: jax.Array, params: Any = None) -> tuple[jax.Array, Any]:
        """``(obs float32[obs_dim], state)`` of a fresh episode."""
        if params is None:
            params = self.default_params
        return self.reset_env(key, params)

    @partial(jax.jit, static_argnums=(0,))
    def step(
        self, key: jax.Array, state: Any, action: jax.Array, params: Any = None
    ) -> tuple[jax.Array, Any, jax.Array, jax.Array, jax.Array, dict[str, Any]]:
        """One transition with auto-reset; see the module docstring for ``info``."""
        if params is None:
            params = self.default_params
        key_step, key_reset = jax.random.split(key)
        obs_st, state_st, reward, terminated, info = self.step_env(key_step, state, action, params)
        truncated = jnp.logical_and(
            jnp.logical_not(terminated), self.is_truncated(state_st, params)
        )
        done = jnp.logical_or(terminated, truncated)
        obs_re, state_re = self.reset_env(key_reset, params)
        state_out = jax.tree.map(lambda r, s: jax.lax.select(done, r, s), state_re, state_st)
        obs_out = jax.tree.map(lambda r, s: jax.lax.select(done, r, s), obs_re, obs_st)
        info = {
            **info,
            "fluents": self.fluents(state_st),
            "terminated": terminated,
            "truncated": truncated,
            "final_observation": obs_st,
        }
        return obs_out, state_out, reward, terminated, truncated, info

    def is_truncated(self, state: Any, params: Any) -> jax.Array:
        return state.time >= params.max_steps_in_episode

    # --------------------------------------------------------------- to implement
    def reset_env(self, key: jax.Array, params: Any) -> tuple[jax.Array, Any]:
        raise NotImplementedError

    def step_env(
        self, key: jax.Array, state: Any, action: jax.Array, params: Any
    ) -> tuple[jax.Array, Any, jax.Array, jax.Array, dict[str, Any]]:
        """Transition without auto-reset: ``(obs, state, reward float32[], terminated bool[],
        info)``."""
        raise NotImplementedError

    def fluents(self, state: Any) -> jax.Array:
        """``bool[k]``: fluents produced by the transition that led to ``state``."""
        raise NotImplementedError

    def action_space(self, params: Any = None) -> Discrete:
        raise NotImplementedError

    def observation_space(self, params: Any = None) -> Box:
        raise NotImplementedError

    def render(self, state: Any, params: Any = None) -> np.ndarray:
        """``uint8[H, W, 3]`` picture of ``state``."""
        raise NotImplementedError

    @property
    def num_actions(self) -> int:
        return self.action_space(self.default_params).n


# --------------------------------------------------------------------------------------------
# registry
# --------------------------------------------------------------------------------------------

_REGISTRY: dict[str, Callable[..., Any]] = {}


def register(name: str, factory: Callable[..., Any]) -> None:
    """Register an environment under ``name`` (used by ``make``).

    ``factory`` is either a zero-argument callable returning an ``Environment`` (``make``
    then applies overrides to ``env.default_params``), or a callable
    ``factory(**overrides) -> (env, params)`` for envs whose structure depends on params
    (number of colours, columns...); mark the latter with ``structural=True`` by giving the
    factory an attribute ``takes_overrides = True`` or by passing it through
    :func:`structural_factory`.
    """
    _REGISTRY[name] = factory


def structural_factory(factory: Callable[..., tuple[Any, Any]]) -> Callable[..., Any]:
    """Mark ``factory(**overrides) -> (env, params)`` as taking the overrides itself."""
    factory.takes_overrides = True  # type: ignore[attr-defined]
    return factory


def _load_builtin() -> None:
    # Importing a game module registers its variants. Missing modules are skipped so the
    # registry works while games are being added.
    import importlib

    for mod in ("sapientino", "minecraft", "breakout", "craft"):
        try:
            importlib.import_module(f"rbil_jax.envs.{mod}")
        except ModuleNotFoundError as e:
            if e.name != f"rbil_jax.envs.{mod}":
                raise


def registered_envs() -> list[str]:
    """Sorted names accepted by :func:`make`."""
    _load_builtin()
    return sorted(_REGISTRY)


def make(name: str, **overrides: Any) -> tuple[Environment, Any]:
    """``(env, params)`` for a registered environment, params with ``overrides`` applied.

    Raises:
      ValueError: unknown ``name`` (lists the valid names) or an override that is not a field
        of the env's params (lists the valid fields).
    """
    _load_builtin()
    if name not in _REGISTRY:
        raise ValueError(f"unknown environment {name!r}; valid: {sorted(_REGISTRY)}")
    factory = _REGISTRY[name]
    if getattr(factory, "takes_overrides", False):
        # the factory validates the overrides and builds a matching env
        return factory(**overrides)
    env = factory()
    params = env.default_params
    if overrides:
        fields = set(params.__dataclass_fields__)
        bad = sorted(set(overrides) - fields)
        if bad:
            raise ValueError(
                f"unknown parameter(s) {bad} for {name!r}; valid: {sorted(fields)}"
            )
        params = params.replace(**overrides)
    validate = getattr(env, "validate_params", None)
    if validate is not None:
        validate(params)
    return env, params


# --------------------------------------------------------------------------------------------
# tasks: the true task formulas of each game
# --------------------------------------------------------------------------------------------


LOGICS = ("ltlf", "ldlf")


@dataclasses.dataclass(frozen=True)
class Task:
    """A game's task as an LTLf or LDLf formula over the game's fluents.

    Attributes:
      name: short id used on the command line (``--task``).
      formula: the formula text (flloat / ltlf2dfa syntax).
      logic: ``"ltlf"`` or ``"ldlf"``.
      fluents: the fluent names the formula is read over, in bit order (= the env's
        ``fluent_names`` under ``env_overrides``).
      description: one line for people.
      env_overrides: ``make`` overrides the task needs in both variants (e.g. Sapientino's
        ``n_colors`` for a longer sequence, Minecraft's ``map`` for the craft items).
    """

    name: str
    formula: str
    logic: str
    fluents: tuple[str, ...]
    description: str = ""
    env_overrides: dict = dataclasses.field(default_factory=dict)

    def dfa(self):
        """The minimal complete DFA of the formula (compiled on the host).

        Raises:
          ValueError: an unknown logic, a formula that does not parse, or one over fluents
            that are not the task's.
        """
        from rbil_jax.automata.logic import compile_ldlf, compile_ltlf

        if self.logic not in LOGICS:
            raise ValueError(f"task {self.name!r}: logic must be one of {list(LOGICS)}, got "
                             f"{self.logic!r}")
        compile_fn = compile_ltlf if self.logic == "ltlf" else compile_ldlf
        return compile_fn(self.formula, self.fluents)


# --------------------------------------------------------------------------------------------
# generic batched rollout (ours and gymnax's envs alike)
# --------------------------------------------------------------------------------------------

ROLLOUT_FIELDS = ("obs", "action", "reward", "terminated", "truncated", "fluents")


def random_policy(env: Any, params: Any) -> Callable[[jax.Array, jax.Array], jax.Array]:
    """``policy_fn(key, obs) -> int32[]``: a uniformly random action of ``env``'s space."""
    n = env.action_space(params).n

    def policy_fn(key: jax.Array, obs: jax.Array) -> jax.Array:
        return jax.random.randint(key, (), 0, n, dtype=jnp.int32)

    return policy_fn


def rollout(
    env: Any,
    params: Any,
    policy_fn: Callable[[jax.Array, jax.Array], jax.Array],
    key: jax.Array,
    num_envs: int,
    num_steps: int,
    keep: tuple[str, ...] = ROLLOUT_FIELDS,
) -> tuple[tuple[Any, Any], dict[str, jax.Array]]:
    """Run ``num_envs`` auto-resetting episodes for ``num_steps`` steps; pure (``lax.scan`` over
    time, ``vmap`` over envs), so it can be jitted with ``env``, ``policy_fn``, ``num_envs``,
    ``num_steps`` and ``keep`` static.

    Works with any gymnax >= 1.0 style env (``reset(key, params)``, ``step(key, state, action,
    params)`` returning 6 values). ``policy_fn(key, obs) -> action`` acts in one env (it is
    vmapped).

    Args:
      keep: the per-step fields to stack, from ``ROLLOUT_FIELDS``: ``obs`` (the observation
        the action was chosen on), ``action``, ``reward``, ``terminated``, ``truncated`` and
        ``fluents`` (``info["fluents"]``; left out for envs whose ``info`` has none, e.g.
        gymnax's).

    Returns:
      ``((obs, state), transitions)``: the final batched observation and state, and a dict
      ``field -> [num_steps, num_envs, ...]`` (``obs`` float32, ``action`` int32, ``reward``
      float32, ``terminated``/``truncated``/``fluents`` bool).
    """
    bad = sorted(set(keep) - set(ROLLOUT_FIELDS))
    if bad:
        raise ValueError(f"unknown rollout field(s) {bad}; valid: {list(ROLLOUT_FIELDS)}")
    key_reset, key_run = jax.random.split(key)
    obs, state = jax.vmap(env.reset, in_axes=(0, None))(
        jax.random.split(key_reset, num_envs), params
    )
    step = jax.vmap(env.step, in_axes=(0, 0, 0, None))
    act = jax.vmap(policy_fn)

    def body(carry, k):
        obs, state = carry
        k_act, k_step = jax.random.split(k)
        action = act(jax.random.split(k_act, num_envs), obs)
        obs2, state2, reward, terminated, truncated, info = step(
            jax.random.split(k_step, num_envs), state, action, params
        )
        out = {
            "obs": obs,
            "action": action,
            "reward": reward,
            "terminated": terminated,
            "truncated": truncated,
        }
        if "fluents" in info:
            out["fluents"] = info["fluents"]
        out = {f: v for f, v in out.items() if f in keep}
        return (obs2, state2), out

    return jax.lax.scan(body, (obs, state), jax.random.split(key_run, num_steps))


class GymnaxSpaces(Wrapper):
    """Proxy of an env whose ``action_space`` / ``observation_space`` are gymnax's own space
    classes, for gymnax wrappers that check ``isinstance`` (``FlattenObservationWrapper``,
    ``StickyActionWrapper``). Everything else is forwarded. gymnax is imported lazily (it is a
    dev dependency only)."""

    def action_space(self, params: Any = None) -> Any:
        from gymnax.environments import spaces

        return spaces.Discrete(self._env.action_space(params).n)

    def observation_space(self, params: Any = None) -> Any:
        from gymnax.environments import spaces

        sp = self._env.observation_space(params)
        return spaces.Box(sp.low, sp.high, sp.shape, sp.dtype)

"""Pieces shared by the value-based learners: :mod:`~rbil_jax.learners.sarsa_lambda`,
:mod:`~rbil_jax.learners.q_crm` and :mod:`~rbil_jax.learners.dqn_crm`.

- The table: ``float32[S, A]`` over the env's tabular protocol (``env.tabular_size``,
  ``env.tabular_index(obs)``, :mod:`rbil_jax.envs.base`); behind a bolt the index is
  ``s * dfa_size + q`` (:meth:`rbil_jax.bolt.BoltWrapper.tabular_index`).
- Exploration: epsilon-greedy, epsilon annealed linearly over the visits of each DFA state
  (the original code's ``AutomataPolicy``; one counter without a bolt), greedy ties broken at
  the first action or uniformly at random. Every random number of an update is drawn at once
  by :func:`draws`, so a host loop given the same key can replay a run.
- Parallel envs: the updates of the ``N`` envs of one step are summed, and divided where more
  than one update's worth lands on an entry (:func:`batch_mean`); with one env this is the
  single-agent update.
- :class:`EnvOutcome`: the wrapped env's own reward, termination and time limit in ``info``,
  which counterfactual updates need besides the bolt's.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from rbil_jax.envs.wrappers import LogWrapper, Wrapper

TIE_BREAKS = ("first", "random")
TRACES = ("replacing", "accumulating")


# --------------------------------------------------------------------------------------------
# configuration checks shared by the configs
# --------------------------------------------------------------------------------------------


def check_sizes(config: Any) -> None:
    """Validate a config's ``num_envs``, ``num_steps``, ``total_timesteps`` (at least one update
    of ``num_envs * num_steps`` steps).

    Raises:
      ValueError: naming the bad field.
    """
    object.__setattr__(config, "total_timesteps", int(config.total_timesteps))
    for name in ("num_envs", "num_steps"):
        v = getattr(config, name)
        if not isinstance(v, int | np.integer) or v < 1:
            raise ValueError(f"{name} must be a positive integer, got {v!r}")
    batch = config.num_envs * config.num_steps
    if config.total_timesteps < batch:
        raise ValueError(f"total_timesteps = {config.total_timesteps} is less than one update "
                         f"(num_envs * num_steps = {batch})")


def check_policy(config: Any, probabilities: tuple[str, ...]) -> None:
    """Validate ``gamma``, the ``probabilities`` fields (each in ``[0, 1]``) and
    ``tie_break``: what every table learner's config has.

    Raises:
      ValueError: naming the bad field and its valid range or choices.
    """
    if not 0.0 <= config.gamma <= 1.0:
        raise ValueError(f"gamma must be in [0, 1], got {config.gamma}")
    for name in probabilities:
        if not 0.0 <= getattr(config, name) <= 1.0:
            raise ValueError(f"{name} must be in [0, 1], got {getattr(config, name)}")
    if config.tie_break not in TIE_BREAKS:
        raise ValueError(f"unknown tie_break {config.tie_break!r}; valid: {list(TIE_BREAKS)}")


def check_exploration(config: Any) -> None:
    """Validate ``gamma``, ``lr``, ``eps_start``, ``eps_end``, ``eps_steps``, ``q_init`` (if
    the config has one), ``tie_break`` and ``eval_epsilon``.

    Raises:
      ValueError: naming the bad field and its valid range or choices.
    """
    check_policy(config, ("eps_start", "eps_end", "eval_epsilon"))
    if not (np.isfinite(config.lr) and config.lr > 0):
        raise ValueError(f"lr must be a positive finite number, got {config.lr}")
    if not isinstance(config.eps_steps, int | np.integer) or config.eps_steps < 0:
        raise ValueError(f"eps_steps must be an integer >= 0, got {config.eps_steps!r}")
    if not np.isfinite(getattr(config, "q_init", 0.0)):
        raise ValueError(f"q_init must be finite, got {config.q_init}")


# --------------------------------------------------------------------------------------------
# the env: layout, log wrapper, outcome recorder
# --------------------------------------------------------------------------------------------


class Layout(NamedTuple):
    """The table's shape: ``n_states`` rows (``tabular_size``), of which the last factor
    ``n_dfa`` is the DFA state (1 without a bolt), and ``n_actions`` columns."""

    n_states: int
    n_dfa: int
    n_actions: int


def layout(env: Any, params: Any) -> Layout:
    """The :class:`Layout` of ``env`` (any wrapper of an env with the tabular protocol).

    Raises:
      ValueError: the env has no tabular protocol or no discrete action space.
    """
    if not hasattr(env, "tabular_index") or not hasattr(env, "tabular_size"):
        raise ValueError(f"{getattr(env, 'name', type(env).__name__)} has no tabular protocol "
                         "(tabular_size, tabular_index(obs)); see rbil_jax.envs.base")
    space = env.action_space(params)
    if not hasattr(space, "n"):
        raise ValueError(f"a tabular learner needs a discrete action space, got {space}")
    return Layout(int(env.tabular_size), int(getattr(env, "dfa_size", 1)), int(space.n))


def logged(env: Any) -> LogWrapper:
    """``env`` in a :class:`~rbil_jax.envs.wrappers.LogWrapper` unless it is one."""
    return env if isinstance(env, LogWrapper) else LogWrapper(env)


def unlogged(env: Any) -> Any:
    """``env`` without its :class:`~rbil_jax.envs.wrappers.LogWrapper`, if it has one."""
    return env._env if isinstance(env, LogWrapper) else env


class EnvOutcome(Wrapper):
    """An env whose ``step_env`` adds its own outcome to ``info``: ``env_reward`` float32[],
    ``env_terminated`` bool[] and ``env_time_limit`` bool[] (``is_truncated`` of the new
    state). A bolt over it passes them on (:meth:`rbil_jax.bolt.BoltWrapper.with_env`), so a
    counterfactual update can tell the env's part of a transition from the bolt's. Every other
    attribute is the wrapped env's."""

    def step_env(self, key: jax.Array, state: Any, action: jax.Array, params: Any):
        obs, new_state, reward, terminated, info = self._env.step_env(key, state, action, params)
        info = {**info, "env_reward": jnp.asarray(reward, jnp.float32),
                "env_terminated": jnp.asarray(terminated, bool),
                "env_time_limit": jnp.asarray(self._env.is_truncated(new_state, params), bool)}
        return obs, new_state, reward, terminated, info


def bolted_outcome(env: Any) -> Any:
    """The bolt of ``env`` (a :class:`~rbil_jax.bolt.BoltWrapper`, maybe in a LogWrapper)
    rebuilt over :class:`EnvOutcome` of its env.

    Raises:
      ValueError: ``env`` is not a bolted env.
    """
    from rbil_jax.bolt import BoltWrapper

    inner = unlogged(env)
    if not isinstance(inner, BoltWrapper):
        raise ValueError("counterfactual updates need a bolted env (rbil_jax.BoltWrapper), got "
                         f"{getattr(inner, 'name', type(inner).__name__)}")
    return inner.with_env(EnvOutcome(inner.env))


# --------------------------------------------------------------------------------------------
# random draws and epsilon-greedy
# --------------------------------------------------------------------------------------------


class Draws(NamedTuple):
    """The random numbers of action choices: ``explore`` float32[..., N] (explore when below
    epsilon), ``action`` int32[..., N] (the random action), ``tie`` float32[..., N, A]
    (random tie-breaking among greedy actions)."""

    explore: jax.Array
    action: jax.Array
    tie: jax.Array


def draws(key: jax.Array, shape: tuple[int, ...], n_actions: int) -> Draws:
    """:class:`Draws` of leading ``shape`` (e.g. ``(T, N)``) from ``key``, split in 3."""
    k_e, k_a, k_t = jax.random.split(key, 3)
    return Draws(jax.random.uniform(k_e, shape),
                 jax.random.randint(k_a, shape, 0, n_actions, dtype=jnp.int32),
                 jax.random.uniform(k_t, shape + (n_actions,)))


def update_draws(key: jax.Array, num_steps: int, num_envs: int, n_actions: int):
    """The draws of one update: ``(next key, Draws [T, N], env keys uint32[T, N, 2])``; the
    key splits into ``(next, actions, env steps)``."""
    key, k_act, k_env = jax.random.split(key, 3)
    env_keys = jax.random.split(k_env, num_steps * num_envs).reshape(num_steps, num_envs, -1)
    return key, draws(k_act, (num_steps, num_envs), n_actions), env_keys


def epsilon(config: Any, visits: jax.Array) -> jax.Array:
    """``float32[...]``: ``eps_start`` annealed linearly to ``eps_end`` over ``eps_steps``
    ``visits`` (int32[...]), constant ``eps_end`` when ``eps_steps == 0``."""
    if config.eps_steps == 0:
        return jnp.full(visits.shape, config.eps_end, jnp.float32)
    slope = (config.eps_start - config.eps_end) / config.eps_steps
    return jnp.maximum(config.eps_end, config.eps_start - slope * visits).astype(jnp.float32)


def greedy(q_values: jax.Array, tie: jax.Array | None) -> jax.Array:
    """``int32[...]`` argmax of ``q_values [..., A]``: the first maximum when ``tie`` is
    ``None``, else the maximum with the largest ``tie`` (uniform draws ``[..., A]``)."""
    if tie is None:
        return jnp.argmax(q_values, axis=-1).astype(jnp.int32)
    best = q_values == jnp.max(q_values, axis=-1, keepdims=True)
    return jnp.argmax(jnp.where(best, tie, -1.0), axis=-1).astype(jnp.int32)


def egreedy(q_values: jax.Array, eps: jax.Array, d: Draws, tie_break: str) -> jax.Array:
    """``int32[N]`` epsilon-greedy actions of ``q_values [N, A]`` with ``eps`` float32[N]."""
    a = greedy(q_values, d.tie if tie_break == "random" else None)
    return jnp.where(d.explore < eps, d.action, a).astype(jnp.int32)


def visit(counts: jax.Array, q: jax.Array) -> jax.Array:
    """``counts`` int32[n_dfa] plus one visit of each DFA state in ``q`` int32[N]."""
    return counts + jnp.zeros_like(counts).at[q].add(1)


# --------------------------------------------------------------------------------------------
# table updates and episode statistics
# --------------------------------------------------------------------------------------------


def batch_mean(table: jax.Array, flat_index: jax.Array, delta: jax.Array, lr: float,
               weight: jax.Array | None = None) -> jax.Array:
    """``table`` (any shape, indexed flat) after ``table[x] += lr * sum_i w_i delta_i / max(1,
    sum_i min(w_i, 1))`` over the updates ``i`` with ``flat_index[i] == x``.

    Args:
      flat_index: int32[M]; delta: float32[M]; weight: float32[M] (default 1).
    """
    w = jnp.ones_like(delta) if weight is None else weight
    flat = table.reshape(-1)
    num = jnp.zeros_like(flat).at[flat_index].add(w * delta)
    den = jnp.zeros_like(flat).at[flat_index].add(jnp.minimum(w, 1.0))
    return (flat + lr * num / jnp.maximum(den, 1.0)).reshape(table.shape)


def episode_metrics(steps: dict[str, jax.Array]) -> dict[str, jax.Array]:
    """Means over the episodes that ended in an update (NaN when none did), from the stacked
    LogWrapper ``info`` of its steps (``returned_episode*`` keys, ``[T, N]``)."""
    done = steps["returned_episode"].astype(jnp.float32)
    n_ep = done.sum()
    nan = jnp.float32(jnp.nan)

    def mean(k: str) -> jax.Array:
        return jnp.where(n_ep > 0, (done * steps[k]).sum() / jnp.maximum(n_ep, 1.0), nan)

    return {"episode_return": mean("returned_episode_return"),
            "episode_length": mean("returned_episode_length"), "episodes": n_ep,
            "goal_success": mean("returned_episode_success"),
            "failure": mean("returned_episode_failure")}


LOG_KEYS = ("returned_episode", "returned_episode_return", "returned_episode_length",
            "returned_episode_success", "returned_episode_failure")


def log_info(info: dict[str, Any]) -> dict[str, jax.Array]:
    """The LogWrapper keys of a step's ``info`` (what :func:`episode_metrics` reads)."""
    return {k: info[k] for k in LOG_KEYS}


# --------------------------------------------------------------------------------------------
# the policy of a table
# --------------------------------------------------------------------------------------------


def table_actor(env: Any, q_table: jax.Array, greedy_only: bool, eval_epsilon: float,
                index: Callable[[jax.Array], jax.Array] | None = None
                ) -> Callable[[jax.Array, jax.Array], jax.Array]:
    """``act(key, obs [N, D]) -> int32[N]``: the greedy actions of ``q_table [S, A]`` at
    ``index(obs)`` (default ``env.tabular_index``); first maximum with ``greedy_only``, else
    ties broken at random and a uniformly random action with probability ``eval_epsilon``."""
    index = env.tabular_index if index is None else index

    def act(key: jax.Array, obs: jax.Array) -> jax.Array:
        q = jnp.asarray(q_table)[index(obs)]
        if greedy_only:
            return greedy(q, None)
        d = draws(key, q.shape[:1], q.shape[-1])
        return egreedy(q, jnp.full(q.shape[:1], eval_epsilon, jnp.float32), d, "random")

    return act


@struct.dataclass
class TrainResult:
    """``runner_state`` at the end and ``metrics``: dict of arrays, one row per update."""

    runner_state: Any
    metrics: dict[str, jax.Array]


def table_update(config: Any, lay: Layout, step: Callable,
                 info_keys: tuple[str, ...] = ()) -> Callable:
    """``update(runner) -> (runner, metrics)``: ``config.num_steps`` calls of ``step`` in one
    scan over the update's draws (:func:`update_draws`), for a learner whose runner carries
    ``q_table``, ``key`` and ``update``. ``step(runner, (draws, key))`` returns the runner and
    its per-step dict with ``eps``, ``abs_delta`` and the :func:`log_info` keys (and
    ``step_<key>`` for each of ``info_keys``, returned whole as metrics).

    Metrics: :func:`episode_metrics`, ``env_steps``, ``epsilon`` and ``td_error`` (means over
    the update), ``nonfinite`` (any non-finite table entry)."""

    def update(runner: Any) -> tuple[Any, dict[str, jax.Array]]:
        key, d, keys = update_draws(runner.key, config.num_steps, config.num_envs,
                                    lay.n_actions)
        runner, steps = jax.lax.scan(step, runner, (d, keys))
        metrics = {**episode_metrics(steps),
                   "env_steps": config.batch_size * (runner.update + 1),
                   "epsilon": steps["eps"].mean(), "td_error": steps["abs_delta"].mean(),
                   "nonfinite": jnp.logical_not(jnp.all(jnp.isfinite(runner.q_table))),
                   **{f"step_{k}": steps[f"step_{k}"] for k in info_keys}}
        return runner.replace(key=key, update=runner.update + 1), metrics

    return update


def scan_train(init: Callable, update: Callable, num_updates: int) -> Callable:
    """``train(key) -> TrainResult``: ``init`` then ``num_updates`` updates in one scan."""

    def train(key: jax.Array) -> TrainResult:
        runner, metrics = jax.lax.scan(lambda r, _: update(r), init(key), None,
                                       length=num_updates)
        return TrainResult(runner_state=runner, metrics=metrics)

    return train


def table_trainer(config: Any, env: Any, init: Callable, update: Callable,
                  index: Callable[[jax.Array], jax.Array] | None = None) -> Any:
    """The :class:`~rbil_jax.learners.ppo.Trainer` of a table learner: ``train`` by
    :func:`scan_train`, no network, the policy its runner's ``q_table``, acting by
    :func:`table_actor` at ``index(obs)`` (default ``env.tabular_index``;
    ``config.eval_epsilon`` random actions when not greedy)."""
    from rbil_jax.learners.ppo import Trainer

    return Trainer(init=init, update=update, train=scan_train(init, update, config.num_updates),
                   network=None, policy=lambda runner: runner.q_table,
                   actor=lambda q, greedy=False: table_actor(env, q, greedy,
                                                             config.eval_epsilon, index))


def raw_key(key: jax.Array) -> jax.Array:
    """``key`` as raw ``uint32[2]`` data (typed keys converted)."""
    if jnp.issubdtype(key.dtype, jax.dtypes.prng_key):
        return jax.random.key_data(key)
    return key

"""Model-based counterfactual Q-learning with optimistic exploration, for deterministic envs,
batched: the whole run is one jittable function of a key.

The learner keeps a model of the env: the transitions it has tried (the latest
``model_size``: ``s``, ``a``, ``s'``, the fluents' symbol, the env's reward, termination and
time limit). The bolt's DFA is known, so each is also a transition of every DFA state ``q``
(:func:`rbil_jax.learners.q_crm.counterfactual`, the counterfactual experience of CRM), and
two tables over ``(s, q)`` are kept by value iteration on that model (Jacobi sweeps, learning
rate 1, ``sweeps`` per update):

- the explorer ``q_explore``: an untried ``(s, a)`` is worth ``v_max`` (R-max's optimism:
  Brafman and Tennenholtz, "R-MAX", JMLR 2002), so acting greedily on it drives to the
  nearest untried pair the model says it can reach, and the model grows until the known
  values beat what is left untried;
- the exploiter ``q_exploit``: an untried pair is worth ``-v_max``, so its greedy policy
  follows the best return the model has seen; it is the trained policy
  (``Trainer.policy``, ``actor``).

``s`` is the env's Markov index when it has one (``markov_index``, :mod:`rbil_jax.envs.base`:
e.g. breakout-ball's features and bricks), else its tabular index. With an index that leaves
part of the state out, or a stochastic env, the model is an approximation: a sweep backs up
one of a pair's outcomes. Behaviour is greedy on ``q_explore[s, q_actual]`` (ties at random) with
``epsilon`` random actions. A transition's target follows :mod:`~rbil_jax.learners.q_crm`: its
reward when the env or the bolt's ``terminate_on`` ends the episode, else ``r + gamma max_a'
Q[s', delta(q, symbol), a']`` (also at the time limit, the time not being in the state).

``make_train(config, env, params)`` returns a :class:`rbil_jax.learners.ppo.Trainer` (the
shape of :mod:`rbil_jax.learners.q_crm`); ``env`` must be bolted. Its ``td_error`` metric is
NaN (not tracked): reading a table entry both before and after its update in a step makes XLA
copy the whole table every step, 10x the step's cost on breakout-ball.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from rbil_jax.bolt import BoltTables, fluent_bits
from rbil_jax.learners import tabular as T
from rbil_jax.learners.budget import StepBudget
from rbil_jax.learners.ppo import Trainer
from rbil_jax.learners.q_crm import Counterfactual, counterfactual

#: the most table entries (rows x actions) a run may ask for: 2 float32 tables of this many
#: entries per seed
MAX_ENTRIES = 1 << 28


@dataclasses.dataclass(frozen=True)
class RMaxCRMConfig(StepBudget):
    """Model-based CRM hyper-parameters (frozen; validated on construction).

    ``total_timesteps`` is rounded down to whole updates of ``num_envs * num_steps`` env steps.
    ``v_max``: the explorer's value of an untried pair (minus it, the exploiter's); above the
    best return it makes exploration exhaustive. ``sweeps``: value-iteration sweeps over the
    model after each update, whose cost grows with the model. ``model_size``: the transitions
    the model holds, the latest (values learnt from older ones are kept, no longer swept; 0:
    every env step of the run). ``epsilon``: random actions of the explorer; ``tie_break``:
    the greedy action among equal values; ``eval_epsilon``: the random-action share of
    ``actor(params, False)``.

    Raises:
      ValueError: a bad size, value or choice (named).
    """

    num_envs: int = 1
    num_steps: int = 64
    total_timesteps: int = 75_000
    gamma: float = 0.99
    v_max: float = 100.0
    sweeps: int = 4
    model_size: int = 75_000
    epsilon: float = 0.0
    tie_break: str = "random"
    eval_epsilon: float = 0.0

    def __post_init__(self):
        T.check_sizes(self)
        T.check_policy(self, ("epsilon", "eval_epsilon"))
        if not (np.isfinite(self.v_max) and self.v_max > 0):
            raise ValueError(f"v_max must be a positive finite number, got {self.v_max}")
        for name in ("sweeps", "model_size"):
            v = getattr(self, name)
            if not isinstance(v, int | np.integer) or v < 0:
                raise ValueError(f"{name} must be an integer >= 0, got {v!r}")

    @property
    def capacity(self) -> int:
        """The model's slots: ``model_size`` up to the run's env steps (all of them when 0)."""
        return int(min(self.model_size or self.env_steps, self.env_steps))


Config = RMaxCRMConfig


@struct.dataclass
class Model:
    """The transitions tried, the run's ``i``-th (over steps, then envs) in slot ``i mod M``
    (``M`` = the config's capacity): ``s``, ``a`` int32[M] (env rows, without the DFA part),
    ``s_next`` int32[M], ``cf`` the :class:`~rbil_jax.learners.q_crm.Counterfactual` of the
    outcome ([M, n_dfa]), ``valid`` bool[M] (the slot holds one)."""

    s: jax.Array
    a: jax.Array
    s_next: jax.Array
    cf: Counterfactual
    valid: jax.Array


@struct.dataclass
class RunnerState:
    """What a run carries between updates (checkpointable): ``q_explore``, ``q_exploit``
    float32[S, A] (rows ``s * n_dfa + q``), the :class:`Model`, ``env_state`` (the
    LogWrapper's), ``obs`` float32[N, D], ``steps`` int32[] (steps taken, over the ``N`` envs),
    ``key`` raw uint32[2], ``update`` int32[]."""

    q_explore: jax.Array
    q_exploit: jax.Array
    model: Model
    env_state: Any
    obs: jax.Array
    steps: jax.Array
    key: jax.Array
    update: jax.Array

    @property
    def q_table(self) -> jax.Array:
        """The trained table, ``q_exploit``: the policy of the
        :func:`~rbil_jax.learners.tabular.table_trainer` and what
        :func:`~rbil_jax.learners.tabular.table_update` checks for non-finite entries."""
        return self.q_exploit


def state_index(env: Any) -> tuple[Any, int]:
    """``(index(obs) -> int32[...], size)``: the env's Markov index when it has one, else its
    tabular index (both with the bolt's DFA part)."""
    if hasattr(env, "markov_index") and hasattr(env, "markov_size"):
        return env.markov_index, int(env.markov_size)
    return env.tabular_index, int(env.tabular_size)


def backup(gamma: float, n_dfa: int, table: jax.Array, s: jax.Array, a: jax.Array,
           s_next: jax.Array, cf: Counterfactual, valid: jax.Array) -> jax.Array:
    """``table`` with the entries ``(s * n_dfa + q, a)`` of the ``valid`` transitions (bool[M])
    set to their targets, every ``q`` at once: ``cf.reward + gamma * max_a'
    table[s_next * n_dfa + cf.next_q]`` (no bootstrap where ``cf.done``). ``s``, ``a``,
    ``s_next`` int32[M]; ``cf`` [M, n_dfa]. Transitions on the same entry must agree (one
    outcome per pair: the model's, or one step's envs in a deterministic env)."""
    q = jnp.arange(n_dfa, dtype=jnp.int32)[None, :]
    next_rows = s_next[:, None] * n_dfa + cf.next_q
    target = cf.reward + gamma * jnp.where(cf.done, 0.0, jnp.max(table[next_rows], axis=-1))
    rows = jnp.where(valid[:, None], s[:, None] * n_dfa + q, table.shape[0])  # out: dropped
    acts = jnp.broadcast_to(a[:, None], rows.shape)
    return table.at[rows, acts].set(target.astype(table.dtype), mode="drop")


def record(model: Model, step: jax.Array, s: jax.Array, a: jax.Array, s_next: jax.Array,
           cf: Counterfactual) -> Model:
    """``model`` with the ``N`` transitions of the run's step ``step`` (int32[]; ``s``, ``a``,
    ``s_next`` int32[N], ``cf`` [N, n_dfa]) in slots ``(step * N + i) mod M``."""
    n = s.shape[0]
    slot = (step * n + jnp.arange(n, dtype=jnp.int32)) % model.s.shape[0]
    put = lambda buf, v: buf.at[slot].set(v)  # noqa: E731
    return Model(s=put(model.s, s), a=put(model.a, a), s_next=put(model.s_next, s_next),
                 cf=jax.tree.map(put, model.cf, cf), valid=put(model.valid, True))


def sweep(config: RMaxCRMConfig, n_dfa: int, table: jax.Array, model: Model) -> jax.Array:
    """One Jacobi sweep of value iteration: :func:`backup` of every slot in use (a pair tried
    more than once is in several slots, with one outcome in a deterministic env)."""
    return backup(config.gamma, n_dfa, table, model.s, model.a, model.s_next, model.cf,
                  model.valid)


def _step(config: RMaxCRMConfig, env: Any, params: Any, lay: T.Layout, tables: BoltTables,
          index: Any):
    v_step = jax.vmap(env.step, in_axes=(0, 0, 0, None))
    v_cf = jax.vmap(counterfactual, in_axes=(None, 0, 0, 0, 0))
    eps = jnp.full((config.num_envs,), config.epsilon, jnp.float32)

    def step(runner: RunnerState, x: tuple[T.Draws, jax.Array]):
        d, keys = x
        row = index(runner.obs)
        a = T.egreedy(runner.q_explore[row], eps, d, config.tie_break)
        obs, env_state, _, _, _, info = v_step(keys, runner.env_state, a, params)
        obs = jnp.asarray(obs, jnp.float32).reshape(obs.shape[0], -1)
        final = jnp.asarray(info["final_observation"], jnp.float32).reshape(obs.shape)
        cf = v_cf(tables, fluent_bits(info["fluents"]), info["env_reward"],
                  info["env_terminated"], info["env_time_limit"])
        s, s_next = row // lay.n_dfa, index(final) // lay.n_dfa
        ok = jnp.ones(s.shape, bool)
        q_explore = backup(config.gamma, lay.n_dfa, runner.q_explore, s, a, s_next, cf, ok)
        q_exploit = backup(config.gamma, lay.n_dfa, runner.q_exploit, s, a, s_next, cf, ok)
        runner = runner.replace(q_explore=q_explore, q_exploit=q_exploit, env_state=env_state,
                                obs=obs, steps=runner.steps + 1,
                                model=record(runner.model, runner.steps, s, a, s_next, cf))
        untracked = jnp.full(cf.reward.shape, jnp.nan)  # td_error: see the module docstring
        return runner, {**T.log_info(info), "eps": eps, "abs_delta": untracked}

    return step


def _update(config: RMaxCRMConfig, lay: T.Layout, step: Any):
    """The table learners' update (:func:`~rbil_jax.learners.tabular.table_update`), then
    ``config.sweeps`` sweeps of both tables over the model."""
    inner = T.table_update(config, lay, step)

    def update(runner: RunnerState) -> tuple[RunnerState, dict[str, jax.Array]]:
        runner, metrics = inner(runner)

        def both(tabs, _):
            return tuple(sweep(config, lay.n_dfa, t, runner.model) for t in tabs), None

        (q_explore, q_exploit), _ = jax.lax.scan(
            both, (runner.q_explore, runner.q_exploit), None, length=config.sweeps)
        return runner.replace(q_explore=q_explore, q_exploit=q_exploit), metrics

    return update


def _init(config: RMaxCRMConfig, env: Any, params: Any, lay: T.Layout):
    v_reset = jax.vmap(env.reset, in_axes=(0, None))
    cap = config.capacity

    def init(key: jax.Array) -> RunnerState:
        key, k_env = jax.random.split(T.raw_key(key))
        obs, env_state = v_reset(jax.random.split(k_env, config.num_envs), params)
        zi = jnp.zeros((cap,), jnp.int32)
        zq = jnp.zeros((cap, lay.n_dfa), jnp.int32)
        model = Model(s=zi, a=zi, s_next=zi, valid=zi.astype(bool),
                      cf=Counterfactual(zq, zq.astype(jnp.float32), zq.astype(bool)))
        shape = (lay.n_states, lay.n_actions)
        return RunnerState(
            q_explore=jnp.full(shape, config.v_max, jnp.float32),
            q_exploit=jnp.full(shape, -config.v_max, jnp.float32), model=model,
            env_state=env_state, obs=jnp.asarray(obs, jnp.float32).reshape(config.num_envs, -1),
            steps=jnp.int32(0), key=key, update=jnp.int32(0))

    return init


def make_train(config: RMaxCRMConfig, env: Any, params: Any = None) -> Trainer:
    """Build the :class:`~rbil_jax.learners.ppo.Trainer` of ``config`` for ``env`` (env
    ``params``, default if None); its policy is ``q_exploit``.

    Args:
      config: the :class:`RMaxCRMConfig`.
      env: a :class:`~rbil_jax.bolt.BoltWrapper` (in a LogWrapper or not) of an env with the
        tabular protocol (and the Markov index, if it has one) and a discrete action space.

    Raises:
      ValueError: not an RMaxCRMConfig, an env without a bolt, the tabular protocol or
        discrete actions, or tables over :data:`MAX_ENTRIES` entries.
    """
    if not isinstance(config, RMaxCRMConfig):
        raise ValueError(f"config must be an RMaxCRMConfig, got {type(config).__name__}")
    bolted = T.bolted_outcome(env)
    env = T.logged(bolted)
    params = env.default_params if params is None else params
    lay = T.layout(env, params)
    index, size = state_index(bolted)
    lay = lay._replace(n_states=size)
    if size * lay.n_actions > MAX_ENTRIES:
        raise ValueError(f"{size:,} states x {lay.n_actions} actions is over the "
                         f"{MAX_ENTRIES:,} table entries rmax_crm allows")
    init = _init(config, env, params, lay)
    update = _update(config, lay, _step(config, env, params, lay, bolted.tables, index))
    return T.table_trainer(config, env, init, update, index)

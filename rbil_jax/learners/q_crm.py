"""Tabular Q-learning with counterfactual updates over the bolt's DFA states (CRM), batched:
the whole run is one jittable function of a key.

Counterfactual experience for reward machines (Toro Icarte, Klassen, Valenzano, McIlraith,
"Reward Machines: Exploiting Reward Function Structure in Reinforcement Learning", JAIR
2022): the DFA's state is the learner's own bookkeeping, so one env transition ``(s, a, s',
fluents)`` is also a transition of every other DFA state ``q``. Each step updates
``Q[s, q, a]`` for **every** joint DFA state ``q`` (:func:`counterfactual`, vmapped over
``q``), with the bolt's reward of ``q`` on the step's symbol (:func:`rbil_jax.bolt.bolt_step`:
goal reward on entering acceptance, ``fail_reward`` on entering a sink; the goal counts as
already paid in an accepting ``q``), its shaping (:func:`rbil_jax.bolt.bolt_shaping`), its next
state ``delta(q, symbol)`` and its end: the env's termination, the bolt's ``terminate_on``
(:func:`rbil_jax.bolt.bolt_terminates`) or the time limit. A terminated transition's target is
its reward; otherwise, also at the time limit, ``r + gamma max_a' Q[s', delta(q, symbol), a']``
with ``s'`` the state before the reset (the time is not in the state, so a cut-off episode is
not an end of the task: Toro Icarte's CRM bootstraps there too, his time limit being outside
his reward machine). The env's own reward and
termination come from :class:`rbil_jax.learners.tabular.EnvOutcome`, under the same bolt.

Toro Icarte's code generates counterfactual experience only for DFA states reachable after the
previous transition; this learner updates every state. Behaviour is epsilon-greedy on
``Q[s, q_actual]`` (his: constant 0.1, ties at random, ``q_init`` 2); ``N`` envs step in one
``vmap`` and their ``N * n_dfa`` updates are merged by
:func:`rbil_jax.learners.tabular.batch_mean` (with one env, plain Q-learning updates).

``make_train(config, env, params)`` returns a :class:`rbil_jax.learners.ppo.Trainer` (see
:mod:`rbil_jax.learners.sarsa_lambda`, the same shape); ``env`` must be bolted.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

from rbil_jax.bolt import (
    BoltState,
    BoltTables,
    bolt_shaping,
    bolt_step,
    bolt_terminates,
    dfa_index,
    dfa_size,
    dfa_states,
    fluent_bits,
)
from rbil_jax.learners import tabular as T
from rbil_jax.learners.budget import StepBudget
from rbil_jax.learners.ppo import Trainer


@dataclasses.dataclass(frozen=True)
class QCRMConfig(StepBudget):
    """Q-learning + CRM hyper-parameters (frozen; validated on construction).

    ``total_timesteps`` is rounded down to whole updates of ``num_envs * num_steps`` env steps.
    Epsilon goes from ``eps_start`` to ``eps_end`` over ``eps_steps`` visits of a DFA state
    (``eps_steps = 0``: constant ``eps_end``); ``q_init`` fills the table (optimistic values
    explore); ``tie_break`` picks the greedy action among equal values; ``eval_epsilon``: the
    random-action share of ``actor(params, False)``.

    Raises:
      ValueError: a bad size, rate, probability or choice (named).
    """

    num_envs: int = 8
    num_steps: int = 32
    total_timesteps: int = 75_000
    gamma: float = 0.99
    lr: float = 0.5
    eps_start: float = 0.1
    eps_end: float = 0.1
    eps_steps: int = 0
    q_init: float = 0.0
    tie_break: str = "random"
    eval_epsilon: float = 0.0

    def __post_init__(self):
        T.check_sizes(self)
        T.check_exploration(self)


Config = QCRMConfig


@struct.dataclass
class RunnerState:
    """What a run carries between updates (checkpointable): ``q_table`` float32[S, A] (rows
    ``s * n_dfa + q``), ``env_state`` (the LogWrapper's), ``obs`` float32[N, D], ``counts``
    int32[n_dfa] (visits per DFA state), ``key`` raw uint32[2], ``update`` int32[]."""

    q_table: jax.Array
    env_state: Any
    obs: jax.Array
    counts: jax.Array
    key: jax.Array
    update: jax.Array


METRIC_NAMES = ("episode_return", "episode_length", "episodes", "goal_success", "failure",
                "env_steps", "epsilon", "td_error", "nonfinite")


class Counterfactual(struct.PyTreeNode):
    """One transition replayed from every joint DFA state ``q`` (leading axis ``n_dfa``):
    ``next_q`` int32 (``delta(q, symbol)``, joint index), ``reward`` float32, ``done`` bool
    (the episode would terminate: env or bolt termination; the time limit is not one)."""

    next_q: jax.Array
    reward: jax.Array
    done: jax.Array


def counterfactual(tables: BoltTables, symbol: jax.Array, env_reward: jax.Array,
                   env_terminated: jax.Array, time_limit: jax.Array) -> Counterfactual:
    """The transition on ``symbol`` (int32[]) from every joint DFA state, ``vmap``-ed over
    ``q`` = 0 .. n_dfa - 1; the env's reward float32[], termination bool[] and time limit
    bool[] are shared."""

    def one(index: jax.Array):
        q = dfa_states(tables, index)
        g = jnp.arange(q.shape[0])
        state = BoltState(q=q, paid=tables.accepting[g, q])
        new, goal_r, accepted, failed = bolt_step(tables, state, symbol)
        terminated = jnp.logical_or(env_terminated, bolt_terminates(tables, accepted, failed))
        ends = jnp.logical_or(terminated, time_limit)  # the bolt's episode end, for shaping
        reward = env_reward + goal_r + bolt_shaping(tables, q, new.q, ends)
        return dfa_index(tables, new.q), reward.astype(jnp.float32), terminated

    next_q, reward, done = jax.vmap(one)(jnp.arange(dfa_size(tables), dtype=jnp.int32))
    return Counterfactual(next_q, reward, done)


def crm_update(config: QCRMConfig, lay: T.Layout, q_table: jax.Array, s: jax.Array,
               a: jax.Array, s_next: jax.Array, cf: Counterfactual) -> tuple[jax.Array, jax.Array]:
    """``(q_table, |delta| float32[N, n_dfa])`` after the counterfactual updates of ``N``
    transitions: env rows ``s``, ``s_next`` int32[N] (without the DFA part), actions ``a``
    int32[N], ``cf`` a :class:`Counterfactual` per transition (``[N, n_dfa]``).

    Transitions with the same ``(s, a)`` update the same entries (one per DFA state): each
    entry moves by ``lr`` times the mean of their TD errors
    (:func:`rbil_jax.learners.tabular.batch_mean`'s rule), found by comparing the ``N``
    transitions pairwise, so the cost does not grow with the table."""
    nq = lay.n_dfa
    rows = s[:, None] * nq + jnp.arange(nq, dtype=jnp.int32)[None, :]
    next_rows = s_next[:, None] * nq + cf.next_q
    bootstrap = jnp.where(cf.done, 0.0, jnp.max(q_table[next_rows], axis=-1))
    target = cf.reward + config.gamma * bootstrap
    acts = jnp.broadcast_to(a[:, None], rows.shape)
    old = q_table[rows, acts]
    delta = (target - old).astype(jnp.float32)
    same = ((s[:, None] == s[None, :]) & (a[:, None] == a[None, :])).astype(jnp.float32)
    mean = (same @ delta) / same.sum(axis=1, keepdims=True)
    return q_table.at[rows, acts].set(old + config.lr * mean), jnp.abs(delta)


def _step(config: QCRMConfig, env: Any, params: Any, lay: T.Layout, tables: BoltTables,
          info_keys: tuple[str, ...]):
    v_step = jax.vmap(env.step, in_axes=(0, 0, 0, None))
    v_cf = jax.vmap(counterfactual, in_axes=(None, 0, 0, 0, 0))

    def step(runner: RunnerState, x: tuple[T.Draws, jax.Array]):
        d, keys = x
        s = env.tabular_index(runner.obs)
        q = s % lay.n_dfa
        counts = T.visit(runner.counts, q)
        eps = T.epsilon(config, counts[q])
        a = T.egreedy(runner.q_table[s], eps, d, config.tie_break)
        obs, env_state, _, _, _, info = v_step(keys, runner.env_state, a, params)
        obs = jnp.asarray(obs, jnp.float32).reshape(obs.shape[0], -1)
        final = jnp.asarray(info["final_observation"], jnp.float32).reshape(obs.shape)
        cf = v_cf(tables, fluent_bits(info["fluents"]), info["env_reward"],
                  info["env_terminated"], info["env_time_limit"])
        s_next = env.tabular_index(final) // lay.n_dfa
        q_table, abs_delta = crm_update(config, lay, runner.q_table, s // lay.n_dfa, a,
                                        s_next, cf)
        runner = runner.replace(q_table=q_table, env_state=env_state, obs=obs, counts=counts)
        return runner, {**T.log_info(info), "eps": eps, "abs_delta": abs_delta,
                        **{f"step_{k}": info[k] for k in info_keys}}

    return step


def _init(config: QCRMConfig, env: Any, params: Any, lay: T.Layout):
    v_reset = jax.vmap(env.reset, in_axes=(0, None))

    def init(key: jax.Array) -> RunnerState:
        key, k_env = jax.random.split(T.raw_key(key))
        obs, env_state = v_reset(jax.random.split(k_env, config.num_envs), params)
        return RunnerState(
            q_table=jnp.full((lay.n_states, lay.n_actions), config.q_init, jnp.float32),
            env_state=env_state, obs=jnp.asarray(obs, jnp.float32).reshape(config.num_envs, -1),
            counts=jnp.zeros(lay.n_dfa, jnp.int32), key=key, update=jnp.int32(0))

    return init


def make_train(config: QCRMConfig, env: Any, params: Any = None,
               info_keys: tuple[str, ...] = ()) -> Trainer:
    """Build the :class:`~rbil_jax.learners.ppo.Trainer` of ``config`` for ``env`` (env
    ``params``, default if None).

    Args:
      config: the :class:`QCRMConfig`.
      env: a :class:`~rbil_jax.bolt.BoltWrapper` (in a LogWrapper or not) of an env with the
        tabular protocol and a discrete action space. The trainer steps the same bolt over
        :class:`~rbil_jax.learners.tabular.EnvOutcome` of its env, in a LogWrapper.
      info_keys: keys of the step's ``info`` (the LogWrapper's) to return every step, as
        metrics ``step_<key>`` of shape ``[num_steps, num_envs]`` per update (per-episode
        statistics, e.g. the craft benchmark's reward per step by task).

    Raises:
      ValueError: not a QCRMConfig, an env without a bolt, the tabular protocol or discrete
        actions.
    """
    if not isinstance(config, QCRMConfig):
        raise ValueError(f"config must be a QCRMConfig, got {type(config).__name__}")
    bolted = T.bolted_outcome(env)
    env = T.logged(bolted)
    params = env.default_params if params is None else params
    lay = T.layout(env, params)
    init = _init(config, env, params, lay)
    info_keys = tuple(info_keys)
    update = T.table_update(config, lay, _step(config, env, params, lay, bolted.tables,
                                               info_keys), info_keys)
    return T.table_trainer(config, env, init, update)

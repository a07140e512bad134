"""Tabular Sarsa(lambda), the original code's learner, batched: the whole run is one jittable
function of a key.

The learner of De Giacomo et al.'s code (``rl_algorithm.brains.Sarsa`` with its
``AutomataPolicy``): a table ``Q[s, a]`` over the env's discrete features times the bolt's
DFA state (the tabular protocol, :mod:`rbil_jax.envs.base`), eligibility traces (replacing,
as the original, or accumulating) decayed by ``gamma * lam`` and dropped below
``trace_cutoff``, epsilon-greedy actions with epsilon annealed linearly over the visits of each
DFA state. The bolt's reward (goal reward and shaping) is the env's reward, as for PPO.

Per step and env ``n`` (all ``N`` envs in one ``vmap``, one table): act ``a_n`` (chosen at the
previous step), observe ``r_n, s'_n``, choose ``a'_n`` epsilon-greedily from the table before
the update, ``delta_n = r_n + gamma Q[s'_n, a'_n] - Q[s_n, a_n]`` (``r_n - Q[s_n, a_n]``
when the episode ended: terminated or truncated, as in the original and in PPO), set the trace
of ``(s_n, a_n)`` to 1 (or add 1), then ``Q += lr * sum_n delta_n e_n / max(1, sum_n min(e_n,
1))`` (:func:`rbil_jax.learners.tabular.batch_mean`: with one env the textbook update), decay
the traces and clear them at the end of an episode. (The original also applies the final
transition a second time when an episode ends; this learner does not.)

``make_train(config, env, params)`` returns a :class:`rbil_jax.learners.ppo.Trainer`:
``init``, ``update`` (``num_steps`` vectorised steps), ``train`` (one ``lax.scan``; jit it,
``vmap`` it over seeds), ``network`` (None), ``policy`` (the table) and ``actor``. Episode
statistics come from :class:`rbil_jax.envs.wrappers.LogWrapper`. Every random number of an
update comes from :func:`rbil_jax.learners.tabular.update_draws` of the runner's key, so a
host loop can replay a run.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from rbil_jax.learners import tabular as T
from rbil_jax.learners.budget import StepBudget
from rbil_jax.learners.ppo import Trainer


@dataclasses.dataclass(frozen=True)
class SarsaLambdaConfig(StepBudget):
    """Sarsa(lambda) hyper-parameters (frozen; validated on construction).

    ``total_timesteps`` is rounded down to whole updates of ``num_envs * num_steps`` env steps.
    ``lr`` is the original's ``alpha``, ``lam`` its ``lambda_``; epsilon goes from
    ``eps_start`` to ``eps_end`` over ``eps_steps`` visits of a DFA state (the original:
    0.8 to ``min_eps`` over ``nb_exploration_steps``); ``q_init`` fills the table;
    ``tie_break`` picks the greedy action among equal values (``"first"``: the original's
    ``np.argmax``); ``eval_epsilon``: the random-action share of ``actor(params, False)``.

    Raises:
      ValueError: a bad size, rate, probability or choice (named).
    """

    num_envs: int = 8
    num_steps: int = 32
    total_timesteps: int = 75_000
    gamma: float = 0.99
    lr: float = 0.1
    lam: float = 0.9
    traces: str = "replacing"
    trace_cutoff: float = 1e-4
    eps_start: float = 0.8
    eps_end: float = 0.01
    eps_steps: int = 10_000
    q_init: float = 0.0
    tie_break: str = "first"
    eval_epsilon: float = 0.0

    def __post_init__(self):
        T.check_sizes(self)
        T.check_exploration(self)
        if not 0.0 <= self.lam <= 1.0:
            raise ValueError(f"lam must be in [0, 1], got {self.lam}")
        if self.traces not in T.TRACES:
            raise ValueError(f"unknown traces {self.traces!r}; valid: {list(T.TRACES)}")
        if not (np.isfinite(self.trace_cutoff) and self.trace_cutoff >= 0):
            raise ValueError(f"trace_cutoff must be >= 0, got {self.trace_cutoff}")


Config = SarsaLambdaConfig


@struct.dataclass
class RunnerState:
    """What a run carries between updates (checkpointable): ``q_table`` float32[S, A],
    ``traces`` float32[N, S * A], ``env_state`` (the LogWrapper's), ``obs`` float32[N, D],
    ``action`` int32[N] (chosen at ``obs``, taken next), ``counts`` int32[n_dfa] (visits per
    DFA state), ``key`` raw uint32[2], ``update`` int32[]."""

    q_table: jax.Array
    traces: jax.Array
    env_state: Any
    obs: jax.Array
    action: jax.Array
    counts: jax.Array
    key: jax.Array
    update: jax.Array


METRIC_NAMES = ("episode_return", "episode_length", "episodes", "goal_success", "failure",
                "env_steps", "epsilon", "td_error", "nonfinite")


def choose(config: SarsaLambdaConfig, lay: T.Layout, q_table: jax.Array, s: jax.Array,
           counts: jax.Array, d: T.Draws) -> tuple[jax.Array, jax.Array, jax.Array]:
    """``(actions int32[N], counts, epsilon float32[N])``: epsilon-greedy at rows ``s``
    int32[N], each DFA state's visit counted first (the original's order)."""
    q = s % lay.n_dfa
    counts = T.visit(counts, q)
    eps = T.epsilon(config, counts[q])
    return T.egreedy(q_table[s], eps, d, config.tie_break), counts, eps


def td_update(config: SarsaLambdaConfig, lay: T.Layout, q_table: jax.Array, traces: jax.Array,
              sa: jax.Array, delta: jax.Array, done: jax.Array) -> tuple[jax.Array, jax.Array]:
    """``(q_table, traces)`` after one step: the trace of each env's pair ``sa`` (flat
    ``s * A + a``, int32[N]) set to 1 (replacing) or raised by 1, the batch-mean update of the
    TD errors ``delta`` float32[N] along the traces, then the traces decayed (zero below
    ``trace_cutoff``, all zero after an episode's end ``done`` bool[N])."""
    rows = jnp.arange(sa.shape[0])
    traces = (traces.at[rows, sa].set(1.0) if config.traces == "replacing"
              else traces.at[rows, sa].add(1.0))
    num = delta @ traces
    den = jnp.maximum(jnp.sum(jnp.minimum(traces, 1.0), axis=0), 1.0)
    q_table = q_table + config.lr * (num / den).reshape(q_table.shape)
    traces = traces * jnp.float32(config.gamma * config.lam)
    traces = jnp.where((traces < config.trace_cutoff) | done[:, None], 0.0, traces)
    return q_table, traces


def _step(config: SarsaLambdaConfig, env: Any, params: Any, lay: T.Layout):
    v_step = jax.vmap(env.step, in_axes=(0, 0, 0, None))

    def step(runner: RunnerState, x: tuple[T.Draws, jax.Array]):
        d, keys = x
        s, a = env.tabular_index(runner.obs), runner.action
        obs, env_state, reward, term, trunc, info = v_step(keys, runner.env_state, a, params)
        obs = jnp.asarray(obs, jnp.float32).reshape(obs.shape[0], -1)
        done = jnp.logical_or(term, trunc)
        s2 = env.tabular_index(obs)
        a2, counts, eps = choose(config, lay, runner.q_table, s2, runner.counts, d)
        q = runner.q_table
        target = reward + config.gamma * jnp.where(done, 0.0, q[s2, a2])
        delta = (target - q[s, a]).astype(jnp.float32)
        q, traces = td_update(config, lay, q, runner.traces, s * lay.n_actions + a, delta, done)
        runner = runner.replace(q_table=q, traces=traces, env_state=env_state, obs=obs,
                                action=a2, counts=counts)
        return runner, {**T.log_info(info), "eps": eps, "abs_delta": jnp.abs(delta)}

    return step


def _init(config: SarsaLambdaConfig, env: Any, params: Any, lay: T.Layout):
    v_reset = jax.vmap(env.reset, in_axes=(0, None))

    def init(key: jax.Array) -> RunnerState:
        key, k_env, k_act = jax.random.split(T.raw_key(key), 3)
        obs, env_state = v_reset(jax.random.split(k_env, config.num_envs), params)
        obs = jnp.asarray(obs, jnp.float32).reshape(config.num_envs, -1)
        q_table = jnp.full((lay.n_states, lay.n_actions), config.q_init, jnp.float32)
        d = T.draws(k_act, (config.num_envs,), lay.n_actions)
        action, counts, _ = choose(config, lay, q_table, env.tabular_index(obs),
                                   jnp.zeros(lay.n_dfa, jnp.int32), d)
        return RunnerState(
            q_table=q_table,
            traces=jnp.zeros((config.num_envs, lay.n_states * lay.n_actions), jnp.float32),
            env_state=env_state, obs=obs, action=action, counts=counts, key=key,
            update=jnp.int32(0))

    return init


def make_train(config: SarsaLambdaConfig, env: Any, params: Any = None) -> Trainer:
    """Build the :class:`~rbil_jax.learners.ppo.Trainer` of ``config`` for ``env`` (env
    ``params``, default if None).

    Args:
      config: the :class:`SarsaLambdaConfig`.
      env: an env with the gymnax >= 1.0 API, a discrete action space and the tabular
        protocol (e.g. a :class:`~rbil_jax.bolt.BoltWrapper` of one of the games), wrapped in a
        :class:`~rbil_jax.envs.wrappers.LogWrapper` unless it is one.

    Raises:
      ValueError: not a SarsaLambdaConfig, no tabular protocol, no discrete actions.
    """
    if not isinstance(config, SarsaLambdaConfig):
        raise ValueError(f"config must be a SarsaLambdaConfig, got {type(config).__name__}")
    env = T.logged(env)
    params = env.default_params if params is None else params
    lay = T.layout(env, params)
    init = _init(config, env, params, lay)
    update = T.table_update(config, lay, _step(config, env, params, lay))
    return T.table_trainer(config, env, init, update)

"""Toy envs with the tabular protocol and plain-Python replicas of them (and of the bolt's
step), for the tabular learners' tests.

- :class:`Chain`: states ``0..n-1`` on a line, actions 0 left / 1 right, reward 1 and
  termination on reaching ``n - 1``, a step cost; truncated at the horizon. No fluents.
- :class:`TabCorridor`: ``tests/toy_corridor.Corridor`` with ``tabular_index`` = position.
- :class:`HostChain`, :class:`HostBolted`: the same dynamics (and, for the latter, a one-goal
  bolt read from its tables: goal reward, fail reward, progress or no shaping, termination)
  written as plain Python on numpy float32, independent of the JAX code.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct
from toy_corridor import Corridor

from rbil_jax.envs.base import Box, Discrete, Environment


@struct.dataclass
class ChainState:
    pos: jax.Array
    time: jax.Array


@struct.dataclass
class ChainParams:
    max_steps_in_episode: int = 12
    step_reward: float = -0.05


class Chain(Environment):
    fluent_names = ()

    def __init__(self, n: int = 5):
        self.n = n

    @property
    def default_params(self) -> ChainParams:
        return ChainParams()

    @property
    def tabular_size(self) -> int:
        return self.n

    def tabular_index(self, obs):
        return jnp.argmax(obs, axis=-1).astype(jnp.int32)

    def reset_env(self, key, params):
        state = ChainState(pos=jnp.int32(0), time=jnp.int32(0))
        return jax.nn.one_hot(state.pos, self.n), state

    def step_env(self, key, state, action, params):
        move = jnp.where(action == 1, 1, -1)
        pos = jnp.clip(state.pos + move, 0, self.n - 1).astype(jnp.int32)
        goal = pos == self.n - 1
        reward = jnp.where(goal, 1.0, params.step_reward).astype(jnp.float32)
        new = ChainState(pos=pos, time=state.time + 1)
        return jax.nn.one_hot(pos, self.n), new, reward, goal, {}

    def fluents(self, state):
        return jnp.zeros((0,), bool)

    def action_space(self, params=None):
        return Discrete(2)

    def observation_space(self, params=None):
        return Box(0.0, 1.0, (self.n,), jnp.float32)


class TabCorridor(Corridor):
    @property
    def tabular_size(self) -> int:
        return self.length

    def tabular_index(self, obs):
        return jnp.argmax(obs, axis=-1).astype(jnp.int32)


class HostChain:
    """Plain-Python :class:`Chain` (one env)."""

    def __init__(self, n: int, horizon: int, step_reward: float):
        self.n, self.horizon, self.step_reward = n, horizon, np.float32(step_reward)
        self.reset()

    def reset(self) -> int:
        self.pos, self.t = 0, 0
        return self.index()

    def index(self) -> int:
        return self.pos

    def step(self, action: int):
        """``(index after the step or after the reset, reward, done, final index)``."""
        self.pos = min(max(self.pos + (1 if action == 1 else -1), 0), self.n - 1)
        self.t += 1
        goal = self.pos == self.n - 1
        reward = np.float32(1.0) if goal else self.step_reward
        done = goal or self.t >= self.horizon
        final = self.index()
        return (self.reset() if done else final), reward, done, final


class HostBolted:
    """Plain-Python :class:`TabCorridor` with a one-goal bolt, reading the bolt's tables as
    data (transitions, accepting, sink, potentials, goal reward) and its options."""

    def __init__(self, benv, horizon: int, reward_scale: float = 0.0):
        t = benv.tables
        self.reward_scale = np.float32(reward_scale)
        self.trans = np.asarray(t.transitions[0])
        self.acc = np.asarray(t.accepting[0])
        self.sink = np.asarray(t.sink[0])
        self.phi = np.asarray(t.potential[0], np.float32)
        self.q0 = int(t.initial[0])
        self.goal_reward = np.float32(t.rewards[0])
        self.fail_reward = np.float32(t.fail_reward)
        self.mode, self.term = t.shaping_mode, t.terminate_on
        self.n_q = int(t.n_states[0])
        self.length, self.horizon = benv.env.length, horizon
        self.reset()

    def reset(self) -> int:
        self.pos, self.t, self.q, self.paid = 0, 0, self.q0, False
        return self.index()

    def index(self) -> int:
        return self.pos * self.n_q + self.q

    def bolt(self, q: int, paid: bool, symbol: int, env_done: bool, time_limit: bool):
        """The bolt's transition from ``q``: ``(q', bolt reward incl. shaping, ends)``."""
        q2 = int(self.trans[q, symbol])
        acc, failed = bool(self.acc[q2]), bool(self.sink[q2])
        r = self.goal_reward if (acc and not paid) else np.float32(0.0)
        if self.fail_reward and failed and not self.sink[q]:
            r = r + self.fail_reward
        ends_bolt = {"accept": acc, "fail": failed, "accept_or_fail": acc or failed,
                     "never": False}[self.term]
        ends = env_done or ends_bolt or time_limit
        if self.mode == "progress":
            shaping = (self.phi[q] if self.sink[q2] else self.phi[q2]) - self.phi[q]
        else:
            shaping = np.float32(0.0)
        return q2, r, shaping, env_done or ends_bolt, ends

    def step(self, action: int):
        """``(index after the step or reset, reward, done, final index, symbol, env reward,
        time limit)``."""
        move = -1 if action == 0 else (1 if action == 1 else 0)
        self.pos = min(max(self.pos + move, 0), self.length - 1)
        self.t += 1
        beep = action == 2
        a = beep and self.pos == self.length - 1
        b = beep and self.pos == 0
        symbol = int(a) | (int(b) << 1)
        env_r = self.reward_scale * np.float32(a)
        limit = self.t >= self.horizon
        q2, r, shaping, _, ends = self.bolt(self.q, self.paid, symbol, False, limit)
        reward = (env_r + r) + shaping
        self.paid = self.paid or bool(self.acc[q2])
        self.q = q2
        final = self.index()
        return (self.reset() if ends else final), reward, ends, final, symbol, env_r, limit


def host_draws(draws):
    """A :class:`rbil_jax.learners.tabular.Draws` as numpy arrays."""
    return tuple(np.asarray(x) for x in draws)


def host_eps(cfg, visits: int) -> np.float32:
    if cfg.eps_steps == 0:
        return np.float32(cfg.eps_end)
    slope = np.float32((cfg.eps_start - cfg.eps_end) / cfg.eps_steps)
    return max(np.float32(cfg.eps_end), np.float32(cfg.eps_start) - slope * np.float32(visits))


def host_choose(cfg, q_table, rows, counts, explore, rand, tie, n_dfa):
    """Epsilon-greedy actions of the rows (every env's DFA visit counted first)."""
    for s in rows:
        counts[s % n_dfa] += 1
    actions = []
    for n, s in enumerate(rows):
        eps = host_eps(cfg, counts[s % n_dfa])
        qs = q_table[s]
        if cfg.tie_break == "first":
            best = int(np.argmax(qs))
        else:
            cand = np.flatnonzero(qs == qs.max())
            best = int(cand[np.argmax(tie[n][cand])])
        actions.append(int(rand[n]) if explore[n] < eps else best)
    return actions

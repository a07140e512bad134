"""DQN with counterfactual updates over the bolt's DFA states, for feature spaces too large for
a table; the whole run is one jittable function of a key.

The function-approximation variant of :mod:`rbil_jax.learners.q_crm` (Toro Icarte et al.'s
deep CRM): a Q-network over the bolted observation ``[env obs, one-hot DFA states]``, a replay
buffer of the env's transitions ``(obs, a, obs', symbol, env reward, env termination, time
limit)`` and, per gradient step, a minibatch of ``batch_size`` of them replayed from **every**
joint DFA state: one ``vmap`` of :func:`rbil_jax.learners.q_crm.counterfactual` builds the
``batch_size * n_dfa`` targets ``r_q + gamma (1 - terminated_q) max_a' Q_target([obs',
onehot(delta(q, symbol))], a')`` (the time limit bootstraps, as in ``q_crm``). Huber loss,
Adam with global-norm clipping, a target network copied every ``target_every`` gradient steps,
epsilon-greedy behaviour annealed over the visits of each DFA state
(:func:`rbil_jax.learners.tabular.epsilon`); learning starts after ``learning_starts`` env
steps.

``make_train(config, env, params)`` returns a :class:`rbil_jax.learners.ppo.Trainer` (network:
the flax :class:`QNetwork`, policy: its parameters); ``env`` must be bolted (it need not have
the tabular protocol).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax import struct
from flax.training.train_state import TrainState

from rbil_jax.bolt import BoltTables, dfa_one_hot, dfa_size, dfa_states, fluent_bits
from rbil_jax.envs.base import one_hot_index
from rbil_jax.learners import tabular as T
from rbil_jax.learners.budget import StepBudget
from rbil_jax.learners.ppo import Trainer
from rbil_jax.learners.q_crm import counterfactual


@dataclasses.dataclass(frozen=True)
class DQNCRMConfig(StepBudget):
    """DQN + CRM hyper-parameters (frozen; validated on construction).

    One update is ``num_steps`` vectorised steps of ``num_envs`` envs, each followed by one
    gradient step on ``batch_size`` replayed transitions (times the DFA states) once the buffer
    holds ``learning_starts`` env steps. ``buffer_size`` transitions are kept (oldest
    overwritten); the target network is copied every ``target_every`` gradient steps.
    Exploration and ``eval_epsilon`` as in :class:`rbil_jax.learners.q_crm.QCRMConfig`.

    Raises:
      ValueError: a bad size, rate, probability or choice (named).
    """

    num_envs: int = 8
    num_steps: int = 16
    total_timesteps: int = 200_000
    gamma: float = 0.99
    lr: float = 5e-4
    hidden_sizes: tuple[int, ...] = (128, 128)
    buffer_size: int = 50_000
    batch_size: int = 32
    learning_starts: int = 1_000
    target_every: int = 250
    max_grad_norm: float = 10.0
    eps_start: float = 1.0
    eps_end: float = 0.05
    eps_steps: int = 5_000
    tie_break: str = "first"
    eval_epsilon: float = 0.0

    def __post_init__(self):
        T.check_sizes(self)
        T.check_exploration(self)
        object.__setattr__(self, "hidden_sizes", tuple(int(h) for h in self.hidden_sizes))
        for name in ("buffer_size", "batch_size", "learning_starts", "target_every"):
            v = getattr(self, name)
            if not isinstance(v, int | np.integer) or v < 1:
                raise ValueError(f"{name} must be a positive integer, got {v!r}")
        if not self.hidden_sizes or min(self.hidden_sizes) < 1:
            raise ValueError(f"hidden_sizes must be positive, got {self.hidden_sizes}")
        if not (np.isfinite(self.max_grad_norm) and self.max_grad_norm > 0):
            raise ValueError(f"max_grad_norm must be positive, got {self.max_grad_norm}")



Config = DQNCRMConfig


class QNetwork(nn.Module):
    """An MLP ``obs [..., D] -> Q-values [..., A]`` (ReLU hidden layers)."""

    n_actions: int
    hidden_sizes: tuple[int, ...]

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        for h in self.hidden_sizes:
            x = nn.relu(nn.Dense(h)(x))
        return nn.Dense(self.n_actions)(x)


@struct.dataclass
class Buffer:
    """A ring buffer of ``B`` env transitions: ``obs``, ``next_obs`` float32[B, D] (the env's
    part, before the reset), ``action``, ``symbol`` int32[B], ``reward`` float32[B] (the
    env's), ``terminated``, ``time_limit`` bool[B]; ``size`` and ``ptr`` int32[]."""

    obs: jax.Array
    action: jax.Array
    next_obs: jax.Array
    symbol: jax.Array
    reward: jax.Array
    terminated: jax.Array
    time_limit: jax.Array
    size: jax.Array
    ptr: jax.Array


@struct.dataclass
class RunnerState:
    """What a run carries between updates (checkpointable): ``train_state`` (the Q-network),
    ``target`` (its target parameters), ``buffer``, ``env_state`` (the LogWrapper's), ``obs``
    float32[N, D], ``counts`` int32[n_dfa], ``key`` raw uint32[2], ``update`` int32[]."""

    train_state: TrainState
    target: Any
    buffer: Buffer
    env_state: Any
    obs: jax.Array
    counts: jax.Array
    key: jax.Array
    update: jax.Array


@dataclasses.dataclass(frozen=True)
class _Setup:
    config: DQNCRMConfig
    env: Any
    params: Any
    network: QNetwork
    tables: BoltTables
    env_dim: int
    n_actions: int


def dfa_of(setup: _Setup, obs: jax.Array) -> jax.Array:
    """``int32[...]`` joint DFA index of bolted observations ``[..., D]``."""
    return one_hot_index(obs, setup.tables.n_states, offset=setup.env_dim)


def cf_batch(setup: _Setup, b: Buffer, rows: jax.Array):
    """The counterfactual minibatch of buffer ``rows`` int32[M]: ``(obs [M, Q, D], action
    [M], reward [M, Q], next_obs [M, Q, D], terminated [M, Q])`` over every joint DFA state."""
    tables, n_q = setup.tables, dfa_size(setup.tables)
    cf = jax.vmap(counterfactual, in_axes=(None, 0, 0, 0, 0))(
        tables, b.symbol[rows], b.reward[rows], b.terminated[rows], b.time_limit[rows])
    hot = jax.vmap(lambda q: dfa_one_hot(tables, dfa_states(tables, q)))
    q_all = hot(jnp.arange(n_q, dtype=jnp.int32))  # [Q, sum Q_g]
    q_next = hot(cf.next_q.reshape(-1)).reshape(cf.next_q.shape + (-1,))  # [M, Q, sum Q_g]
    m = rows.shape[0]
    obs = jnp.concatenate([jnp.broadcast_to(b.obs[rows][:, None], (m, n_q, setup.env_dim)),
                           jnp.broadcast_to(q_all[None], (m,) + q_all.shape)], -1)
    nxt = jnp.concatenate([jnp.broadcast_to(b.next_obs[rows][:, None],
                                            (m, n_q, setup.env_dim)), q_next], -1)
    return obs, b.action[rows], cf.reward, nxt, cf.done


def dqn_loss(setup: _Setup):
    """``loss(params, target, batch) -> mean Huber TD error`` over a :func:`cf_batch`."""
    net, gamma = setup.network, setup.config.gamma

    def loss(params, target, batch):
        obs, action, reward, nxt, done = batch
        q = net.apply(params, obs)  # [M, Q, A]
        q_sa = jnp.take_along_axis(q, action[:, None, None].repeat(q.shape[1], 1), -1)[..., 0]
        boot = jnp.max(net.apply(target, nxt), axis=-1)
        y = jax.lax.stop_gradient(reward + gamma * jnp.where(done, 0.0, boot))
        return jnp.mean(optax.huber_loss(q_sa, y))

    return loss


def _store(b: Buffer, n: int, **items: jax.Array) -> Buffer:
    idx = (b.ptr + jnp.arange(n)) % b.action.shape[0]
    new = {k: getattr(b, k).at[idx].set(v) for k, v in items.items()}
    return b.replace(**new, size=jnp.minimum(b.size + n, b.action.shape[0]),
                     ptr=(b.ptr + n) % b.action.shape[0])


def _train(setup: _Setup, runner: RunnerState, key: jax.Array):
    """One gradient step (once the buffer holds ``learning_starts``): ``(runner, loss)``."""
    config = setup.config
    grad_fn = jax.value_and_grad(dqn_loss(setup))

    def step(ts: TrainState, target: Any):
        rows = jax.random.randint(key, (config.batch_size,), 0, runner.buffer.size)
        loss, grads = grad_fn(ts.params, target, cf_batch(setup, runner.buffer, rows))
        ts = ts.apply_gradients(grads=grads)
        target = jax.tree.map(lambda t, p: jnp.where(ts.step % config.target_every == 0, p, t),
                              target, ts.params)
        return ts, target, loss

    def skip(ts: TrainState, target: Any):
        return ts, target, jnp.float32(0.0)

    ready = runner.buffer.size >= config.learning_starts
    ts, target, loss = jax.lax.cond(ready, step, skip, runner.train_state, runner.target)
    return runner.replace(train_state=ts, target=target), loss


def _step(setup: _Setup):
    config, env, params = setup.config, setup.env, setup.params
    v_step = jax.vmap(env.step, in_axes=(0, 0, 0, None))

    def step(runner: RunnerState, x):
        d, keys, k_train = x
        q = dfa_of(setup, runner.obs)
        counts = T.visit(runner.counts, q)
        eps = T.epsilon(config, counts[q])
        a = T.egreedy(setup.network.apply(runner.train_state.params, runner.obs), eps, d,
                      config.tie_break)
        obs, env_state, _, _, _, info = v_step(keys, runner.env_state, a, params)
        obs = jnp.asarray(obs, jnp.float32).reshape(obs.shape[0], -1)
        final = jnp.asarray(info["final_observation"], jnp.float32).reshape(obs.shape)
        buffer = _store(runner.buffer, config.num_envs, obs=runner.obs[:, :setup.env_dim],
                        action=a, next_obs=final[:, :setup.env_dim],
                        symbol=fluent_bits(info["fluents"]), reward=info["env_reward"],
                        terminated=info["env_terminated"], time_limit=info["env_time_limit"])
        runner = runner.replace(buffer=buffer, env_state=env_state, obs=obs, counts=counts)
        runner, loss = _train(setup, runner, k_train)
        return runner, {**T.log_info(info), "eps": eps, "loss": loss}

    return step


def _update(setup: _Setup):
    config, step = setup.config, _step(setup)

    def update(runner: RunnerState):
        key, k_train = jax.random.split(runner.key)
        key, d, keys = T.update_draws(key, config.num_steps, config.num_envs, setup.n_actions)
        runner, steps = jax.lax.scan(step, runner,
                                     (d, keys, jax.random.split(k_train, config.num_steps)))
        params_ok = jnp.all(jnp.stack([jnp.all(jnp.isfinite(p))
                                       for p in jax.tree.leaves(runner.train_state.params)]))
        metrics = {**T.episode_metrics(steps), "env_steps": config.batch_size * (runner.update + 1),
                   "epsilon": steps["eps"].mean(), "loss": steps["loss"].mean(),
                   "nonfinite": jnp.logical_not(params_ok)}
        return runner.replace(key=key, update=runner.update + 1), metrics

    return update


def _init(setup: _Setup, tx: Any):
    config, env = setup.config, setup.env
    v_reset = jax.vmap(env.reset, in_axes=(0, None))

    def init(key: jax.Array) -> RunnerState:
        key, k_env, k_net = jax.random.split(T.raw_key(key), 3)
        obs, env_state = v_reset(jax.random.split(k_env, config.num_envs), setup.params)
        obs = jnp.asarray(obs, jnp.float32).reshape(config.num_envs, -1)
        net_params = setup.network.init(k_net, obs[:1])
        n, dim = config.buffer_size, setup.env_dim
        buffer = Buffer(obs=jnp.zeros((n, dim)), action=jnp.zeros(n, jnp.int32),
                        next_obs=jnp.zeros((n, dim)), symbol=jnp.zeros(n, jnp.int32),
                        reward=jnp.zeros(n), terminated=jnp.zeros(n, bool),
                        time_limit=jnp.zeros(n, bool), size=jnp.int32(0), ptr=jnp.int32(0))
        return RunnerState(
            train_state=TrainState.create(apply_fn=setup.network.apply, params=net_params,
                                          tx=tx),
            target=net_params, buffer=buffer, env_state=env_state, obs=obs,
            counts=jnp.zeros(dfa_size(setup.tables), jnp.int32), key=key, update=jnp.int32(0))

    return init


def actor(network: QNetwork, params: Any, greedy: bool, eval_epsilon: float):
    """``act(key, obs [N, D]) -> int32[N]``: argmax of the network's Q-values (with
    ``eval_epsilon`` random actions unless ``greedy``)."""

    def act(key: jax.Array, obs: jax.Array) -> jax.Array:
        q = network.apply(params, obs)
        if greedy:
            return T.greedy(q, None)
        d = T.draws(key, q.shape[:1], q.shape[-1])
        return T.egreedy(q, jnp.full(q.shape[:1], eval_epsilon, jnp.float32), d, "random")

    return act


def make_train(config: DQNCRMConfig, env: Any, params: Any = None) -> Trainer:
    """Build the :class:`~rbil_jax.learners.ppo.Trainer` of ``config`` for ``env`` (env
    ``params``, default if None).

    Args:
      config: the :class:`DQNCRMConfig`.
      env: a :class:`~rbil_jax.bolt.BoltWrapper` (in a LogWrapper or not) with a discrete
        action space.

    Raises:
      ValueError: not a DQNCRMConfig, an env without a bolt or without discrete actions.
    """
    if not isinstance(config, DQNCRMConfig):
        raise ValueError(f"config must be a DQNCRMConfig, got {type(config).__name__}")
    bolted = T.bolted_outcome(env)
    env = T.logged(bolted)
    params = env.default_params if params is None else params
    space = env.action_space(params)
    if not hasattr(space, "n"):
        raise ValueError(f"DQN needs a discrete action space, got {space}")
    obs_dim = int(np.prod(env.observation_space(params).shape))
    network = QNetwork(int(space.n), config.hidden_sizes)
    setup = _Setup(config, env, params, network, bolted.tables,
                   obs_dim - bolted.dfa_one_hot_size, int(space.n))
    tx = optax.chain(optax.clip_by_global_norm(config.max_grad_norm),
                     optax.adam(config.lr))
    init, update = _init(setup, tx), _update(setup)
    return Trainer(init=init, update=update, train=T.scan_train(init, update, config.num_updates),
                   network=network, policy=lambda runner: runner.train_state.params,
                   actor=lambda p, greedy=False: actor(network, p, greedy, config.eval_epsilon))

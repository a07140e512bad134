"""Batched PPO for discrete actions; the whole training run is one jittable function of a key.

The structure follows PureJaxRL's (Lu et al. 2022): :func:`make_train` returns a
:class:`Trainer` whose ``train(key)`` runs ``num_updates`` updates in one ``lax.scan``. One
update is a rollout (:func:`rollout_step`: ``num_steps`` vmapped env steps in a scan), GAE
(:func:`gae`: a reverse scan), then ``update_epochs`` epochs (:func:`epoch_step`) over
``num_minibatches`` shuffled minibatches of the clipped loss (:func:`ppo_loss`).
``jax.jit(trainer.train)(key)`` trains one agent and ``jax.jit(jax.vmap(trainer.train))(keys)``
many seeds in one call.

The env is any env with the gymnax >= 1.0 API (``reset``, auto-resetting ``step`` returning
``obs, state, reward, terminated, truncated, info``), e.g. a :class:`rbil_jax.BoltWrapper` or a
gymnax env. Truncation is treated as termination (no bootstrapping past a time limit), as in
PureJaxRL. Episode statistics come from :class:`rbil_jax.envs.wrappers.LogWrapper` (the env is
wrapped in one unless it is one already): the trainer reads nothing else of the env's info.

Training can be split into chunks and checkpointed: ``trainer.init(key) -> RunnerState``,
``trainer.update(runner) -> (runner, metrics)``, :func:`rbil_jax.io.save_checkpoint` /
:func:`rbil_jax.io.load_checkpoint`; the run resumed from a checkpoint is the same as the
uninterrupted one (the key, optimiser count, env states and counts are all in
:class:`RunnerState`).
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax import struct
from flax.training.train_state import TrainState

from rbil_jax import prng
from rbil_jax.envs.wrappers import LogWrapper
from rbil_jax.learners.budget import StepBudget
from rbil_jax.learners.networks import ActorCritic, Network, make_network
from rbil_jax.learners.novelty import Novelty, NoveltyBonus

# --------------------------------------------------------------------------------------------
# configuration
# --------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Polish:
    """A polishing phase at the end of a run (``PPOConfig.polish``).

    The run's last ``share`` of its updates (:meth:`updates`) restart the learning rate at
    ``lr`` (annealed to 0 over the phase under ``PPOConfig.anneal_lr``), scale ``ent_coef``,
    ``uniform_coef`` and the novelty bonus by ``reg_scale``, and restart Adam's moments from
    zero, as a fine-tune of the saved policy would. The main phase explores with the
    regularisation a task needs; the polish makes the policy it found precise. Where a
    self-sizing budget's plateau rule would stop the main phase early, the pipeline starts the
    polish there instead (the trainer's ``polish``) and ends the run when it is done.

    Raises:
      ValueError: ``share`` outside ``(0, 1)``, a non-positive ``lr``, a negative
        ``reg_scale``.
    """

    share: float
    lr: float = 3e-4
    reg_scale: float = 0.1

    def __post_init__(self):
        if not (np.isfinite(self.share) and 0.0 < self.share < 1.0):
            raise ValueError(f"Polish.share must be in (0, 1), got {self.share}")
        if not (np.isfinite(self.lr) and self.lr > 0):
            raise ValueError(f"Polish.lr must be a positive finite number, got {self.lr}")
        if not (np.isfinite(self.reg_scale) and self.reg_scale >= 0):
            raise ValueError(f"Polish.reg_scale must be >= 0, got {self.reg_scale}")

    def updates(self, num_updates: int) -> int:
        """The phase's updates: ``share`` of ``num_updates``, rounded, at least 1 and at most
        ``num_updates - 1`` (0 in a run of one update)."""
        return min(num_updates - 1, max(1, round(self.share * num_updates)))


@dataclasses.dataclass(frozen=True)
class PPOConfig(StepBudget):
    """PPO hyper-parameters (frozen; validated on construction).

    The first thirteen are PureJaxRL's. ``total_timesteps`` is rounded down to whole updates of
    ``num_envs * num_steps`` env steps; the batch of one update must split into
    ``num_minibatches`` equal minibatches. The others:

    - ``network``: the actor-critic's shape (:class:`~rbil_jax.learners.networks.Network`,
      including per-DFA-state heads).
    - ``uniform_coef``: adds ``uniform_coef * CE(U, pi) = -uniform_coef * mean_a log pi(a|s)``
      to the loss, a log barrier whose gradient on an action of probability ``p`` tends to
      ``-uniform_coef / A``: no action's probability collapses to 0 (the entropy bonus's
      gradient on such an action is ``~ p log p``).
    - ``polish``: a final phase with a fresh learning rate and less regularisation
      (:class:`Polish`), or ``None``.
    - ``novelty``: a count-based exploration bonus
      (:class:`~rbil_jax.learners.novelty.Novelty`), or ``None``; it is added to the training
      reward, not to the logged ``episode_return``.

    Raises:
      ValueError: a non-positive size, a batch not divisible by ``num_minibatches``, fewer
        timesteps than one update, a rate or coefficient out of range, a piece of the wrong
        type.
    """

    num_envs: int = 16
    num_steps: int = 128
    total_timesteps: int = 500_000
    update_epochs: int = 4
    num_minibatches: int = 4
    lr: float = 2.5e-4
    anneal_lr: bool = True
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip_eps: float = 0.2
    ent_coef: float = 0.01
    vf_coef: float = 0.5
    max_grad_norm: float = 0.5
    network: Network = Network()
    uniform_coef: float = 0.0
    polish: Polish | None = None
    novelty: Novelty | None = None

    def __post_init__(self):
        object.__setattr__(self, "total_timesteps", int(self.total_timesteps))
        for name in ("num_envs", "num_steps", "update_epochs", "num_minibatches"):
            v = getattr(self, name)
            if not isinstance(v, int | np.integer) or v < 1:
                raise ValueError(f"{name} must be a positive integer, got {v!r}")
        if self.batch_size % self.num_minibatches:
            raise ValueError(
                f"num_envs * num_steps = {self.batch_size} is not divisible by "
                f"num_minibatches = {self.num_minibatches}"
            )
        if self.total_timesteps < self.batch_size:
            raise ValueError(
                f"total_timesteps = {self.total_timesteps} is less than one update "
                f"(num_envs * num_steps = {self.batch_size})"
            )
        _check_ranges(self)
        for name, kind in (("network", Network), ("polish", Polish), ("novelty", Novelty)):
            v = getattr(self, name)
            if not (isinstance(v, kind) or (v is None and name != "network")):
                raise ValueError(f"{name} must be a {kind.__name__}"
                                 f"{'' if name == 'network' else ' or None'}, got {v!r}")


    @property
    def minibatch_size(self) -> int:
        return self.batch_size // self.num_minibatches


    @property
    def polish_updates(self) -> int:
        """Updates of the polishing phase (0 without one)."""
        return 0 if self.polish is None else self.polish.updates(self.num_updates)


def _check_ranges(c: PPOConfig) -> None:
    if not (np.isfinite(c.lr) and c.lr > 0):
        raise ValueError(f"lr must be a positive finite number, got {c.lr}")
    for name in ("gamma", "gae_lambda"):
        if not 0.0 <= getattr(c, name) <= 1.0:
            raise ValueError(f"{name} must be in [0, 1], got {getattr(c, name)}")
    for name in ("clip_eps", "max_grad_norm"):
        if not (np.isfinite(getattr(c, name)) and getattr(c, name) > 0):
            raise ValueError(f"{name} must be positive, got {getattr(c, name)}")
    for name in ("ent_coef", "vf_coef", "uniform_coef"):
        if not (np.isfinite(getattr(c, name)) and getattr(c, name) >= 0):
            raise ValueError(f"{name} must be >= 0, got {getattr(c, name)}")


# --------------------------------------------------------------------------------------------
# state and results
# --------------------------------------------------------------------------------------------


@struct.dataclass
class RunnerState:
    """Everything a training run carries between updates (checkpointable).

    ``obs`` float32[N, D] (bool[N, D] for a bool observation); ``key`` raw uint32[2];
    ``update`` int32[] updates done so far; ``counts`` int32[2**novelty.bits] the visits per
    SimHash bucket (int32[1], unused, without a novelty bonus). ``env_state`` is the
    :class:`~rbil_jax.envs.wrappers.LogWrapper`'s state (it holds the running episode return
    and length).
    """

    train_state: TrainState
    env_state: Any
    obs: jax.Array
    key: jax.Array
    update: jax.Array
    counts: jax.Array


@struct.dataclass
class TrainResult:
    """``runner_state`` at the end and ``metrics``: dict of arrays, one row per update."""

    runner_state: RunnerState
    metrics: dict[str, jax.Array]

    @property
    def params(self) -> Any:
        """The actor-critic parameters."""
        return self.runner_state.train_state.params


class Trainer(NamedTuple):
    """What :func:`make_train` returns (every learner's trainer has these fields).

    Attributes:
      init: ``init(key) -> RunnerState`` (raw ``uint32[2]`` or typed key).
      update: ``update(runner) -> (runner, metrics)``: one update and its metrics
        (:data:`METRIC_NAMES`, each a scalar); jittable, scannable.
      train: ``train(key) -> TrainResult``: ``init`` then ``config.num_updates`` updates.
      network: the flax :class:`~rbil_jax.learners.networks.ActorCritic`.
      policy: ``policy(runner) -> params``, the policy's parameters in a runner state.
      actor: ``actor(params, greedy) -> act(key, obs [N, D]) -> int32[N]``, the policy as an
        actor (sampled, or argmax with ``greedy``).
      polish: ``polish(runner) -> runner`` starting the polishing phase at the runner's next
        update (jittable, vmappable); None for a learner or config without one.
      polish_from: ``polish_from(runner) -> int | None`` (host): the update at which the
        runner's polishing phase began (or begins next), None before it.
      polish_updates: the polishing phase's length in updates (0 without one).
    """

    init: Callable[[jax.Array], RunnerState]
    update: Callable[[RunnerState], tuple[RunnerState, dict[str, jax.Array]]]
    train: Callable[[jax.Array], TrainResult]
    network: ActorCritic
    policy: Callable[[RunnerState], Any]
    actor: Callable[[Any, bool], Callable[[jax.Array, jax.Array], jax.Array]]
    polish: Callable[[RunnerState], RunnerState] | None = None
    polish_from: Callable[[RunnerState], int | None] | None = None
    polish_updates: int = 0


METRIC_NAMES = (
    "episode_return", "episode_length", "episodes", "goal_success", "failure", "reward",
    "actor_loss", "value_loss", "entropy", "approx_kl", "env_steps", "novelty_bonus",
    "nonfinite",
)


def check_finite(metrics: dict[str, Any]) -> None:
    """Raise ``FloatingPointError`` naming the first update whose loss or parameters were not
    finite (``metrics["nonfinite"]``, any leading batch dims such as seeds allowed). A
    non-finite gradient always leaves the parameters so (the global-norm clip turns it into
    NaNs everywhere and Adam keeps them)."""
    flag = np.asarray(metrics["nonfinite"])
    if flag.any():
        bad = np.argwhere(flag)[0]
        where = f"update {int(bad[-1])}" + (f" of seed index {tuple(bad[:-1])}" if len(bad) > 1
                                             else "")
        raise FloatingPointError(
            f"PPO produced non-finite loss or gradients at {where} (counting from 0); "
            "check the env rewards/observations and the learning rate"
        )


# --------------------------------------------------------------------------------------------
# the pieces of an update
# --------------------------------------------------------------------------------------------


def flat(x: jax.Array, batch_dims: int) -> jax.Array:
    """``x`` flattened after ``batch_dims``: ``bool`` kept ``bool`` (a quarter of the bytes to
    store and to gather per minibatch), anything else as ``float32``."""
    x = jnp.reshape(x, x.shape[:batch_dims] + (-1,))
    return x if x.dtype == jnp.bool_ else x.astype(jnp.float32)


def pick(logp_all: jax.Array, action: jax.Array) -> jax.Array:
    """``float32[B]`` ``logp_all[b, action[b]]`` as a masked sum: no gather, so its gradient
    is no scatter (both slow on XLA:CPU)."""
    hit = action[..., None] == jnp.arange(logp_all.shape[-1], dtype=action.dtype)
    return jnp.sum(jnp.where(hit, logp_all, 0.0), axis=-1)


def permutation(key: jax.Array, n: int) -> jax.Array:
    """A random permutation ``int32[n]`` of ``arange(n)``, by sorting packed ``uint32`` words.

    Each round draws ``32 - b`` random bits per element (``b = bit_length(n - 1)``), packs them
    above the element's ``b`` index bits and sorts the words: one single-operand sort, several
    times faster on XLA:CPU than the key/value sort of ``jax.random.permutation``. Rounds are
    added until ``2 b`` random bits are drawn in all, so ties are broken again; the packed
    words are distinct, so an unstable sort is exact. For ``n > 2**22`` this falls back to
    ``jax.random.permutation``.
    """
    b = max(1, int(n - 1).bit_length())
    free = 32 - b
    if free < 10:
        return jax.random.permutation(key, n)
    rounds = -(-2 * b // free)
    x = jnp.arange(n, dtype=jnp.uint32)
    mask = jnp.uint32((1 << b) - 1)
    for k in jax.random.split(key, rounds):
        bits = jax.random.bits(k, (n,), jnp.uint32) >> jnp.uint32(b)
        x = jax.lax.sort((bits << jnp.uint32(b)) | x, is_stable=False) & mask
    return x.astype(jnp.int32)


def gae(
    traj: dict[str, jax.Array], last_value: jax.Array, gamma: float, lam: float
) -> tuple[jax.Array, jax.Array]:
    """Generalised advantage estimates by a reverse scan.

    Args:
      traj: ``done`` bool[T, N], ``reward`` and ``value`` float32[T, N].
      last_value: float32[N], the value of the observation after the rollout.

    Returns:
      ``(advantages, value targets)``, both float32[T, N].
    """

    def body(carry, t):
        adv_next, v_next = carry
        nonterm = 1.0 - t["done"].astype(jnp.float32)
        delta = t["reward"] + gamma * v_next * nonterm - t["value"]
        adv = delta + gamma * lam * nonterm * adv_next
        return (adv, t["value"]), adv

    _, adv = jax.lax.scan(
        body, (jnp.zeros_like(last_value), last_value),
        {k: traj[k] for k in ("done", "reward", "value")}, reverse=True,
    )
    return adv, adv + traj["value"]


def ppo_loss(network: ActorCritic, config: PPOConfig) -> Callable[..., Any]:
    """``loss(params, minibatch, scale) -> (total, (pg, value_loss, entropy, approx_kl))``:
    PPO's clipped objective with normalised advantages, the clipped value loss, the entropy
    bonus and the uniform term, both regularisers times ``scale`` (:func:`reg_scale`).
    ``minibatch`` has ``obs [B, D]``, ``action int32[B]`` and float32[B] ``logp``, ``value``,
    ``adv``, ``target``."""

    def loss(net_params, mb, scale):
        logits, value = network.apply(net_params, mb["obs"])
        logp_all = jax.nn.log_softmax(logits)
        logp = pick(logp_all, mb["action"])
        v_clip = mb["value"] + jnp.clip(value - mb["value"], -config.clip_eps, config.clip_eps)
        v_loss = 0.5 * jnp.maximum(
            jnp.square(value - mb["target"]), jnp.square(v_clip - mb["target"])
        ).mean()
        log_ratio = logp - mb["logp"]
        ratio = jnp.exp(log_ratio)
        adv = (mb["adv"] - mb["adv"].mean()) / (mb["adv"].std() + 1e-8)
        pg = -jnp.minimum(
            ratio * adv, jnp.clip(ratio, 1 - config.clip_eps, 1 + config.clip_eps) * adv
        ).mean()
        entropy = -jnp.sum(jnp.exp(logp_all) * logp_all, axis=-1).mean()
        approx_kl = ((ratio - 1.0) - log_ratio).mean()
        total = pg + config.vf_coef * v_loss - scale * config.ent_coef * entropy
        if config.uniform_coef:
            # cross-entropy from the uniform distribution: -(1/A) sum_a log pi(a|s)
            total = total - scale * config.uniform_coef * logp_all.mean()
        return total, (pg, v_loss, entropy, approx_kl)

    return loss


def reg_scale(config: PPOConfig, step: jax.Array) -> Any:
    """The factor on ``ent_coef``, ``uniform_coef`` and the novelty bonus at gradient ``step``:
    1, times ``polish.reg_scale`` in the polishing phase."""
    if not config.polish_updates:
        return 1.0
    start = (config.num_updates - config.polish_updates) * _grads_per_update(config)
    return 1.0 * jnp.where(step >= start, config.polish.reg_scale, 1.0)


def _grads_per_update(config: PPOConfig) -> int:
    return config.update_epochs * config.num_minibatches


def lr_schedule(config: PPOConfig) -> Any:
    """The learning rate by gradient step: ``lr`` (linearly to 0 at the polish's start, or the
    run's end, under ``anneal_lr``), then in a polishing phase ``polish.lr`` (linearly to 0 at
    the end)."""
    total = config.num_updates * _grads_per_update(config)

    def phase(lr: float, steps: int):
        return optax.linear_schedule(lr, 0.0, steps) if config.anneal_lr else (
            optax.constant_schedule(lr))

    if not config.polish_updates:
        return phase(config.lr, total) if config.anneal_lr else config.lr
    start = (config.num_updates - config.polish_updates) * _grads_per_update(config)
    return optax.join_schedules(
        [phase(config.lr, start), phase(config.polish.lr, total - start)], [start]
    )


def polish_step(config: PPOConfig) -> int:
    """The gradient step at which the polishing phase starts (the schedules' ``start``)."""
    return (config.num_updates - config.polish_updates) * _grads_per_update(config)


def start_polish(config: PPOConfig, runner: RunnerState) -> RunnerState:
    """``runner`` moved to the polishing phase's start: its gradient step and the learning
    rate schedule's count set to :func:`polish_step` (so the next update restarts Adam and
    runs the phase's learning rate and regularisation); the update count, and so the env
    steps, are kept."""
    ts = runner.train_state
    start = polish_step(config)

    def one(node):
        if isinstance(node, optax.ScaleByScheduleState):
            return node._replace(count=jnp.full_like(node.count, start))
        return node

    opt = jax.tree.map(one, ts.opt_state,
                       is_leaf=lambda n: isinstance(n, optax.ScaleByScheduleState))
    return runner.replace(train_state=ts.replace(step=jnp.full_like(ts.step, start),
                                                 opt_state=opt))


def polish_from(config: PPOConfig, runner: RunnerState) -> int | None:
    """The update at which ``runner``'s polishing phase began (host ints), None before it."""
    start, step = polish_step(config), int(np.asarray(runner.train_state.step))
    if step < start:
        return None
    return int(np.asarray(runner.update)) - (step - start) // _grads_per_update(config)


def restart_adam(opt_state: Any, restart: jax.Array) -> Any:
    """``opt_state`` with every ``optax.ScaleByAdamState`` zeroed (count, moments) where
    ``restart`` (``bool[]``) is true; other states (the schedule's count) are kept."""

    def one(node):
        if not isinstance(node, optax.ScaleByAdamState):
            return node
        return jax.tree.map(lambda x: jnp.where(restart, jnp.zeros_like(x), x), node)

    return jax.tree.map(one, opt_state, is_leaf=lambda n: isinstance(n, optax.ScaleByAdamState))


# --------------------------------------------------------------------------------------------
# the trainer
# --------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class _Setup:
    """The static pieces an update is built from (host objects, closed over when tracing)."""

    config: PPOConfig
    env: Any
    params: Any
    network: ActorCritic
    n_actions: int
    bonus: NoveltyBonus | None
    unrolled_keys: bool
    unrolled_draws: bool
    sharding: Any

    def constrain(self, tree: Any) -> Any:
        if self.sharding is None:
            return tree
        return jax.tree.map(lambda x: jax.lax.with_sharding_constraint(x, self.sharding), tree)

    def env_step(self, keys: jax.Array, env_state: Any, action: jax.Array):
        """One vmapped, auto-resetting env step: ``(obs, state, reward, done, info)``."""
        if self.unrolled_keys:
            keys = prng.wrap(keys)
        step = jax.vmap(self.env.step, in_axes=(0, 0, 0, None))
        obs, env_state, reward, term, trunc, info = step(keys, env_state, action, self.params)
        return obs, env_state, reward, jnp.logical_or(term, trunc), info


def rollout_step(setup: _Setup) -> Callable[..., Any]:
    """``step(runner, (gumbel float32[N, A], keys uint32[N, 2])) -> (runner, transition)``:
    one vmapped env step with Gumbel-max sampled actions. The noise for the whole rollout is
    drawn at once (one RNG call per update instead of several per step: on XLA:CPU each
    threefry call is a small rolled loop whose overhead dominates at this size)."""
    network, config = setup.network, setup.config

    def step(runner: RunnerState, noise: tuple[jax.Array, jax.Array]):
        gumbel, step_keys = setup.constrain(noise)
        obs_in = runner.obs
        logits, value = network.apply(runner.train_state.params, runner.obs)
        action = jnp.argmax(logits + gumbel, axis=-1).astype(jnp.int32)
        logp = pick(jax.nn.log_softmax(logits), action)
        obs, env_state, reward, done, info = setup.env_step(step_keys, runner.env_state, action)
        obs = setup.constrain(flat(obs, 1))
        done = jnp.asarray(done, bool)
        reward = jnp.asarray(reward, jnp.float32)
        counts, bonus = runner.counts, jnp.zeros_like(reward)
        if setup.bonus is not None:
            counts, bonus = setup.bonus.apply(
                counts, obs, done, reg_scale(config, runner.train_state.step))
            reward = reward + bonus
        runner = runner.replace(env_state=setup.constrain(env_state), obs=obs, counts=counts)
        transition = {
            "obs": obs_in, "action": action, "logp": logp,
            "value": value, "reward": reward, "done": done, "bonus": bonus,
            "ret": info["returned_episode_return"], "len": info["returned_episode_length"],
            "succ": info["returned_episode_success"], "fail": info["returned_episode_failure"],
        }
        return runner, transition

    return step


def epoch_step(setup: _Setup) -> Callable[..., Any]:
    """``epoch((train_state, key, batch), _) -> ((train_state, key, batch), aux)``: one pass
    over ``num_minibatches`` minibatches of a fresh permutation of the batch (``[B, ...]``
    arrays); ``aux`` stacks each minibatch's ``(pg, value_loss, entropy, approx_kl,
    nonfinite)``."""
    config = setup.config
    grad_fn = jax.value_and_grad(ppo_loss(setup.network, config), has_aux=True)

    def epoch(carry, _):
        ts, key, batch = carry
        key, k_perm = jax.random.split(key)
        idx = permutation(k_perm, config.batch_size).reshape(
            config.num_minibatches, config.minibatch_size)

        def minibatch(ts: TrainState, rows: jax.Array):
            # gather this minibatch's rows only (no shuffled copy of the whole batch)
            mb = jax.tree.map(lambda x: jnp.take(x, rows, axis=0, mode="clip"), batch)
            (total, aux), grads = grad_fn(ts.params, mb, reg_scale(config, ts.step))
            return ts.apply_gradients(grads=grads), (*aux, jnp.logical_not(jnp.isfinite(total)))

        ts, aux = jax.lax.scan(minibatch, ts, idx)
        return (ts, key, batch), aux

    return epoch


def _update_keys(setup: _Setup, raw_key: jax.Array):
    """The update's draws: ``(next raw key, gumbel float32[T, N, A], env-step keys
    uint32[T, N, 2], minibatch key)``, through the unrolled-hash keys where available (the same
    bits as JAX's default keys)."""
    config = setup.config
    rkey = prng.wrap(raw_key) if setup.unrolled_draws else raw_key
    key, k_act, k_step, k_upd = jax.random.split(rkey, 4)
    keys = jax.random.split(k_step, config.num_steps * config.num_envs)
    if setup.unrolled_draws:
        key, keys = jax.random.key_data(key), jax.random.key_data(keys)
    shape = (config.num_steps, config.num_envs)
    gumbel = jax.random.gumbel(k_act, shape + (setup.n_actions,), jnp.float32)
    return key, gumbel, keys.reshape(shape + keys.shape[1:]), k_upd


def _episode_metrics(traj: dict[str, jax.Array]) -> dict[str, jax.Array]:
    """Means over the episodes that ended in a rollout (NaN when none did)."""
    donef = traj["done"].astype(jnp.float32)
    n_ep = donef.sum()
    denom, nan = jnp.maximum(n_ep, 1.0), jnp.float32(jnp.nan)

    def mean(k: str) -> jax.Array:
        return jnp.where(n_ep > 0, (donef * traj[k]).sum() / denom, nan)

    return {"episode_return": mean("ret"), "episode_length": mean("len"), "episodes": n_ep,
            "goal_success": mean("succ"), "failure": mean("fail")}


def update_step(setup: _Setup) -> Callable[[RunnerState], tuple[RunnerState, dict]]:
    """``update(runner) -> (runner, metrics)``: rollout, GAE, ``update_epochs`` epochs."""
    config, network = setup.config, setup.network
    rollout, epoch = rollout_step(setup), epoch_step(setup)
    start = polish_step(config) if config.polish_updates else 0

    def update(runner: RunnerState):
        if config.polish_updates:  # the polishing phase starts with fresh Adam moments
            ts0 = runner.train_state
            runner = runner.replace(train_state=ts0.replace(
                opt_state=restart_adam(ts0.opt_state, ts0.step == start)))
        key, gumbel, step_keys, k_upd = _update_keys(setup, runner.key)
        runner, traj = jax.lax.scan(rollout, runner, (gumbel, step_keys))
        _, last_value = network.apply(runner.train_state.params, runner.obs)
        adv, target = gae(traj, last_value, config.gamma, config.gae_lambda)
        batch = {"obs": traj["obs"], "action": traj["action"], "logp": traj["logp"],
                 "value": traj["value"], "adv": adv, "target": target}
        batch = jax.tree.map(lambda x: x.reshape((config.batch_size,) + x.shape[2:]), batch)
        (ts, _, _), (pg, v_loss, ent, kl, nonfinite) = jax.lax.scan(
            epoch, (runner.train_state, k_upd, batch), None, length=config.update_epochs)
        # a non-finite gradient leaves the parameters non-finite: one check per update
        params_ok = jnp.all(jnp.stack(
            [jnp.all(jnp.isfinite(p)) for p in jax.tree.leaves(ts.params)]))
        metrics = {
            **_episode_metrics(traj),
            "actor_loss": pg.mean(), "value_loss": v_loss.mean(), "entropy": ent.mean(),
            "approx_kl": kl.mean(), "env_steps": config.batch_size * (runner.update + 1),
            "novelty_bonus": traj["bonus"].mean(), "reward": traj["reward"].mean(),
            "nonfinite": jnp.logical_or(jnp.any(nonfinite), jnp.logical_not(params_ok)),
        }
        metrics = {k: metrics[k] for k in METRIC_NAMES}
        return runner.replace(train_state=ts, key=key, update=runner.update + 1), metrics

    return update


def _init(setup: _Setup, tx: Any) -> Callable[[jax.Array], RunnerState]:
    config = setup.config
    v_reset = jax.vmap(setup.env.reset, in_axes=(0, None))

    def init(key: jax.Array) -> RunnerState:
        if jnp.issubdtype(key.dtype, jax.dtypes.prng_key):
            key = jax.random.key_data(key)
        key, k_net, k_env = jax.random.split(key, 3)
        obs, env_state = v_reset(jax.random.split(k_env, config.num_envs), setup.params)
        obs = flat(obs, 1)
        net_params = setup.network.init(k_net, obs[:1])
        counts = setup.bonus.init() if setup.bonus is not None else jnp.zeros(1, jnp.int32)
        return RunnerState(
            train_state=TrainState.create(apply_fn=setup.network.apply, params=net_params, tx=tx),
            env_state=setup.constrain(env_state), obs=setup.constrain(obs), key=key,
            update=jnp.int32(0), counts=counts,
        )

    return init


def _env_sharding(num_envs: int, devices: Sequence[Any] | None):
    devices = list(jax.local_devices() if devices is None else devices)
    if len(devices) < 2:
        return None
    if num_envs % len(devices):
        raise ValueError(
            f"num_envs = {num_envs} must be divisible by the number of devices {len(devices)}"
        )
    mesh = jax.sharding.Mesh(np.array(devices), ("envs",))
    return jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("envs"))


def _unrolled_keys_ok(env: Any, params: Any) -> bool:
    """Whether the trainer may hand ``env.step`` keys of :data:`rbil_jax.prng.UNROLLED_THREEFRY`
    (the bits of JAX's default keys, without the hash's rolled loop on the CPU): true when
    :func:`rbil_jax.prng.available` and ``env.step`` traces with such a key and returns a
    state of the structure, shapes and dtypes that ``env.reset`` gives for a raw key. An env
    that indexes raw key words, or keeps its key in the state, gets raw keys: the same draws,
    only slower."""
    if not prng.available():
        return False

    def probe(raw):
        _, state = env.reset(raw, params)
        return state, env.step(prng.wrap(raw), state, jnp.zeros((), jnp.int32), params)[1]

    try:
        before, after = jax.eval_shape(probe, jax.ShapeDtypeStruct((2,), jnp.uint32))
    except Exception:  # any failure means: give this env raw keys
        return False
    if jax.tree.structure(before) != jax.tree.structure(after):
        return False
    return all(
        a.shape == b.shape and a.dtype == b.dtype
        for a, b in zip(jax.tree.leaves(before), jax.tree.leaves(after), strict=True)
    )


def _logged(update: Callable, callback: Callable | None, log_every: int) -> Callable:
    """``update`` that also calls ``callback(update_count, metrics as floats)`` on the host
    (``jax.debug.callback``) after every ``log_every``-th update."""
    if callback is None:
        return update

    def host(u, m):
        callback(int(u), {k: float(v) for k, v in m.items()})

    def logged(runner: RunnerState):
        runner, metrics = update(runner)
        jax.lax.cond(runner.update % log_every == 0,
                     lambda: jax.debug.callback(host, runner.update, metrics), lambda: None)
        return runner, metrics

    return logged


def make_train(
    config: PPOConfig,
    env: Any,
    params: Any = None,
    callback: Callable[[int, dict[str, float]], None] | None = None,
    log_every: int = 10,
    devices: Sequence[Any] | None = None,
) -> Trainer:
    """Build the :class:`Trainer` of ``config`` for ``env`` (env ``params``, default if None).

    Args:
      config: the :class:`PPOConfig`.
      env: an env with the gymnax >= 1.0 API and a discrete action space (wrapped in a
        :class:`~rbil_jax.envs.wrappers.LogWrapper` unless it is one).
      params: env params.
      callback: optional host function ``callback(update, metrics)`` called (through
        ``jax.debug.callback``) after every ``log_every``-th update with that update's metrics
        as Python floats; e.g. :func:`print_progress`.
      devices: devices to shard the env batch over (default: this process's,
        ``jax.local_devices()``: under ``jax.distributed`` each process trains on its own);
        with two or more, ``num_envs`` must divide by their number.

    Raises:
      ValueError: not a PPOConfig, a non-discrete action space, ``log_every < 1``.
    """
    if not isinstance(config, PPOConfig):
        raise ValueError(f"config must be a PPOConfig, got {type(config).__name__}")
    if log_every < 1:
        raise ValueError(f"log_every must be >= 1, got {log_every}")
    env = env if isinstance(env, LogWrapper) else LogWrapper(env)
    params = env.default_params if params is None else params
    space = env.action_space(params)
    if not hasattr(space, "n"):
        raise ValueError(f"PPO needs a discrete action space, got {space}")
    bonus = None
    if config.novelty is not None:
        obs_shape = jax.eval_shape(env.reset, jax.random.PRNGKey(0), params)[0].shape
        bonus = NoveltyBonus.create(config.novelty, int(np.prod(obs_shape)))
    setup = _Setup(
        config, env, params, make_network(config.network, int(space.n), env), int(space.n),
        bonus, _unrolled_keys_ok(env, params), prng.available(),
        _env_sharding(config.num_envs, devices),
    )
    tx = optax.chain(optax.clip_by_global_norm(config.max_grad_norm),
                     optax.adam(lr_schedule(config), eps=1e-5))
    init = _init(setup, tx)
    update = _logged(update_step(setup), callback, log_every)

    def train(key: jax.Array) -> TrainResult:
        runner, metrics = jax.lax.scan(lambda r, _: update(r), init(key), None,
                                       length=config.num_updates)
        return TrainResult(runner_state=runner, metrics=metrics)

    polishing = bool(config.polish_updates)
    return Trainer(init=init, update=update, train=train, network=setup.network,
                   policy=lambda runner: runner.train_state.params,
                   actor=lambda p, greedy=False: actor(setup.network, p, greedy),
                   polish=functools.partial(start_polish, config) if polishing else None,
                   polish_from=functools.partial(polish_from, config) if polishing else None,
                   polish_updates=config.polish_updates)


def make_train_seeds(
    config: PPOConfig,
    env: Any,
    params: Any = None,
    devices: Sequence[Any] | None = None,
) -> Callable[[jax.Array], TrainResult]:
    """``train_seeds(keys uint32[S, 2]) -> TrainResult`` with a leading seed axis: one jitted
    ``vmap`` of a single-device ``train`` over seeds, the seeds sharded over ``devices``
    (default: this process's, ``jax.local_devices()``; ``S`` must be divisible by their number
    when there are several). Shard the seeds, not each seed's env batch: a vmapped ``train``
    whose env batch is sharded was very slow on XLA:CPU."""
    devices = list(jax.local_devices() if devices is None else devices)
    fn = jax.jit(jax.vmap(make_train(config, env, params, devices=devices[:1]).train))
    if len(devices) < 2:
        return fn
    sharding = jax.sharding.NamedSharding(
        jax.sharding.Mesh(np.array(devices), ("seeds",)), jax.sharding.PartitionSpec("seeds")
    )

    def train_seeds(keys: jax.Array) -> TrainResult:
        if keys.shape[0] % len(devices):
            raise ValueError(
                f"{keys.shape[0]} seeds cannot be split evenly over {len(devices)} devices"
            )
        return fn(jax.device_put(keys, sharding))

    return train_seeds


def run_updates(trainer: Trainer, runner: RunnerState, num_updates: int):
    """``(runner, metrics)`` after ``num_updates`` updates (one ``lax.scan``; jit it with
    ``num_updates`` static), metrics stacked one row per update."""
    return jax.lax.scan(lambda r, _: trainer.update(r), runner, None, length=int(num_updates))


def actor(network: ActorCritic, policy_params: Any, greedy: bool = False) -> Callable:
    """``act(key, obs [N, D]) -> int32[N]``: the policy's sampled (or, with ``greedy``,
    argmax) actions."""

    def act(key: jax.Array, obs: jax.Array) -> jax.Array:
        logits, _ = network.apply(policy_params, obs)
        a = jnp.argmax(logits, -1) if greedy else jax.random.categorical(key, logits)
        return a.astype(jnp.int32)

    return act


def print_progress(update: int, metrics: dict[str, float]) -> None:
    """A ready-made ``callback``: one log line per call."""
    print(
        f"update {update:5d}  steps {int(metrics['env_steps']):>9d}  "
        f"return {metrics['episode_return']:8.3f}  success {metrics['goal_success']:.3f}  "
        f"entropy {metrics['entropy']:.3f}",
        flush=True,
    )

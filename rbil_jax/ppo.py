"""Batched PPO for discrete actions; the whole training run is one jittable function of a key.

The structure follows PureJaxRL's (Lu et al. 2022): ``make_train(config, env, params)`` returns
``train(key)``; one update is a ``lax.scan`` over ``num_steps`` vmapped env steps, GAE by a
reverse scan, then ``update_epochs`` passes over ``num_minibatches`` shuffled minibatches; the
run is a ``lax.scan`` over updates. ``jax.jit(train)(key)`` trains one agent and
``jax.jit(jax.vmap(train))(keys)`` many seeds in one call.

The env is any env with the gymnax >= 1.0 API (``reset``, auto-resetting ``step`` returning
``obs, state, reward, terminated, truncated, info``), e.g. a :class:`rbil_jax.BoltWrapper` or a
gymnax env. Truncation is treated as termination (no bootstrapping past a time limit), as in
PureJaxRL. Episode statistics are tracked by the trainer itself; with a bolt, the logged
return is ``info["unshaped_reward"]`` (env + goal reward, without shaping) and success is read
from ``info["goal_reached"]``.

Training can be split into chunks and checkpointed: ``train.init(key) -> RunnerState``,
``train.run(runner, num_updates) -> (runner, metrics)`` (jittable, ``num_updates`` static),
:func:`save_checkpoint` / :func:`load_checkpoint`; the run resumed from a checkpoint is the
same as the uninterrupted one (the key, optimiser count and env states are all in
``RunnerState``).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax import struct
from flax.training.train_state import TrainState

from rbil_jax import prng

#: the metrics :attr:`PPOConfig.select_by` may name
SELECT_BY = ("goal_success", "episode_return")

ACTIVATIONS: dict[str, Callable[[jax.Array], jax.Array]] = {
    "tanh": jnp.tanh,
    "relu": nn.relu,
    "gelu": nn.gelu,
    "silu": nn.silu,
}


# --------------------------------------------------------------------------------------------
# configuration
# --------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class PPOConfig:
    """PPO hyper-parameters (frozen; validated on construction).

    ``total_timesteps`` is rounded down to whole updates of ``num_envs * num_steps`` env steps;
    the batch of one update must split into ``num_minibatches`` equal minibatches.

    Two options beyond PureJaxRL's knobs, for learners behind a restraining bolt (both off by
    default; the variant-B presets turn them on, see :data:`PRESETS`):

    - ``uniform_coef``: adds ``uniform_coef * CE(U, pi) = -uniform_coef * mean_a log pi(a|s)``
      to the loss (``KL(U || pi)`` up to a constant): a log barrier whose gradient on an action
      of probability ``p`` tends to ``-uniform_coef / A``, so no action's probability collapses
      to 0. The entropy bonus does not do this (its gradient on such an action is ``~ p log p``,
      and the turning robot keeps its entropy high by spinning in place while BEEP or USE, -1
      almost everywhere, goes to 0 before the one cell where it pays is found). A mixture
      ``(1 - eps) softmax + eps / A`` samples the rare action but learns it back slowly (the
      gradient of its log-probability is ``~ softmax / mixture``): measured, it left
      ``minecraft-diff`` at the factory with P(USE) at the floor.
    - ``dfa_heads``: one policy and value output layer per DFA state (the observation's
      trailing one-hot block, :attr:`rbil_jax.BoltWrapper.dfa_one_hot_size`, selects it; with
      several goals the selected heads add up), as QRM keeps one Q-function per reward-machine
      state (Icarte et al. 2018). With one shared output layer, what a stage teaches (never USE
      on the way to the iron) overwrites the next stage's behaviour (USE at the factory).

    ``polish_share`` (0, off, by default): the run's last ``polish_share`` of its updates
    (:attr:`polish_updates`: rounded, at least 1, at most all but the first) are a polishing
    phase: the learning rate restarts at ``polish_lr`` (annealed to 0 over the phase under
    ``anneal_lr``), ``ent_coef`` and ``uniform_coef`` are scaled by ``polish_reg_scale`` and
    Adam's moments restart from zero (as the fine-tune of a saved policy that first measured
    the gain). The main phase explores with the regularisation a task needs; the polish makes
    the policy it found precise (a sampled policy whose every step keeps a floor of
    ``~uniform_coef / A`` on wrong actions loses a long episode that needs many exact steps).

    ``novelty_coef`` (0, off, by default): a count-based exploration bonus (Tang et al. 2017,
    "#Exploration"). Each observation is hashed by :func:`simhash` into one of
    ``2**novelty_bits`` buckets (behind a bolt the observation ends with the DFA state's
    one-hot, so the counts are over (env features, DFA state)); every step that does not end
    an episode adds ``novelty_coef / sqrt(n)`` to the training reward, ``n`` the visits of the
    new observation's bucket so far in the run (counted in :class:`RunnerState`). It is scaled
    as ``ent_coef`` is (``anneal_reg``, ``polish_reg_scale``) and is not part of the logged
    ``episode_return``; ``metrics["novelty_bonus"]`` is its mean per step. It pays for reaching
    states a policy rarely sees. On breakout-ball, PPO without it learns the starts whose
    plans take 77 steps and rarely those that take 98-107 (trained on those six starts alone,
    it succeeded in about 1 training episode in 1000); with it, the preset solves all 17
    solvable starts on some seeds (``benchmarks/ball_seeds.py``, figures in
    ``benchmarks/RESULTS.md``).

    ``candidates`` (1, off, by default): best-of-``candidates`` seeds inside one run. The run
    starts ``candidates`` independent learners (own network init, env batch, novelty counts;
    ``jax.vmap`` over them) for its first :attr:`candidate_updates` updates
    (``candidate_share`` of :attr:`num_updates`, rounded, at least 1, within the main phase),
    keeps the one whose ``select_by`` metric (``"goal_success"``, the bolt's training success,
    or ``"episode_return"``) has the highest mean over the last quarter of those updates (at
    least one; ties to the lowest index), and trains only that one for the remaining updates.
    Every learner's env steps count: :attr:`env_steps` is the run's total. ``metrics`` has the
    kept learner's rows, ``metrics["env_steps"]`` counts all learners' steps so far and
    ``metrics["candidate"]`` is the kept learner's index. It guards against a seed that never
    finds what the task needs: on breakout-ball at ``novelty_coef = 2``, the best of 2 after
    the main phase (36M steps in all) lifted the worst of 4 seeds from 0.645 to 0.858 success,
    not the median (0.898 vs 0.903; ``benchmarks/ball_seeds.py``), so the preset keeps one
    learner.

    ``anneal_reg`` (off by default) decays ``ent_coef`` and ``uniform_coef`` linearly to 0 over
    the run's gradient steps (the schedule ``anneal_lr`` gives the learning rate), so a
    policy that needed them to explore ends near-deterministic where a task asks for precision.

    Raises:
      ValueError: a non-positive size, a batch not divisible by ``num_minibatches``, fewer
        timesteps than one update, a rate/coefficient out of range, an unknown activation.
    """

    num_envs: int = 16
    num_steps: int = 128
    total_timesteps: int = 500_000
    update_epochs: int = 4
    num_minibatches: int = 4
    lr: float = 2.5e-4
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip_eps: float = 0.2
    ent_coef: float = 0.01
    vf_coef: float = 0.5
    max_grad_norm: float = 0.5
    anneal_lr: bool = True
    activation: str = "tanh"
    hidden_sizes: tuple[int, ...] = (64, 64)
    uniform_coef: float = 0.0
    dfa_heads: bool = False
    anneal_reg: bool = False
    polish_share: float = 0.0
    polish_lr: float = 3e-4
    polish_reg_scale: float = 0.1
    novelty_coef: float = 0.0
    novelty_bits: int = 20
    candidates: int = 1
    candidate_share: float = 0.25
    select_by: str = "goal_success"

    def __post_init__(self):
        object.__setattr__(self, "hidden_sizes", tuple(int(h) for h in self.hidden_sizes))
        object.__setattr__(self, "total_timesteps", int(self.total_timesteps))
        for name in ("num_envs", "num_steps", "update_epochs", "num_minibatches"):
            v = getattr(self, name)
            if not isinstance(v, int | np.integer) or v < 1:
                raise ValueError(f"{name} must be a positive integer, got {v!r}")
        if not self.hidden_sizes or any(h < 1 for h in self.hidden_sizes):
            raise ValueError(f"hidden_sizes must be positive sizes, got {self.hidden_sizes}")
        batch = self.num_envs * self.num_steps
        if batch % self.num_minibatches:
            raise ValueError(
                f"num_envs * num_steps = {batch} is not divisible by num_minibatches = "
                f"{self.num_minibatches}"
            )
        if self.total_timesteps < batch:
            raise ValueError(
                f"total_timesteps = {self.total_timesteps} is less than one update "
                f"(num_envs * num_steps = {batch})"
            )
        if not (np.isfinite(self.lr) and self.lr > 0):
            raise ValueError(f"lr must be a positive finite number, got {self.lr}")
        for name in ("gamma", "gae_lambda"):
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise ValueError(f"{name} must be in [0, 1], got {v}")
        for name in ("clip_eps", "max_grad_norm"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be positive, got {v}")
        for name in ("ent_coef", "vf_coef", "uniform_coef"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"{name} must be >= 0, got {v}")
        if not (np.isfinite(self.polish_share) and 0.0 <= self.polish_share < 1.0):
            raise ValueError(f"polish_share must be in [0, 1), got {self.polish_share}")
        if not (np.isfinite(self.polish_lr) and self.polish_lr > 0):
            raise ValueError(f"polish_lr must be a positive finite number, got {self.polish_lr}")
        if not (np.isfinite(self.polish_reg_scale) and self.polish_reg_scale >= 0):
            raise ValueError(f"polish_reg_scale must be >= 0, got {self.polish_reg_scale}")
        if not (np.isfinite(self.novelty_coef) and self.novelty_coef >= 0):
            raise ValueError(f"novelty_coef must be >= 0, got {self.novelty_coef}")
        if not (isinstance(self.novelty_bits, int | np.integer) and 1 <= self.novelty_bits <= 24):
            raise ValueError(
                f"novelty_bits must be an integer in [1, 24], got {self.novelty_bits!r}"
            )
        if not (isinstance(self.candidates, int | np.integer) and self.candidates >= 1):
            raise ValueError(f"candidates must be a positive integer, got {self.candidates!r}")
        if not (np.isfinite(self.candidate_share) and 0.0 < self.candidate_share <= 1.0):
            raise ValueError(f"candidate_share must be in (0, 1], got {self.candidate_share}")
        if self.select_by not in SELECT_BY:
            raise ValueError(f"unknown select_by {self.select_by!r}; valid: {list(SELECT_BY)}")
        if self.activation not in ACTIVATIONS:
            raise ValueError(
                f"unknown activation {self.activation!r}; valid: {sorted(ACTIVATIONS)}"
            )

    @property
    def batch_size(self) -> int:
        return self.num_envs * self.num_steps

    @property
    def minibatch_size(self) -> int:
        return self.batch_size // self.num_minibatches

    @property
    def num_updates(self) -> int:
        return self.total_timesteps // self.batch_size

    @property
    def polish_updates(self) -> int:
        """Updates of the polishing phase, the run's last ones: ``polish_share`` of
        :attr:`num_updates`, rounded, at least 1 and at most ``num_updates - 1`` (0 without a
        share, or in a run of one update)."""
        if not self.polish_share:
            return 0
        n = self.num_updates
        return min(n - 1, max(1, round(self.polish_share * n)))

    @property
    def candidate_updates(self) -> int:
        """Updates run by all :attr:`candidates` learners before the best is kept:
        ``candidate_share`` of :attr:`num_updates`, rounded, at least 1 and at most the main
        phase's updates (0 with one candidate)."""
        if self.candidates == 1:
            return 0
        main = self.num_updates - self.polish_updates
        return min(main, max(1, round(self.candidate_share * self.num_updates)))

    @property
    def env_steps(self) -> int:
        """Env steps a run simulates in all: :attr:`num_updates` updates of
        :attr:`batch_size`, plus the other candidates' :attr:`candidate_updates`."""
        extra = (self.candidates - 1) * self.candidate_updates
        return (self.num_updates + extra) * self.batch_size

    def replace(self, **changes: Any) -> PPOConfig:
        return dataclasses.replace(self, **changes)


PRESETS: dict[str, PPOConfig] = {
    # Measured with the pipeline's bolt (progress shaping, goal reward 30, terminate on accept),
    # judged by the true DFA; figures and machine in benchmarks/RESULTS.md (pipeline section).
    # The variant-B learners (turning robots, a ball) need per-DFA-state heads and the uniform
    # cross-entropy term (see PPOConfig): without them PPO learns one stage of the task and
    # stops (benchmarks/presets.py measures the ablation).
    "default": PPOConfig(),
    "sapientino-omni": PPOConfig(
        num_envs=128, num_steps=64, total_timesteps=1_000_000, lr=1e-3, ent_coef=0.05,
        hidden_sizes=(128, 128),
    ),
    "sapientino-diff": PPOConfig(
        num_envs=128, num_steps=64, total_timesteps=2_000_000, lr=1e-3, ent_coef=0.05,
        hidden_sizes=(128, 128), dfa_heads=True, uniform_coef=0.03,
    ),
    "minecraft-teleport": PPOConfig(
        num_envs=128, num_steps=64, total_timesteps=400_000, lr=1e-3, ent_coef=0.03,
        hidden_sizes=(128, 128),
    ),
    "minecraft-diff": PPOConfig(
        num_envs=128, num_steps=64, total_timesteps=3_000_000, lr=1e-3, ent_coef=0.05,
        hidden_sizes=(128, 128), dfa_heads=True, uniform_coef=0.03,
    ),
    "breakout-bullets": PPOConfig(
        num_envs=128, num_steps=64, total_timesteps=1_000_000, lr=1e-3, ent_coef=0.03,
        hidden_sizes=(128, 128),
    ),
    # aiming needs a near-deterministic policy at the catch: a smaller uniform term and
    # entropy bonus than the other variant-B presets (0.03 / 0.01 left it at 0.1 success);
    # the starts whose plans take 98-107 steps are found only with the novelty bonus; 16M
    # steps with it at coef 4, then 4M of polishing (benchmarks/ball_seeds.py compares it over
    # 4 seeds with coef 1 and 2 and with the earlier 10M + 3M polish without the bonus)
    "breakout-ball": PPOConfig(
        num_envs=128, num_steps=64, total_timesteps=20_000_000, lr=1e-3, ent_coef=0.003,
        hidden_sizes=(128, 128), dfa_heads=True, uniform_coef=0.01, polish_share=0.2,
        novelty_coef=4.0,
    ),
}


# --------------------------------------------------------------------------------------------
# network
# --------------------------------------------------------------------------------------------


def orthogonal(scale: float = 1.0):
    """flax's ``nn.initializers.orthogonal(scale)``, the same values, except that under
    ``jax.vmap`` (e.g. ``jax.vmap(train)`` over seed keys) the batch of QR factorisations runs
    one matrix at a time (``lax.map``) instead of as one batched LAPACK call: on XLA:CPU
    (jaxlib 0.10.2) the batched call's ``ParallelBatchMap`` deadlocked the second or third call
    of a compiled ``jit(vmap(train))`` over 4 seeds (a native stack showed it waiting in
    ``jax::QrFactorization``)."""
    base = nn.initializers.orthogonal(scale)

    def init(key: jax.Array, shape: Sequence[int], dtype: Any = jnp.float32) -> jax.Array:
        shape = tuple(int(d) for d in shape)

        @jax.custom_batching.custom_vmap
        def one(k):
            return base(k, shape, dtype)

        @one.def_vmap
        def _batched(axis_size, in_batched, k):
            if not in_batched[0]:
                return one(k), False
            return jax.lax.map(one, k), True

        return one(key)

    return init


class ActorCritic(nn.Module):
    """Separate actor and critic MLPs on ``float32[B, D]`` observations.

    Returns ``(logits float32[B, A], value float32[B])``. Orthogonal init (sqrt(2) hidden, 0.01
    policy head, 1.0 value head), zero biases.

    Parameters are ``Dense_0 .. Dense_n`` (actor hidden layers, policy head) then
    ``Dense_{n+1} .. Dense_{2n+1}`` (critic hidden layers, value head). Applied (not
    initialising), the two first layers run as one ``[D, 2 h_1]`` matmul: the same function with
    one GEMM instead of two for the layer that dominates the cost on wide observations.
    """

    num_actions: int
    hidden_sizes: Sequence[int] = (64, 64)
    activation: str = "tanh"
    heads: int = 0

    @nn.compact
    def __call__(self, x: jax.Array) -> tuple[jax.Array, jax.Array]:
        act = ACTIVATIONS[self.activation]
        hid = orthogonal(np.sqrt(2))
        zeros = nn.initializers.zeros
        sizes = tuple(self.hidden_sizes)
        actor = [nn.Dense(h, kernel_init=hid, bias_init=zeros) for h in sizes]
        k = max(self.heads, 1)
        actor.append(nn.Dense(
            self.num_actions * k, kernel_init=orthogonal(0.01), bias_init=zeros
        ))
        critic = [nn.Dense(h, kernel_init=hid, bias_init=zeros) for h in sizes]
        critic.append(nn.Dense(k, kernel_init=orthogonal(1.0), bias_init=zeros))
        if self.is_initializing():
            a, c = x, x
            for la, lc in zip(actor[:-1], critic[:-1], strict=True):
                a, c = act(la(a)), act(lc(c))
            return self._outputs(x, actor[-1](a), critic[-1](c))
        p = self.variables["params"]
        n = len(sizes)
        pa = [p[f"Dense_{i}"] for i in range(n + 1)]
        pc = [p[f"Dense_{n + 1 + i}"] for i in range(n + 1)]
        h0 = sizes[0]
        x = jnp.asarray(x, jnp.float32)
        w = jnp.concatenate([pa[0]["kernel"], pc[0]["kernel"]], axis=1)
        b = jnp.concatenate([pa[0]["bias"], pc[0]["bias"]])
        h = act(x @ w + b)
        a, c = h[..., :h0], h[..., h0:]
        for i in range(1, n):
            a = act(a @ pa[i]["kernel"] + pa[i]["bias"])
            c = act(c @ pc[i]["kernel"] + pc[i]["bias"])
        logits = a @ pa[n]["kernel"] + pa[n]["bias"]
        value = c @ pc[n]["kernel"] + pc[n]["bias"]
        return self._outputs(x, logits, value)

    def _outputs(
        self, x: jax.Array, logits: jax.Array, value: jax.Array
    ) -> tuple[jax.Array, jax.Array]:
        """Select the heads (``logits float32[B, H * A]``, ``value float32[B, H]``) by the
        trailing ``H``-wide one-hot of ``x``."""
        if self.heads:
            gate = x[..., -self.heads:]
            logits = jnp.einsum(
                "...h,...ha->...a", gate,
                logits.reshape(logits.shape[:-1] + (self.heads, self.num_actions)),
            )
            value = jnp.sum(gate * value, axis=-1)
        else:
            value = value[..., 0]
        return logits, value


def make_network(config: PPOConfig, num_actions: int, env: Any = None) -> ActorCritic:
    """The actor-critic of ``config`` for ``num_actions`` actions; with ``config.dfa_heads``,
    one output head per DFA state of ``env``'s bolt (``env.dfa_one_hot_size``).

    Raises:
      ValueError: ``dfa_heads`` with an env that has no bolt.
    """
    heads = 0
    if config.dfa_heads:
        heads = int(getattr(env, "dfa_one_hot_size", 0) or 0)
        if heads < 1:
            raise ValueError(
                "PPOConfig.dfa_heads needs an env with a restraining bolt (a BoltWrapper, "
                f"whose observation ends with the DFA-state one-hot); got {type(env).__name__}"
            )
    return ActorCritic(num_actions, config.hidden_sizes, config.activation, heads)


# --------------------------------------------------------------------------------------------
# state and results
# --------------------------------------------------------------------------------------------


@struct.dataclass
class RunnerState:
    """Everything a training run carries between updates (checkpointable).

    ``obs`` float32[N, D] (bool[N, D] for a bool observation); ``key`` raw uint32[2];
    ``ep_return`` float32[N], ``ep_length`` int32[N] the running episode statistics;
    ``update`` int32[] updates done so far; ``counts`` int32[2**novelty_bits] the visits per
    SimHash bucket (int32[1], unused, without a novelty bonus).
    """

    train_state: TrainState
    env_state: Any
    obs: jax.Array
    key: jax.Array
    ep_return: jax.Array
    ep_length: jax.Array
    update: jax.Array
    counts: jax.Array


@struct.dataclass
class TrainResult:
    """``runner_state`` at the end and ``metrics``: dict of arrays, one row per update."""

    runner_state: RunnerState
    metrics: dict[str, jax.Array]

    @property
    def train_state(self) -> TrainState:
        return self.runner_state.train_state

    @property
    def params(self) -> Any:
        """The actor-critic parameters (policy params for :func:`evaluate`)."""
        return self.runner_state.train_state.params


METRIC_NAMES = (
    "episode_return", "episode_length", "episodes", "goal_success", "dfa_failure",
    "actor_loss", "value_loss", "entropy", "approx_kl", "env_steps", "novelty_bonus",
    "nonfinite",
)


def check_finite(metrics: dict[str, Any]) -> None:
    """Raise ``FloatingPointError`` naming the first update whose loss or gradients were not
    finite (``metrics["nonfinite"]``, any leading batch dims such as seeds allowed).

    ``nonfinite`` is set when a minibatch loss or the parameters after the update are not
    finite; a non-finite gradient always leaves the parameters so (the global-norm clip turns
    it into NaNs everywhere and Adam keeps them)."""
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
# training
# --------------------------------------------------------------------------------------------


def _flat(x: jax.Array, batch_dims: int) -> jax.Array:
    """``x`` flattened after ``batch_dims``: ``bool`` kept ``bool`` (MinAtar's grids: a quarter
    of the bytes to store and to gather per minibatch), anything else as ``float32``; the
    network casts it to ``float32``."""
    x = jnp.reshape(x, x.shape[:batch_dims] + (-1,))
    return x if x.dtype == jnp.bool_ else x.astype(jnp.float32)


def _pick(logp_all: jax.Array, action: jax.Array) -> jax.Array:
    """``float32[B]`` ``logp_all[b, action[b]]`` as a masked sum: no gather, so its gradient
    is no scatter (both slow on XLA:CPU)."""
    hit = action[..., None] == jnp.arange(logp_all.shape[-1], dtype=action.dtype)
    return jnp.sum(jnp.where(hit, logp_all, 0.0), axis=-1)


def _permutation(key: jax.Array, n: int) -> jax.Array:
    """A random permutation ``int32[n]`` of ``arange(n)``, by sorting packed ``uint32`` words.

    Each round draws ``32 - b`` random bits per element (``b = bit_length(n - 1)``), packs them
    above the element's ``b`` index bits and sorts the words: one single-operand sort, several
    times faster on XLA:CPU than the key/value sort of ``jax.random.permutation``. Equal random
    parts leave their elements in order; rounds are added until ``2 b`` random bits are drawn
    in all (like ``jax.random.permutation``'s rounds), so ties are broken again. The packed
    words are distinct, so an unstable sort is exact. For
    ``n > 2**22`` this falls back to ``jax.random.permutation``.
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


def simhash(obs_size: int, bits: int) -> Callable[[jax.Array], jax.Array]:
    """SimHash (Charikar 2002; for exploration, Tang et al. 2017): ``bucket(obs)`` maps
    ``float32[N, obs_size]`` (or ``bool``) to ``int32[N]`` in ``[0, 2**bits)``, bit ``i`` the
    sign of the observation's projection on the ``i``-th of ``bits`` fixed Gaussian directions
    (drawn from a fixed key, the same for every run). Observations at a small angle share a
    bucket; one-hot observations that differ in one block mostly do not."""
    planes = jax.random.normal(jax.random.PRNGKey(0x5EED), (obs_size, bits), jnp.float32)
    powers = jnp.left_shift(jnp.uint32(1), jnp.arange(bits, dtype=jnp.uint32))

    def bucket(obs: jax.Array) -> jax.Array:
        x = jnp.asarray(obs.reshape(obs.shape[0], -1), jnp.float32)
        positive = (x @ planes > 0).astype(jnp.uint32)
        return jnp.sum(positive * powers, axis=-1).astype(jnp.int32)

    return bucket


def _env_sharding(num_envs: int, devices: Sequence[Any] | None):
    devices = list(jax.devices() if devices is None else devices)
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
    (the bits of JAX's default keys, without the hash's rolled loop on the CPU).

    True when :func:`rbil_jax.prng.available` and ``env.step`` traces with such a key and
    returns a state of the same structure, shapes and dtypes as the state ``env.reset`` gives
    for a raw key (an env that indexes raw key words, or keeps its key in the state, gets raw
    keys: the same draws, only slower).
    """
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


def _restart_adam(opt_state: Any, restart: jax.Array) -> Any:
    """``opt_state`` with every ``optax.ScaleByAdamState`` zeroed (count, moments) where
    ``restart`` (``bool[]``) is true; other states (the schedule's count) are kept."""

    def one(node):
        if not isinstance(node, optax.ScaleByAdamState):
            return node
        return jax.tree.map(lambda x: jnp.where(restart, jnp.zeros_like(x), x), node)

    return jax.tree.map(one, opt_state, is_leaf=lambda n: isinstance(n, optax.ScaleByAdamState))


def _lr_schedule(config: PPOConfig, polish_start: int, total: int) -> Any:
    """The learning rate by gradient step: ``lr`` (linearly to 0 at ``polish_start`` under
    ``anneal_lr``), then, in a polishing phase, ``polish_lr`` (linearly to 0 at ``total``)."""
    def phase(lr: float, steps: int):
        if config.anneal_lr:
            return optax.linear_schedule(lr, 0.0, steps)
        return optax.constant_schedule(lr)

    if not config.polish_updates:
        return phase(config.lr, total) if config.anneal_lr else config.lr
    return optax.join_schedules(
        [phase(config.lr, polish_start), phase(config.polish_lr, total - polish_start)],
        [polish_start],
    )


def make_train(
    config: PPOConfig,
    env: Any,
    params: Any = None,
    callback: Callable[[int, dict[str, float]], None] | None = None,
    log_every: int = 10,
    devices: Sequence[Any] | None = None,
) -> Callable[[jax.Array], TrainResult]:
    """Build ``train(key) -> TrainResult`` for ``env`` (with env ``params``, default if None).

    Args:
      config: the :class:`PPOConfig`.
      env: an env with the gymnax >= 1.0 API and a discrete action space.
      params: env params.
      callback: optional host function ``callback(update, metrics)`` called (through
        ``jax.debug.callback``) after every ``log_every``-th update with that update's metrics
        as Python floats; e.g. :func:`print_progress`. Off by default.
      devices: devices to shard the env batch over (default: all visible). With two or more
        the env dimension of the rollout is sharded over a 1-D mesh (``num_envs`` must divide).

    The returned ``train`` also has ``train.init(key) -> RunnerState`` and
    ``train.run(runner, num_updates) -> (runner, metrics)`` for chunked, checkpointed runs,
    and ``train.network`` (the flax module). With ``config.candidates > 1`` (see
    :class:`PPOConfig`) a chunked run starts with ``train.init_candidates(key)`` (states with a
    leading candidate axis), runs them with ``train.run_candidates(runners, n)`` for
    ``config.candidate_updates`` updates, keeps one with
    ``train.select(runners, metrics) -> (runner, index)`` and goes on with ``train.run``
    (:func:`rbil_jax.imitation.train_ppo` does this).
    """
    if not isinstance(config, PPOConfig):
        raise ValueError(f"config must be a PPOConfig, got {type(config).__name__}")
    if params is None:
        params = env.default_params
    space = env.action_space(params)
    if not hasattr(space, "n"):
        raise ValueError(f"PPO needs a discrete action space, got {space}")
    if log_every < 1:
        raise ValueError(f"log_every must be >= 1, got {log_every}")
    n_actions = int(space.n)
    network = make_network(config, n_actions, env)
    n_env, n_steps = config.num_envs, config.num_steps
    n_updates_total = config.num_updates
    sharding = _env_sharding(n_env, devices)

    def constrain(tree):
        if sharding is None:
            return tree
        return jax.tree.map(lambda x: jax.lax.with_sharding_constraint(x, sharding), tree)

    grads_per_update = config.update_epochs * config.num_minibatches
    total_grad_steps = n_updates_total * grads_per_update
    # the polishing phase starts at this update and gradient step (the run's end without one)
    polish_update = n_updates_total - config.polish_updates
    polish_start = polish_update * grads_per_update
    lr = _lr_schedule(config, polish_start, total_grad_steps)
    tx = optax.chain(optax.clip_by_global_norm(config.max_grad_norm), optax.adam(lr, eps=1e-5))

    v_reset = jax.vmap(env.reset, in_axes=(0, None))
    # training calls the env's own auto-resetting step (a trainer-side batched reset hung XLA's
    # CPU runtime inside jax.jit(jax.vmap(train)) on jaxlib 0.10.2, and measured no faster)
    v_step = jax.vmap(env.step, in_axes=(0, 0, 0, None))

    novelty = config.novelty_coef > 0
    if novelty:
        obs_size = int(np.prod(jax.eval_shape(env.reset, jax.random.PRNGKey(0), params)[0].shape))
        bucket_of = simhash(obs_size, config.novelty_bits)

    # the env's own draws (its auto-reset's split, its reset's randint) through keys with an
    # unrolled threefry hash: the same bits, no rolled loop per draw on XLA:CPU
    unrolled_keys = _unrolled_keys_ok(env, params)
    unrolled_draws = prng.available()

    def env_step(keys, env_state, action):
        if unrolled_keys:
            keys = prng.wrap(keys)
        obs, env_state, reward, term, trunc, info = v_step(keys, env_state, action, params)
        return obs, env_state, reward, jnp.logical_or(term, trunc), info

    def init(key: jax.Array) -> RunnerState:
        if jnp.issubdtype(key.dtype, jax.dtypes.prng_key):
            key = jax.random.key_data(key)
        key, k_net, k_env = jax.random.split(key, 3)
        obs, env_state = v_reset(jax.random.split(k_env, n_env), params)
        obs = _flat(obs, 1)
        net_params = network.init(k_net, obs[:1])
        ts = TrainState.create(apply_fn=network.apply, params=net_params, tx=tx)
        return RunnerState(
            train_state=ts,
            env_state=constrain(env_state),
            obs=constrain(obs),
            key=key,
            ep_return=jnp.zeros(n_env, jnp.float32),
            ep_length=jnp.zeros(n_env, jnp.int32),
            update=jnp.int32(0),
            counts=jnp.zeros((1 << config.novelty_bits) if novelty else 1, jnp.int32),
        )

    def rollout_step(runner, noise):
        gumbel, step_keys = constrain(noise)
        obs_in = runner.obs
        logits, value = network.apply(runner.train_state.params, obs_in)
        # Gumbel-max sampling, as jax.random.categorical, with noise drawn for the whole
        # rollout at once (one RNG call per update instead of several per step: on XLA:CPU
        # each threefry call is a small rolled loop whose overhead dominates at this size)
        action = jnp.argmax(logits + gumbel, axis=-1).astype(jnp.int32)
        logp_all = jax.nn.log_softmax(logits)
        logp = _pick(logp_all, action)
        obs, env_state, reward, done, info = env_step(step_keys, runner.env_state, action)
        obs = constrain(_flat(obs, 1))
        env_state = constrain(env_state)
        done = jnp.asarray(done, bool)
        reward = jnp.asarray(reward, jnp.float32)
        logged = jnp.asarray(info.get("unshaped_reward", reward), jnp.float32)
        counts = runner.counts
        bonus = jnp.zeros_like(reward)
        if novelty:
            # count the new observation's bucket (after an auto-reset: the first observation of
            # the next episode), then pay coef / sqrt(count) for reaching it, not on a last step
            bucket = bucket_of(obs)
            counts = counts.at[bucket].add(1)
            scale = config.novelty_coef * reg_scale(runner.train_state.step)
            bonus = jnp.where(done, 0.0, scale * jax.lax.rsqrt(counts[bucket].astype(jnp.float32)))
            reward = reward + bonus
        ep_ret = runner.ep_return + logged
        ep_len = runner.ep_length + 1
        success = (
            jnp.all(info["goal_reached"], axis=-1) if "goal_reached" in info
            else jnp.zeros(n_env, bool)
        )
        failed = jnp.asarray(info["failed"], bool) if "failed" in info else jnp.zeros(n_env, bool)
        runner = runner.replace(
            env_state=env_state,
            obs=obs,
            ep_return=jnp.where(done, 0.0, ep_ret),
            ep_length=jnp.where(done, 0, ep_len),
            counts=counts,
        )
        traj = {
            "obs": obs_in,
            "action": action,
            "logp": logp,
            "value": value,
            "reward": reward,
            "done": done,
            # episode statistics, summed over the rollout after the scan
            "ep_ret": ep_ret,
            "ep_len": ep_len,
            "succ": success,
            "fail": failed,
            "bonus": bonus,
        }
        return runner, traj

    def gae(traj, last_value):
        def body(carry, t):
            adv_next, v_next = carry
            nonterm = 1.0 - t["done"].astype(jnp.float32)
            delta = t["reward"] + config.gamma * v_next * nonterm - t["value"]
            adv = delta + config.gamma * config.gae_lambda * nonterm * adv_next
            return (adv, t["value"]), adv

        _, adv = jax.lax.scan(
            body, (jnp.zeros_like(last_value), last_value),
            {k: traj[k] for k in ("done", "reward", "value")}, reverse=True,
        )
        return adv, adv + traj["value"]

    def reg_scale(step):
        """The factor on ``ent_coef`` and ``uniform_coef`` at gradient ``step``: 1, or
        linearly to 0 at the last step with ``anneal_reg``; times ``polish_reg_scale`` in the
        polishing phase."""
        scale = 1.0
        if config.anneal_reg:
            scale = 1.0 - jnp.minimum(step, total_grad_steps) / total_grad_steps
        if config.polish_updates:
            scale = scale * jnp.where(step >= polish_start, config.polish_reg_scale, 1.0)
        return scale

    def loss_fn(net_params, mb, scale):
        logits, value = network.apply(net_params, mb["obs"])
        logp_all = jax.nn.log_softmax(logits)
        logp = _pick(logp_all, mb["action"])
        v_clip = mb["value"] + jnp.clip(value - mb["value"], -config.clip_eps, config.clip_eps)
        v_loss = 0.5 * jnp.maximum(
            jnp.square(value - mb["target"]), jnp.square(v_clip - mb["target"])
        ).mean()
        log_ratio = logp - mb["logp"]
        ratio = jnp.exp(log_ratio)
        adv = mb["adv"]
        adv = (adv - adv.mean()) / (adv.std() + 1e-8)
        pg = -jnp.minimum(
            ratio * adv, jnp.clip(ratio, 1 - config.clip_eps, 1 + config.clip_eps) * adv
        ).mean()
        probs = jnp.exp(logp_all)
        entropy = -jnp.sum(probs * logp_all, axis=-1).mean()
        approx_kl = ((ratio - 1.0) - log_ratio).mean()
        total = pg + config.vf_coef * v_loss - scale * config.ent_coef * entropy
        if config.uniform_coef:
            # cross-entropy from the uniform distribution: -(1/A) sum_a log pi(a|s)
            total = total - scale * config.uniform_coef * logp_all.mean()
        return total, (pg, v_loss, entropy, approx_kl)

    grad_fn = jax.value_and_grad(loss_fn, has_aux=True)

    def epoch_step(carry, _):
        ts, key, batch = carry
        key, k_perm = jax.random.split(key)
        perm = _permutation(k_perm, config.batch_size)

        def minibatch_step(ts, idx):
            # gather this minibatch's rows only (no shuffled copy of the whole batch)
            mb = jax.tree.map(lambda x: jnp.take(x, idx, axis=0, mode="clip"), batch)
            (total, aux), grads = grad_fn(ts.params, mb, reg_scale(ts.step))
            ts = ts.apply_gradients(grads=grads)
            return ts, (*aux, jnp.logical_not(jnp.isfinite(total)))

        idx = perm.reshape(config.num_minibatches, config.minibatch_size)
        ts, aux = jax.lax.scan(minibatch_step, ts, idx)
        return (ts, key, batch), aux

    n_cand, cand_updates = config.candidates, config.candidate_updates

    def update_core(runner: RunnerState) -> tuple[RunnerState, dict[str, jax.Array]]:
        """One update (rollout, GAE, minibatch epochs) of one learner, and its metrics."""
        if config.polish_updates:
            # the polishing phase starts with fresh Adam moments, as a fine-tune from saved
            # params would (its learning-rate schedule keeps counting)
            first = runner.update == polish_update
            ts0 = runner.train_state
            runner = runner.replace(train_state=ts0.replace(
                opt_state=_restart_adam(ts0.opt_state, first)))
        # the update's own draws (noise, env keys, minibatch permutations) through the same
        # unrolled-hash keys as the env's: the same bits
        rkey = prng.wrap(runner.key) if unrolled_draws else runner.key
        key, k_act, k_step, k_upd = jax.random.split(rkey, 4)
        keys = jax.random.split(k_step, n_steps * n_env)  # one env-step key per step and env
        if unrolled_draws:
            key, keys = jax.random.key_data(key), jax.random.key_data(keys)
        noise = (
            jax.random.gumbel(k_act, (n_steps, n_env, n_actions), jnp.float32),
            keys.reshape((n_steps, n_env) + keys.shape[1:]),
        )
        runner, traj = jax.lax.scan(rollout_step, runner, noise)
        donef = traj["done"].astype(jnp.float32)
        stats = {
            "episodes": donef.sum(),
            "ret": (donef * traj["ep_ret"]).sum(),
            "len": (donef * traj["ep_len"]).sum(),
            "succ": (donef * traj["succ"]).sum(),
            "fail": (donef * traj["fail"]).sum(),
        }
        _, last_value = network.apply(runner.train_state.params, runner.obs)
        adv, target = gae(traj, last_value)
        batch = {
            "obs": traj["obs"], "action": traj["action"], "logp": traj["logp"],
            "value": traj["value"], "adv": adv, "target": target,
        }
        batch = jax.tree.map(lambda x: x.reshape((config.batch_size,) + x.shape[2:]), batch)
        (ts, _, _), aux = jax.lax.scan(
            epoch_step, (runner.train_state, k_upd, batch), None, length=config.update_epochs
        )
        pg, v_loss, ent, kl, nonfinite = aux
        # A non-finite gradient anywhere in the update leaves the parameters non-finite (the
        # global-norm clip turns it into NaNs everywhere and Adam keeps them), so one check of
        # the new parameters per update catches it: no per-minibatch pass over the gradients.
        params_ok = jnp.all(jnp.stack(
            [jnp.all(jnp.isfinite(p)) for p in jax.tree.leaves(ts.params)]
        ))
        n_ep = stats["episodes"]
        denom = jnp.maximum(n_ep, 1.0)
        nan = jnp.float32(jnp.nan)
        metrics = {
            "episode_return": jnp.where(n_ep > 0, stats["ret"] / denom, nan),
            "episode_length": jnp.where(n_ep > 0, stats["len"] / denom, nan),
            "episodes": n_ep,
            "goal_success": jnp.where(n_ep > 0, stats["succ"] / denom, nan),
            "dfa_failure": jnp.where(n_ep > 0, stats["fail"] / denom, nan),
            "actor_loss": pg.mean(),
            "value_loss": v_loss.mean(),
            "entropy": ent.mean(),
            "approx_kl": kl.mean(),
            # every candidate's steps count (they all ran the first cand_updates updates)
            "env_steps": config.batch_size * (
                runner.update + 1 + (n_cand - 1) * jnp.minimum(runner.update + 1, cand_updates)
            ),
            "novelty_bonus": traj["bonus"].mean(),
            "nonfinite": jnp.logical_or(jnp.any(nonfinite), jnp.logical_not(params_ok)),
        }
        runner = runner.replace(train_state=ts, key=key, update=runner.update + 1)
        return runner, metrics

    def log(update: jax.Array, metrics: dict[str, jax.Array]) -> None:
        """Call ``callback`` after every ``log_every``-th update (``update`` counts from 1)."""
        if callback is None:
            return

        def _host(u, m):
            callback(int(u), {k: float(v) for k, v in m.items()})

        jax.lax.cond(
            update % log_every == 0,
            lambda: jax.debug.callback(_host, update, metrics),
            lambda: None,
        )

    def update_step(runner: RunnerState, _):
        runner, metrics = update_core(runner)
        log(runner.update, metrics)
        return runner, metrics

    def run(runner: RunnerState, num_updates: int) -> tuple[RunnerState, dict[str, jax.Array]]:
        return jax.lax.scan(update_step, runner, None, length=int(num_updates))

    def init_candidates(key: jax.Array) -> RunnerState:
        """``config.candidates`` runner states stacked on a leading axis, from
        ``split(key, candidates)`` (``init`` takes raw or typed keys)."""
        return jax.vmap(init)(jax.random.split(key, n_cand))

    def candidates_step(runners: RunnerState, _):
        runners, metrics = jax.vmap(update_core)(runners)
        # the callback sees the candidates' mean (their env_steps: the same on every row)
        log(runners.update[0], jax.tree.map(lambda x: jnp.mean(x.astype(jnp.float32)), metrics))
        return runners, metrics

    def run_candidates(
        runners: RunnerState, num_updates: int
    ) -> tuple[RunnerState, dict[str, jax.Array]]:
        """``num_updates`` updates of every candidate (``init_candidates``' states); metrics
        ``[candidates, num_updates]``."""
        runners, metrics = jax.lax.scan(candidates_step, runners, None, length=int(num_updates))
        return runners, jax.tree.map(lambda x: jnp.swapaxes(x, 0, 1), metrics)

    def select(
        runners: RunnerState, metrics: dict[str, jax.Array]
    ) -> tuple[RunnerState, jax.Array]:
        """The candidate to keep, ``(runner, index int32[])``: the highest mean of
        ``metrics[config.select_by]`` (``[candidates, updates]``, the candidate phase's rows)
        over the last quarter of the rows; NaN rows (no episode ended) are skipped."""
        rows = metrics[config.select_by]
        rows = rows[:, -max(1, rows.shape[1] // 4):]
        seen = jnp.isfinite(rows)
        score = jnp.sum(jnp.where(seen, rows, 0.0), axis=1) / jnp.maximum(seen.sum(axis=1), 1)
        score = jnp.where(seen.any(axis=1), score, -jnp.inf)
        best = jnp.argmax(score).astype(jnp.int32)
        return jax.tree.map(lambda x: x[best], runners), best

    def train(key: jax.Array) -> TrainResult:
        if n_cand == 1:
            runner, metrics = run(init(key), n_updates_total)
            return TrainResult(runner_state=runner, metrics=metrics)
        runners, first = run_candidates(init_candidates(key), cand_updates)
        runner, best = select(runners, first)
        runner, rest = run(runner, n_updates_total - cand_updates)
        metrics = jax.tree.map(lambda a, b: jnp.concatenate([a[best], b]), first, rest)
        metrics["candidate"] = jnp.full(n_updates_total, best, jnp.int32)
        return TrainResult(runner_state=runner, metrics=metrics)

    train.init = init
    train.run = run
    train.init_candidates = init_candidates
    train.run_candidates = run_candidates
    train.select = select
    train.network = network
    train.config = config
    return train


def make_train_seeds(
    config: PPOConfig,
    env: Any,
    params: Any = None,
    devices: Sequence[Any] | None = None,
) -> Callable[[jax.Array], TrainResult]:
    """``train_seeds(keys uint32[S, 2]) -> TrainResult`` with a leading seed axis: one jitted
    ``vmap`` of a single-device ``train`` over seeds, the seeds sharded over ``devices``
    (default: all visible; ``S`` must be divisible by their number when there are several).

    This is how to run many seeds on several devices: shard the seeds, not each seed's env
    batch (a vmapped ``train`` whose env batch is sharded was very slow / stalled on XLA:CPU).
    """
    devices = list(jax.devices() if devices is None else devices)
    fn = jax.jit(jax.vmap(make_train(config, env, params, devices=devices[:1])))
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


def print_progress(update: int, metrics: dict[str, float]) -> None:
    """A ready-made ``callback``: one log line per call."""
    print(
        f"update {update:5d}  steps {int(metrics['env_steps']):>9d}  "
        f"return {metrics['episode_return']:8.3f}  success {metrics['goal_success']:.3f}  "
        f"entropy {metrics['entropy']:.3f}",
        flush=True,
    )


# --------------------------------------------------------------------------------------------
# checkpoints
# --------------------------------------------------------------------------------------------


def save_checkpoint(path: Any, runner: RunnerState) -> Any:
    """Write ``runner`` (flax msgpack) atomically to ``path``; returns the path."""
    from flax import serialization

    from rbil_jax.io import atomic_write_bytes

    return atomic_write_bytes(path, serialization.to_bytes(jax.device_get(runner)))


def load_checkpoint(path: Any, template: RunnerState) -> RunnerState:
    """Read a checkpoint written by :func:`save_checkpoint` into the structure of
    ``template`` (e.g. ``train.init(any_key)``).

    Raises:
      ValueError: unreadable file or a checkpoint that does not match the template.
    """
    from flax import serialization

    try:
        with open(path, "rb") as fh:
            data = fh.read()
    except OSError as e:
        raise ValueError(f"cannot read checkpoint {str(path)!r}: {e}") from e
    try:
        restored = serialization.from_bytes(template, data)
    except Exception as e:  # noqa: BLE001 - msgpack/structure errors vary
        raise ValueError(f"checkpoint {str(path)!r} does not match this run: {e}") from e
    return jax.tree.map(jnp.asarray, restored)


# --------------------------------------------------------------------------------------------
# evaluation
# --------------------------------------------------------------------------------------------


def evaluate(
    env: Any,
    params: Any,
    policy_params: Any,
    config: PPOConfig,
    key: jax.Array,
    num_episodes: int = 1000,
    judge: Any = None,
    greedy: bool = True,
    max_steps: int | None = None,
    also_judge: dict[str, Any] | None = None,
) -> dict[str, float]:
    """Roll out ``num_episodes`` episodes of the policy in one jitted, vmapped call.

    Args:
      env, params: the env the policy was trained on (e.g. the :class:`BoltWrapper`).
      policy_params: actor-critic params (``TrainResult.params``).
      config: the PPOConfig the policy was trained with (network shape).
      judge: a DFA over (a subset of) ``env.fluent_names``, the TRUE task; it reads the fluents
        of every transition, and an episode succeeds if it accepts the episode's trace (the
        DFA is accepting after the last transition).
      greedy: argmax actions (else sampled).
      max_steps: rollout horizon (default ``params.max_steps_in_episode``, else 1000).
      also_judge: ``{name: DFA}``, more judges of the same episodes (one rollout): each adds
        ``"success_rate_<name>"`` (e.g. the learned DFA beside the true one).

    Returns:
      ``{"success_rate", "mean_steps_to_success", "mean_return", "mean_length", "episodes"}``;
      ``mean_steps_to_success`` is the mean length of successful episodes (NaN if none),
      ``mean_return`` the mean undiscounted return (``info["unshaped_reward"]`` with a bolt).
      Episodes still running at ``max_steps`` count as ended there.
    """
    if params is None:
        params = env.default_params
    if num_episodes < 1:
        raise ValueError(f"num_episodes must be >= 1, got {num_episodes}")
    if max_steps is None:
        max_steps = int(getattr(params, "max_steps_in_episode", 1000))
    network = make_network(config, int(env.action_space(params).n), env)
    judges = {} if judge is None else {"": judge}
    for name, d in (also_judge or {}).items():
        if not name or name in judges:
            raise ValueError(f"also_judge names must be distinct and non-empty, got {name!r}")
        judges[name] = d
    if judges:
        from rbil_jax.bolt import align_dfa, fluent_bits

        if not hasattr(env, "fluent_names"):
            raise ValueError("judging with a DFA needs an env with fluent_names/fluents(state)")
        jds = {k: align_dfa(d, env.fluent_names).jax() for k, d in judges.items()}
    v_reset = jax.vmap(env.reset_env, in_axes=(0, None))
    v_step = jax.vmap(env.step_env, in_axes=(0, 0, 0, None))
    v_trunc = jax.vmap(env.is_truncated, in_axes=(0, None))
    n = int(num_episodes)

    def rollout(key, policy_params):
        key, k_reset = jax.random.split(key)
        obs, state = v_reset(jax.random.split(k_reset, n), params)
        q0 = {k: jnp.full(n, jd.initial, jnp.int32) for k, jd in jds.items()} if judges else {}
        carry = dict(
            obs=_flat(obs, 1), state=state, key=key, t=jnp.int32(0),
            done=jnp.zeros(n, bool), ret=jnp.zeros(n, jnp.float32),
            length=jnp.zeros(n, jnp.int32), q=q0,
        )

        def cond(c):
            return jnp.logical_and(c["t"] < max_steps, jnp.logical_not(jnp.all(c["done"])))

        def body(c):
            key, k_act, k_step = jax.random.split(c["key"], 3)
            logits, _ = network.apply(policy_params, c["obs"])
            action = (jnp.argmax(logits, -1) if greedy
                      else jax.random.categorical(k_act, logits)).astype(jnp.int32)
            obs, state, reward, term, info = v_step(
                jax.random.split(k_step, n), c["state"], action, params
            )
            active = jnp.logical_not(c["done"])
            ended = jnp.logical_or(jnp.asarray(term, bool), v_trunc(state, params))
            r = jnp.asarray(info.get("unshaped_reward", reward), jnp.float32)
            q = c["q"]
            if judges:
                sym = fluent_bits(jax.vmap(env.fluents)(state))
                q = {k: jnp.where(active, jds[k].transitions[q[k], sym], q[k]) for k in q}

            def keep(new, old):
                m = active.reshape(active.shape + (1,) * (new.ndim - 1))
                return jnp.where(m, new, old)

            return dict(
                obs=keep(_flat(obs, 1), c["obs"]),
                state=jax.tree.map(keep, state, c["state"]),
                key=key, t=c["t"] + 1,
                done=jnp.logical_or(c["done"], ended),
                ret=c["ret"] + jnp.where(active, r, 0.0),
                length=c["length"] + active.astype(jnp.int32),
                q=q,
            )

        c = jax.lax.while_loop(cond, body, carry)
        verdicts = {k: jds[k].accepting[q] for k, q in c["q"].items()}
        return verdicts, c["ret"], c["length"]

    verdicts, ret, length = jax.device_get(jax.jit(rollout)(key, policy_params))
    success = verdicts.get("", np.zeros(n, bool))
    succ_len = length[success]
    out = {
        "success_rate": float(success.mean()),
        "mean_steps_to_success": float(succ_len.mean()) if succ_len.size else float("nan"),
        "mean_return": float(ret.mean()),
        "mean_length": float(length.mean()),
        "episodes": n,
    }
    for k, v in verdicts.items():
        if k:
            out[f"success_rate_{k}"] = float(v.mean())
    return out

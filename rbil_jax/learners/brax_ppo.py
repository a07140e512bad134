"""The continuous learner: brax's PPO on ``sapientino-continuous`` behind a bolt.

- :data:`PRESETS_BRAX`: keyword presets for ``brax.training.agents.ppo.train`` (plus
  ``hidden`` for the network sizes and the bolt's rewards and options).
- :func:`train_continuous` ``(dfa, preset, ...)`` -> :class:`ContinuousResult` (policy,
  params, brax metrics, steps, wall time).
- :class:`BraxAsEnv` and :func:`brax_actor`: a brax env and policy seen through the gymnax-style
  API of the pipeline's rollout (:func:`rbil_jax.pipeline.rollout.rollout`), which judges the
  episodes by the true DFA.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import inspect
import time
from collections.abc import Callable, Iterator
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from rbil_jax.automata.dfa import DFA
from rbil_jax.bolt import BraxBoltWrapper, RestrainingBolt
from rbil_jax.envs.continuous import ContinuousSapientino

#: brax PPO presets. ``hidden``: MLP sizes of policy and value nets; ``goal_reward`` and
#: ``fail_reward``: the bolt's rewards on acceptance and on entering a rejecting sink;
#: ``shaping``, ``terminate_on``: the bolt's (see :class:`~rbil_jax.bolt.RestrainingBolt`);
#: ``dfa_heads``: one output layer per DFA state (:func:`make_dfa_head_networks`);
#: ``random_start``: train from uniform random poses; ``dfa_start_share``: the share of
#: training episodes that start in a random live DFA state (``BraxBoltWrapper``'s); brax's
#: evals and the pipeline's evaluation use the fixed start and the initial DFA state; the rest
#: goes to ``brax.training.agents.ppo.train``.
PRESETS_BRAX: dict[str, dict[str, Any]] = {
    # a few seconds: checks that everything runs (tests)
    "smoke": dict(
        num_timesteps=2_000, num_envs=16, batch_size=16, num_minibatches=2, unroll_length=8,
        num_updates_per_batch=1, num_evals=2, num_eval_envs=16, hidden=(16, 16),
        learning_rate=3e-4, entropy_cost=1e-2, discounting=0.99, fail_reward=-1.0,
    ),
    # the rgb task (red -> green -> blue) with the true or a learned DFA; benchmarks/
    # continuous.py measures the preset and its no-heads ablation
    "rgb": dict(
        num_timesteps=8_000_000, num_envs=256, batch_size=256, num_minibatches=8,
        unroll_length=20, num_updates_per_batch=4, num_evals=9, num_eval_envs=256,
        hidden=(128, 128), learning_rate=3e-4, entropy_cost=3e-2, discounting=0.99,
        gae_lambda=0.95, normalize_observations=False, reward_scaling=1.0,
        clipping_epsilon=0.2, max_grad_norm=0.5, goal_reward=30.0, fail_reward=-1.0,
        shaping="progress", dfa_heads=True, random_start=True, dfa_start_share=0.5,
    ),
}


@dataclasses.dataclass
class ContinuousResult:
    """What :func:`train_continuous` returns.

    Attributes:
      policy: ``(obs float32[..., d], key) -> action float32[..., 3]`` (deterministic), jitted.
      make_policy, params: brax's inference factory and ``(normalizer, policy, value)`` params.
      env: the bolted env trained on (``BraxBoltWrapper(ContinuousSapientino(...), ...)``).
      eval_env: the same with the fixed start (``random_start=False``), for evaluation.
      metrics: brax's last metrics (host floats); history: ``(step, metrics)`` per eval.
      steps: env steps trained; wall_s: training wall time (s, compile included).
      config: the preset with the overrides applied (JSON-able values).
    """

    policy: Callable[[jax.Array, jax.Array], jax.Array]
    make_policy: Any
    params: Any
    env: Any
    eval_env: Any
    metrics: dict[str, float]
    history: list[tuple[int, dict[str, float]]]
    steps: int
    wall_s: float
    config: dict[str, Any] = dataclasses.field(default_factory=dict)


@contextlib.contextmanager
def _device_put_replicated() -> Iterator[None]:
    """brax 0.14.2 (the latest release) calls ``jax.device_put_replicated``, which jax 0.10
    removed: while brax trains, provide the migration guide's drop-in (stack on a leading
    device axis, shard it over ``devices``); nothing is left on the ``jax`` module after."""
    if hasattr(jax, "device_put_replicated"):
        yield
        return

    def device_put_replicated(x: Any, devices: Any) -> Any:
        devices = list(devices)
        mesh = jax.sharding.Mesh(np.array(devices), ("d",))
        sharding = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("d"))
        return jax.tree.map(
            lambda a: jax.device_put(jnp.stack([jnp.asarray(a)] * len(devices)), sharding), x
        )

    jax.device_put_replicated = device_put_replicated
    try:
        yield
    finally:
        del jax.device_put_replicated


def make_dfa_head_networks(
    observation_size: Any,
    action_size: int,
    preprocess_observations_fn: Any = None,
    hidden: tuple[int, ...] = (128, 128),
    n_heads: int = 1,
) -> Any:
    """brax PPO networks with one output layer per DFA state (``PPOConfig.dfa_heads`` of the
    grid PPO, for brax): a shared swish MLP trunk, then ``n_heads`` output layers; the
    observation's trailing ``n_heads`` entries (the bolt's one-hot, or several goals'
    one-hots) weight them, so each DFA state has its own policy mean/scale and value head.
    With one shared output layer, what the first stage teaches (beep only on red) is what
    every stage's output starts from.

    Returns a ``brax.training.agents.ppo.networks.PPONetworks`` (tanh-normal actions, as
    brax's default); pass ``functools.partial(make_dfa_head_networks, hidden=...,
    n_heads=...)`` as ``network_factory``.
    """
    from brax.training import distribution, networks, types
    from brax.training.agents.ppo import networks as ppo_networks
    from flax import linen

    prep = preprocess_observations_fn or types.identity_observation_preprocessor
    size = observation_size  # brax passes an int, a shape tuple or a {key: shape} mapping
    if isinstance(size, dict):
        size = size["state"]
    size = int(size[-1]) if isinstance(size, tuple | list) else int(size)

    class Heads(linen.Module):
        out: int

        @linen.compact
        def __call__(self, obs: jax.Array) -> jax.Array:
            x = obs
            for h in hidden:
                x = linen.swish(linen.Dense(h, kernel_init=jax.nn.initializers.lecun_uniform())(x))
            y = linen.Dense(self.out * n_heads)(x)
            y = y.reshape(*y.shape[:-1], n_heads, self.out)
            select = obs[..., obs.shape[-1] - n_heads:]
            return jnp.einsum("...ho,...h->...o", y, select)

    def make(out: int, squeeze: bool) -> Any:
        module = Heads(out)

        def init(key: jax.Array) -> Any:
            return module.init(key, jnp.zeros((1, size)))

        def apply(processor_params: Any, params: Any, obs: jax.Array) -> jax.Array:
            y = module.apply(params, prep(obs, processor_params))
            return y[..., 0] if squeeze else y

        return networks.FeedForwardNetwork(init=init, apply=apply)

    dist = distribution.NormalTanhDistribution(event_size=action_size)
    return ppo_networks.PPONetworks(
        policy_network=make(dist.param_size, False),
        value_network=make(1, True),
        parametric_action_distribution=dist,
    )


def make_bolted_env(dfa: DFA, env_kwargs: dict[str, Any] | None = None,
                    goal_reward: float = 1.0, dfa_start_share: float = 0.0,
                    **bolt_kwargs: Any) -> Any:
    """``BraxBoltWrapper(ContinuousSapientino(**env_kwargs),
    RestrainingBolt([(dfa, goal_reward)], **bolt_kwargs), dfa_start_share=...)``;
    ``bolt_kwargs`` are :class:`RestrainingBolt` options (``fail_reward``, ``shaping``,
    ``terminate_on``, ``gamma``)."""
    env = ContinuousSapientino(**(env_kwargs or {}))
    return BraxBoltWrapper(env, RestrainingBolt([(dfa, float(goal_reward))], **bolt_kwargs),
                           dfa_start_share=dfa_start_share)


def _split_preset(preset: str, overrides: dict[str, Any]):
    """``(brax kwargs, hidden, dfa_heads, bolt kwargs, env kwargs, JSON-able config)``."""
    if preset not in PRESETS_BRAX:
        raise ValueError(f"unknown preset {preset!r}; valid: {sorted(PRESETS_BRAX)}")
    cfg = {**PRESETS_BRAX[preset], **overrides}
    full = {k: (list(v) if isinstance(v, tuple) else v) for k, v in cfg.items()}
    hidden = tuple(cfg.pop("hidden"))
    dfa_heads = bool(cfg.pop("dfa_heads", False))
    bolt = {"goal_reward": float(cfg.pop("goal_reward", 1.0)),
            "fail_reward": float(cfg.pop("fail_reward", 0.0)),
            "gamma": float(cfg.get("discounting", 0.99))}
    bolt.update({k: cfg.pop(k) for k in ("shaping", "terminate_on") if k in cfg})
    env = {"random_start": bool(cfg.pop("random_start", False))}
    start_share = float(cfg.pop("dfa_start_share", 0.0))
    from brax.training.agents.ppo import train as ppo

    bad = sorted(set(cfg) - set(inspect.signature(ppo.train).parameters))
    if bad:
        raise ValueError(f"unknown brax PPO option(s) {bad}")
    return cfg, hidden, dfa_heads, bolt, env, start_share, full


def train_continuous(
    dfa: DFA,
    preset: str = "rgb",
    seed: int = 0,
    env_kwargs: dict[str, Any] | None = None,
    bolt_kwargs: dict[str, Any] | None = None,
    progress: Callable[[int, dict[str, float]], None] | None = None,
    **overrides: Any,
) -> ContinuousResult:
    """Train brax PPO on ``sapientino-continuous`` with ``dfa`` as the bolt's goal.

    Args:
      dfa: the goal DFA over (a subset of) the env's fluents (the learned DFA in the pipeline).
      preset: a key of :data:`PRESETS_BRAX`; ``overrides`` replace its entries.
      seed: brax's seed (same seed, same run).
      env_kwargs: :class:`~rbil_jax.envs.continuous.ContinuousParams` overrides.
      bolt_kwargs: :class:`RestrainingBolt` options over the preset's (``gamma`` defaults to
        ``discounting``).
      progress: called with ``(step, metrics)`` at each brax eval.

    Raises:
      ValueError: unknown preset or override key.
    """
    from brax.training.agents.ppo import networks as ppo_networks
    from brax.training.agents.ppo import train as ppo

    cfg, hidden, dfa_heads, bolt, env_kw, start_share, full = _split_preset(preset, overrides)
    env_kw = {**env_kw, **(env_kwargs or {})}
    bolt = {**bolt, **(bolt_kwargs or {})}
    env = make_bolted_env(dfa, env_kw, dfa_start_share=start_share, **bolt)
    eval_env = make_bolted_env(dfa, {**env_kw, "random_start": False}, **bolt)
    if dfa_heads:
        network_factory = functools.partial(
            make_dfa_head_networks, hidden=hidden, n_heads=env.dfa_one_hot_size)
    else:
        network_factory = functools.partial(
            ppo_networks.make_ppo_networks, policy_hidden_layer_sizes=hidden,
            value_hidden_layer_sizes=hidden)
    history: list[tuple[int, dict[str, float]]] = []

    def progress_fn(step: int, metrics: dict[str, Any]) -> None:
        m = {k: float(np.asarray(v)) for k, v in metrics.items() if np.ndim(v) == 0}
        history.append((int(step), m))
        if progress is not None:
            progress(int(step), m)

    t0 = time.perf_counter()
    with _device_put_replicated():
        make_policy, params, metrics = ppo.train(
            environment=env, eval_env=eval_env, episode_length=int(env.unwrapped.params.horizon),
            network_factory=network_factory, seed=seed, progress_fn=progress_fn, **cfg)
    wall = time.perf_counter() - t0
    inference = make_policy(params, deterministic=True)

    @jax.jit
    def policy(obs: jax.Array, key: jax.Array) -> jax.Array:
        return inference(obs, key)[0]

    steps = history[-1][0] if history else int(cfg["num_timesteps"])
    last = {k: float(np.asarray(v)) for k, v in metrics.items() if np.ndim(v) == 0}
    return ContinuousResult(policy, make_policy, params, env, eval_env, last, history, steps,
                            wall, full)


@struct.dataclass
class HorizonParams:
    """The params of a :class:`BraxAsEnv`: the brax env's horizon."""

    max_steps_in_episode: int = struct.field(pytree_node=False, default=200)


class BraxAsEnv:
    """A bolted brax env (``reset(rng)``, ``step(state, action)``) seen through the no-reset
    half of the gymnax-style API that :func:`rbil_jax.pipeline.rollout.rollout` plays:
    ``reset_env``, ``step_env`` (``terminated`` = brax's ``done``, which the env sets at its
    horizon), ``is_truncated`` (always false), ``fluents``, ``fluent_names``, ``render`` and
    ``default_params`` (the horizon). The reward is brax's (shaped)."""

    def __init__(self, env: Any):
        self.env = env
        self.fluent_names = tuple(env.fluent_names)
        self.default_params = HorizonParams(int(env.unwrapped.params.horizon))

    def reset_env(self, key: jax.Array, params: Any) -> tuple[jax.Array, Any]:
        s = self.env.reset(key)
        return s.obs, s

    def step_env(self, key: jax.Array, state: Any, action: jax.Array, params: Any):
        n = self.env.step(state, action)
        return n.obs, n, n.reward, n.done > 0, {}

    def is_truncated(self, state: Any, params: Any) -> jax.Array:
        return jnp.bool_(False)

    def fluents(self, state: Any) -> jax.Array:
        return self.env.fluents(state)

    def render(self, state: Any, params: Any = None) -> Any:
        return self.env.render(state, scale=48)


def brax_actor(policy: ContinuousResult | Callable, deterministic: bool = True) -> Callable:
    """``act(key, obs float32[N, d]) -> float32[N, 3]`` for the rollout: a
    :class:`ContinuousResult`'s deterministic (or sampled) policy, or a per-observation
    ``policy(obs, key)``, vmapped with one key per episode.

    Raises:
      ValueError: ``deterministic=False`` without a :class:`ContinuousResult`.
    """
    if isinstance(policy, ContinuousResult):
        if deterministic:
            policy = policy.policy
        else:
            inference = policy.make_policy(policy.params, deterministic=False)

            def policy(obs: jax.Array, key: jax.Array) -> jax.Array:
                return inference(obs, key)[0]
    elif not deterministic:
        raise ValueError("deterministic=False needs a ContinuousResult (its sampling policy)")

    def act(key: jax.Array, obs: jax.Array) -> jax.Array:
        return jax.vmap(policy)(obs, jax.random.split(key, obs.shape[0]))

    return act

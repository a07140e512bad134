"""Training the continuous learner (``sapientino-continuous`` + bolt) with brax's PPO, and
judging it by a task DFA.

- :data:`PRESETS_BRAX`: keyword presets for ``brax.training.agents.ppo.train`` (plus
  ``hidden`` for the network sizes and ``fail_reward`` for the bolt).
- :func:`train_continuous` ``(dfa, preset, ...)`` -> :class:`ContinuousResult` (policy,
  params, brax metrics, steps, wall time).
- :func:`evaluate_continuous` ``(result or policy, env, true_dfa, n_episodes)`` -> success
  rate and mean steps, from one jitted, vmapped rollout; success = the TRUE DFA accepts the
  episode's fluent trace (the learned bolt only shapes the learner's observation and reward).
"""

from __future__ import annotations

import dataclasses
import functools
import time
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from rbil_jax.automata.dfa import DFA
from rbil_jax.bolt import BraxBoltWrapper, RestrainingBolt, align_dfa, fluent_bits
from rbil_jax.envs.continuous import ContinuousSapientino

#: brax PPO presets. ``hidden``: MLP sizes of policy and value nets; ``goal_reward`` and
#: ``fail_reward``: the bolt's rewards on acceptance and on entering a rejecting sink;
#: ``shaping``, ``terminate_on``: the bolt's (see :class:`~rbil_jax.bolt.RestrainingBolt`);
#: ``dfa_heads``: one output layer per DFA state (:func:`make_dfa_head_networks`);
#: ``random_start``: train from uniform random poses (brax's evals and
#: :func:`evaluate_continuous` use the fixed start); the rest goes to
#: ``brax.training.agents.ppo.train``.
PRESETS_BRAX: dict[str, dict[str, Any]] = {
    # a few seconds: checks that everything runs (tests)
    "smoke": dict(
        num_timesteps=2_000, num_envs=16, batch_size=16, num_minibatches=2, unroll_length=8,
        num_updates_per_batch=1, num_evals=2, num_eval_envs=16, hidden=(16, 16),
        learning_rate=3e-4, entropy_cost=1e-2, discounting=0.99, fail_reward=-1.0,
    ),
    # the rgb task (red -> green -> blue) with the true or a learned DFA. Tuning runs (seed 1,
    # true DFA; benchmarks/continuous.py records the preset and its no-heads ablation): goal
    # reward 1 and the potential shaping -> the robot learns never to beep (a beep on a blank
    # cell fails, so every random episode fails); goal reward 30 and progress shaping -> red
    # only (12M steps); + per-DFA-state heads -> red and green; + entropy 0.03 -> the whole
    # task within 3M steps.
    "rgb": dict(
        num_timesteps=8_000_000, num_envs=256, batch_size=256, num_minibatches=8,
        unroll_length=20, num_updates_per_batch=4, num_evals=9, num_eval_envs=256,
        hidden=(128, 128), learning_rate=3e-4, entropy_cost=3e-2, discounting=0.99,
        gae_lambda=0.95, normalize_observations=False, reward_scaling=1.0,
        clipping_epsilon=0.2, max_grad_norm=0.5, goal_reward=30.0, fail_reward=-3.0,
        shaping="progress", dfa_heads=True, random_start=True,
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


def _brax_jax_compat() -> None:
    """brax 0.14.2's PPO calls ``jax.device_put_replicated``, removed in jax 0.10: install the
    migration guide's drop-in (stack on a leading device axis, shard it over ``devices``) on
    the ``jax`` module, only when the attribute is missing. Idempotent."""
    try:
        jax.device_put_replicated  # noqa: B018 - probing the attribute
        return
    except AttributeError:
        pass

    def device_put_replicated(x: Any, devices: Any) -> Any:
        devices = list(devices)
        mesh = jax.sharding.Mesh(np.array(devices), ("d",))
        sharding = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("d"))
        return jax.tree.map(
            lambda a: jax.device_put(jnp.stack([jnp.asarray(a)] * len(devices)), sharding), x
        )

    jax.device_put_replicated = device_put_replicated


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
    every stage's output starts from; ``benchmarks/continuous.py`` measures the preset with
    and without these heads.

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
                    fail_reward: float = 0.0, goal_reward: float = 1.0,
                    **bolt_kwargs: Any) -> Any:
    """``BraxBoltWrapper(ContinuousSapientino(**env_kwargs),
    RestrainingBolt([(dfa, goal_reward)]))``; ``bolt_kwargs`` go to :class:`RestrainingBolt`
    (``shaping``, ``terminate_on``, ``gamma``)."""
    env = ContinuousSapientino(**(env_kwargs or {}))
    return BraxBoltWrapper(env, RestrainingBolt([(dfa, float(goal_reward))], **bolt_kwargs),
                           fail_reward=fail_reward)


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
      bolt_kwargs: :class:`RestrainingBolt` options (``gamma`` defaults to ``discounting``).
      progress: called with ``(step, metrics)`` at each brax eval.

    Raises:
      ValueError: unknown preset or override key.
    """
    from brax.training.agents.ppo import networks as ppo_networks
    from brax.training.agents.ppo import train as ppo

    _brax_jax_compat()
    if preset not in PRESETS_BRAX:
        raise ValueError(f"unknown preset {preset!r}; valid: {sorted(PRESETS_BRAX)}")
    cfg = {**PRESETS_BRAX[preset], **overrides}
    full = {k: (list(v) if isinstance(v, tuple) else v) for k, v in cfg.items()}
    hidden = tuple(cfg.pop("hidden"))
    fail_reward = float(cfg.pop("fail_reward", 0.0))
    goal_reward = float(cfg.pop("goal_reward", 1.0))
    dfa_heads = bool(cfg.pop("dfa_heads", False))
    preset_bolt = {k: cfg.pop(k) for k in ("shaping", "terminate_on") if k in cfg}
    env_kwargs = {"random_start": bool(cfg.pop("random_start", False)), **(env_kwargs or {})}
    bolt_kwargs = {"gamma": float(cfg.get("discounting", 0.99)), **preset_bolt,
                   **(bolt_kwargs or {})}
    env = make_bolted_env(dfa, env_kwargs, fail_reward=fail_reward, goal_reward=goal_reward,
                          **bolt_kwargs)
    eval_env = make_bolted_env(dfa, {**env_kwargs, "random_start": False},
                               fail_reward=fail_reward, goal_reward=goal_reward, **bolt_kwargs)
    horizon = int(env.unwrapped.params.horizon)
    import inspect

    valid = set(inspect.signature(ppo.train).parameters)
    bad = sorted(set(cfg) - valid)
    if bad:
        raise ValueError(f"unknown brax PPO option(s) {bad}")
    if dfa_heads:
        network_factory = functools.partial(
            make_dfa_head_networks, hidden=hidden, n_heads=env.dfa_one_hot_size
        )
    else:
        network_factory = functools.partial(
            ppo_networks.make_ppo_networks,
            policy_hidden_layer_sizes=hidden,
            value_hidden_layer_sizes=hidden,
        )
    history: list[tuple[int, dict[str, float]]] = []

    def progress_fn(step: int, metrics: dict[str, Any]) -> None:
        m = {k: float(np.asarray(v)) for k, v in metrics.items() if np.ndim(v) == 0}
        history.append((int(step), m))
        if progress is not None:
            progress(int(step), m)

    t0 = time.perf_counter()
    make_policy, params, metrics = ppo.train(
        environment=env,
        eval_env=eval_env,
        episode_length=horizon,
        network_factory=network_factory,
        seed=seed,
        progress_fn=progress_fn,
        **cfg,
    )
    wall = time.perf_counter() - t0
    inference = make_policy(params, deterministic=True)

    @jax.jit
    def policy(obs: jax.Array, key: jax.Array) -> jax.Array:
        return inference(obs, key)[0]

    steps = history[-1][0] if history else int(cfg["num_timesteps"])
    last = {k: float(np.asarray(v)) for k, v in metrics.items() if np.ndim(v) == 0}
    return ContinuousResult(policy, make_policy, params, env, eval_env, last, history, steps,
                            wall, full)


def evaluate_continuous(
    policy: ContinuousResult | Callable[[jax.Array, jax.Array], jax.Array],
    true_dfa: DFA,
    env: Any = None,
    n_episodes: int = 1000,
    seed: int = 0,
    deterministic: bool = True,
) -> dict[str, float]:
    """Roll ``n_episodes`` episodes of ``policy`` in ``env`` (a bolted env; for a
    :class:`ContinuousResult`, its ``eval_env``: the training bolt, fixed start)
    and judge each by ``true_dfa``: success iff the true DFA accepts the episode's fluent trace.

    ``deterministic=False`` (only with a :class:`ContinuousResult`) samples the policy's
    actions: env and start are deterministic, so the deterministic policy plays one episode
    ``n_episodes`` times, and the sampled one ``n_episodes`` different episodes.

    An episode ends when the bolted env says ``done`` (its bolt terminates, or the horizon);
    the true DFA steps on the same fluents, in lock-step. One ``jit(vmap(scan))``.

    Returns ``{"success_rate", "mean_steps", "mean_steps_success", "bolt_accept_rate",
    "n_episodes"}`` (host floats; ``mean_steps_success`` is NaN without successes).
    """
    if isinstance(policy, ContinuousResult):
        env = policy.eval_env if env is None else env
        if deterministic:
            policy = policy.policy
        else:
            inference = policy.make_policy(policy.params, deterministic=False)

            def policy(obs: jax.Array, key: jax.Array) -> jax.Array:
                return inference(obs, key)[0]
    elif not deterministic:
        raise ValueError("deterministic=False needs a ContinuousResult (its sampling policy)")
    if env is None:
        raise ValueError("evaluate_continuous needs env (the bolted env of the policy)")
    horizon = int(env.unwrapped.params.horizon)
    true = align_dfa(true_dfa, env.fluent_names)
    trans = jnp.asarray(true.transitions)
    acc = jnp.asarray(true.accepting)

    def episode(key: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
        state = env.reset(key)

        def body(carry, k):
            state, q, done, length, bolt_acc = carry
            action = policy(state.obs, k)
            nxt = env.step(state, action)
            q2 = trans[q, fluent_bits(env.fluents(nxt))]
            live = ~done
            q = jnp.where(live, q2, q)
            length = length + live.astype(jnp.int32)
            bolt_acc = jnp.where(live, jnp.all(nxt.info["goal_reached"]), bolt_acc)
            state = jax.tree.map(lambda a, b: jnp.where(live, a, b), nxt, state)
            done = done | (nxt.done > 0)
            return (state, q, done, length, bolt_acc), None

        init = (state, jnp.asarray(true.initial, jnp.int32), jnp.bool_(False), jnp.int32(0),
                jnp.bool_(False))
        (_, q, _, length, bolt_acc), _ = jax.lax.scan(
            body, init, jax.random.split(jax.random.fold_in(key, 1), horizon)
        )
        return acc[q], length, bolt_acc

    keys = jax.random.split(jax.random.PRNGKey(seed), n_episodes)
    ok, length, bolt_acc = jax.jit(jax.vmap(episode))(keys)
    ok, length = np.asarray(ok), np.asarray(length)
    return {
        "success_rate": float(ok.mean()),
        "mean_steps": float(length.mean()),
        "mean_steps_success": float(length[ok].mean()) if ok.any() else float("nan"),
        "bolt_accept_rate": float(np.asarray(bolt_acc).mean()),
        "n_episodes": int(n_episodes),
    }


def record_episode(
    policy: ContinuousResult | Callable[[jax.Array, jax.Array], jax.Array],
    env: Any = None,
    seed: int = 0,
) -> list[Any]:
    """The states of one episode (reset state first, until ``done`` or the horizon), host
    loop over a jitted step; for :func:`save_gif` or inspection."""
    if isinstance(policy, ContinuousResult):
        env = policy.eval_env if env is None else env
        policy = policy.policy
    if env is None:
        raise ValueError("record_episode needs env (the bolted env of the policy)")
    step = jax.jit(env.step)
    key = jax.random.PRNGKey(seed)
    state = jax.jit(env.reset)(key)
    states = [state]
    for t in range(int(env.unwrapped.params.horizon)):
        state = step(state, policy(state.obs, jax.random.fold_in(key, t)))
        states.append(state)
        if float(state.done) > 0:
            break
    return states


def save_gif(env: Any, states: list[Any], path: str, fps: int = 8, scale: int = 48) -> None:
    """Render ``states`` with ``env.render`` and write an animated GIF (imageio), atomically."""
    import io

    import imageio.v2 as imageio

    from rbil_jax.io import atomic_write_bytes

    frames = [env.render(s, scale=scale) for s in states]
    frames += [frames[-1]] * fps  # hold the last frame a second
    buf = io.BytesIO()
    imageio.mimsave(buf, frames, format="GIF", duration=1.0 / fps, loop=0)
    atomic_write_bytes(path, buf.getvalue())


def main(argv: list[str] | None = None) -> dict[str, Any]:
    """``python -m rbil_jax.continuous_train [--preset rgb] [--steps N] [--gif PATH]``: train
    on the rgb task's true DFA, evaluate on 1000 episodes, print a JSON summary."""
    import argparse
    import json

    from rbil_jax.envs.sapientino import TASKS

    ap = argparse.ArgumentParser(description=main.__doc__)
    ap.add_argument("--preset", default="rgb", choices=sorted(PRESETS_BRAX))
    ap.add_argument("--task", default="rgb", choices=sorted(TASKS))
    ap.add_argument("--steps", type=int, default=None, help="num_timesteps override")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--episodes", type=int, default=1000)
    ap.add_argument("--gif", default=None, help="write one evaluation episode as a GIF")
    args = ap.parse_args(argv)
    dfa = TASKS[args.task].dfa()
    over = {} if args.steps is None else {"num_timesteps": args.steps}
    res = train_continuous(dfa, args.preset, seed=args.seed, **over)
    ev = evaluate_continuous(res, dfa, n_episodes=args.episodes, seed=args.seed)
    sampled = evaluate_continuous(res, dfa, n_episodes=args.episodes, seed=args.seed,
                                  deterministic=False)
    out = {"preset": args.preset, "task": args.task, "steps": res.steps,
           "train_wall_s": res.wall_s, **ev,
           "success_rate_sampled": sampled["success_rate"]}
    if args.gif:
        save_gif(res.eval_env, record_episode(res, seed=args.seed), args.gif)
        out["gif"] = args.gif
    print(json.dumps(out, indent=1))
    return out


if __name__ == "__main__":
    main()

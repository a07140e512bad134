"""Tests of PPO (rbil_jax.learners.ppo): config validation, learning the toy bolt task (jit and
vmap over seeds), determinism, checkpoint/resume, 1 vs 2 devices, NaN detection, the progress
callback."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from toy_corridor import Corridor, a_then_b

from rbil_jax.bolt import BoltWrapper, RestrainingBolt
from rbil_jax.io import load_checkpoint, save_checkpoint
from rbil_jax.learners.networks import Network, make_network
from rbil_jax.learners.novelty import Novelty, simhash
from rbil_jax.learners.ppo import (
    Polish,
    PPOConfig,
    actor,
    check_finite,
    lr_schedule,
    make_train,
    permutation,
    polish_step,
    reg_scale,
    restart_adam,
    run_updates,
)
from rbil_jax.learners.presets import PRESETS
from rbil_jax.pipeline.rollout import evaluate as rollout_evaluate

ROOT = Path(__file__).resolve().parents[1]
KEY0 = jax.random.PRNGKey(0)
GAMMA = 0.9
TOY = PPOConfig(
    num_envs=16, num_steps=16, total_timesteps=16 * 16 * 30, update_epochs=4,
    num_minibatches=4, lr=3e-3, gamma=GAMMA, ent_coef=0.01,
)


def toy_env():
    return BoltWrapper(Corridor(), RestrainingBolt([(a_then_b(), 1.0)], gamma=GAMMA))


def train_fn(config, env, params=None):
    """The jitted ``train(key)`` of ``config`` on ``env``."""
    return jax.jit(make_train(config, env, params).train)


def evaluate(env, params, policy_params, config, key, num_episodes, judge, greedy=True,
             also_judge=None):
    """The pipeline's evaluation of a PPO policy (``greedy`` argmax, else sampled)."""
    net = make_network(config.network, env.num_actions, env)
    return rollout_evaluate(env, params or env.default_params,
                            actor(net, policy_params, greedy), key, num_episodes, judge,
                            also_judge)


@pytest.fixture(scope="module")
def toy_train():
    env = toy_env()
    return env, train_fn(TOY, env, env.default_params)


@pytest.fixture(scope="module")
def toy_result(toy_train):
    _, train = toy_train
    return jax.device_get(train(jax.random.PRNGKey(0)))


# ------------------------------------------------------------------------------ config


@pytest.mark.parametrize(
    "changes, match",
    [
        (dict(num_envs=0), "num_envs"),
        (dict(num_minibatches=3), "divisible"),
        (dict(total_timesteps=10), "less than one update"),
        (dict(lr=-1.0), "lr"),
        (dict(lr=float("nan")), "lr"),
        (dict(gamma=1.5), "gamma"),
        (dict(clip_eps=0.0), "clip_eps"),
        (dict(ent_coef=-0.1), "ent_coef"),
        (dict(uniform_coef=-0.1), "uniform_coef"),
        (dict(network=(64, 64)), "network must be a Network"),
        (dict(polish=0.2), "polish must be a Polish or None"),
        (dict(novelty=4.0), "novelty must be a Novelty or None"),
    ],
)
def test_config_validation(changes, match):
    with pytest.raises(ValueError, match=match):
        PPOConfig(**changes)


@pytest.mark.parametrize(
    "make, match",
    [
        (lambda: Network(activation="sigmoidish"), "activation"),
        (lambda: Network(hidden_sizes=(64, 0)), "hidden_sizes"),
        (lambda: Network(hidden_sizes=()), "hidden_sizes"),
        (lambda: Polish(share=0.0), "share"),
        (lambda: Polish(share=1.0), "share"),
        (lambda: Polish(share=0.2, lr=0.0), "lr"),
        (lambda: Polish(share=0.2, reg_scale=-1.0), "reg_scale"),
        (lambda: Novelty(coef=0.0), "coef"),
        (lambda: Novelty(coef=float("inf")), "coef"),
        (lambda: Novelty(coef=1.0, bits=0), "bits"),
        (lambda: Novelty(coef=1.0, bits=25), "bits"),
    ],
)
def test_piece_validation(make, match):
    with pytest.raises(ValueError, match=match):
        make()


def test_config_derived_sizes_and_presets():
    c = PPOConfig(num_envs=8, num_steps=32, total_timesteps=10_000, num_minibatches=4)
    assert (c.batch_size, c.minibatch_size, c.num_updates) == (256, 64, 39)
    names = {"default", "sapientino-omni", "sapientino-diff", "minecraft-teleport",
             "minecraft-diff", "breakout-bullets", "breakout-ball"}
    assert names <= set(PRESETS)
    assert all(isinstance(p, PPOConfig) for p in PRESETS.values())
    with pytest.raises(ValueError, match="PPOConfig"):
        make_train({"num_envs": 4}, toy_env())
    assert (c.polish_updates, c.env_steps) == (0, 39 * 256)
    assert c.replace(polish=Polish(share=0.9)).polish_updates == 35


# ------------------------------------------------------------------------------ network options


def test_uniform_coef_keeps_rare_actions_alive():
    """The uniform cross-entropy term: on a policy that has all but stopped using an action,
    its gradient raises that action's logit at a rate that does not vanish with the
    probability (the entropy bonus's does)."""
    import optax

    def loss(logits, uniform, ent):
        lp = jax.nn.log_softmax(logits)
        entropy = -jnp.sum(jnp.exp(lp) * lp)
        return -ent * entropy - uniform * lp.mean()

    logits = jnp.array([5.0, 5.0, -10.0])  # P(action 2) ~ 1.5e-7
    g_uniform = jax.grad(loss)(logits, 0.03, 0.0)
    g_entropy = jax.grad(loss)(logits, 0.0, 0.03)
    np.testing.assert_allclose(-g_uniform[2], 0.03 / 3, rtol=1e-4)  # -(uniform/A)(1 - A p)
    assert abs(float(g_entropy[2])) < 1e-4
    # and in PPO: the coefficient changes the update, and 0 leaves the baseline loss unchanged
    env = toy_env()
    base = train_fn(TOY.replace(total_timesteps=16 * 16 * 2), env)(KEY0)
    more = train_fn(TOY.replace(total_timesteps=16 * 16 * 2, uniform_coef=0.5), env)(KEY0)
    diff = optax.tree.norm(jax.tree.map(lambda a, b: a - b, base.params, more.params))
    assert float(diff) > 1e-4


def test_polish_schedule_restarts_the_learning_rate():
    """The learning rate anneals to 0 at the polishing phase's first gradient step, then
    restarts at ``polish_lr`` and anneals to 0 at the run's end; without a phase it is the
    plain linear schedule."""
    c = PPOConfig(num_envs=4, num_steps=4, total_timesteps=160, update_epochs=1,
                  num_minibatches=1, lr=1e-3, polish=Polish(share=0.3, lr=4e-4))
    assert (c.num_updates, c.polish_updates) == (10, 3)
    # at least one update, never the whole run; none in a run of one update
    assert c.replace(polish=Polish(share=0.01)).polish_updates == 1
    assert c.replace(polish=Polish(share=0.99)).polish_updates == 9
    assert c.replace(total_timesteps=16).polish_updates == 0
    f = lr_schedule(c)
    got = [float(f(i)) for i in range(11)]
    np.testing.assert_allclose(got[:7], [1e-3 * (1 - i / 7) for i in range(7)], rtol=1e-5)
    np.testing.assert_allclose(got[7:], [4e-4, 4e-4 * 2 / 3, 4e-4 / 3, 0.0], atol=1e-9)
    plain = lr_schedule(c.replace(polish=None))
    np.testing.assert_allclose(float(plain(5)), 0.5e-3, rtol=1e-5)
    fixed = lr_schedule(c.replace(anneal_lr=False))
    assert (float(fixed(6)), float(fixed(7))) == pytest.approx((1e-3, 4e-4))


def test_restart_adam_zeroes_the_moments_only_where_asked():
    import optax

    tx = optax.chain(optax.clip_by_global_norm(0.5),
                     optax.adam(optax.linear_schedule(1e-3, 0.0, 100), eps=1e-5))
    p = {"w": jnp.ones(3)}
    st = tx.init(p)
    for _ in range(3):
        _, st = tx.update({"w": jnp.ones(3)}, st, p)
    kept = restart_adam(st, jnp.bool_(False))
    fresh = restart_adam(st, jnp.bool_(True))
    for a, b in zip(jax.tree.leaves(kept), jax.tree.leaves(st), strict=True):
        np.testing.assert_array_equal(a, b)
    adam, sched = fresh[1]
    assert int(adam.count) == 0 and float(jnp.abs(adam.mu["w"]).sum()) == 0.0
    assert float(jnp.abs(adam.nu["w"]).sum()) == 0.0
    assert int(sched.count) == 3  # the learning-rate schedule keeps counting


def test_polish_phase_sharpens_the_policy():
    """With a strong entropy bonus and uniform term, a polishing phase with
    ``Polish.reg_scale=0`` ends with a lower entropy than the same run without it; until the
    phase starts the regularisation and the learning rate are the same, step for step (and
    both runs' first update matches; later ones drift apart by rounding, the two programs
    being compiled differently, so only the schedules are compared exactly)."""
    env = toy_env()
    strong = TOY.replace(ent_coef=0.3, uniform_coef=0.3, anneal_lr=False)
    kept = train_fn(strong, env)(KEY0).metrics["entropy"]
    polish = strong.replace(polish=Polish(share=0.5, lr=strong.lr / 2, reg_scale=0.0))
    polished = train_fn(polish, env)(KEY0).metrics["entropy"]
    np.testing.assert_allclose(kept[:1], polished[:1], rtol=1e-5)
    steps = jnp.arange(polish.num_updates * polish.update_epochs * polish.num_minibatches)
    start = polish_step(polish)
    assert 0 < start < len(steps)
    scale = np.asarray(jax.vmap(lambda t: reg_scale(polish, t))(steps))
    lr = np.asarray(jax.vmap(lr_schedule(polish))(steps))
    assert (scale[:start] == 1.0).all() and (scale[start:] == 0.0).all()
    np.testing.assert_array_equal(lr[:start], np.float32(strong.lr))
    np.testing.assert_array_equal(lr[start:], np.float32(strong.lr / 2))
    assert reg_scale(strong, steps[-1]) == 1.0 and lr_schedule(strong) == strong.lr
    assert float(polished[-1]) < float(kept[-1]) - 0.2, (kept[-1], polished[-1])


def test_a_polish_started_early_runs_the_phase_from_there():
    """``trainer.polish`` (what a plateau stop does) moves a run to its polishing phase at the
    next update: ``polish_from`` names that update, Adam restarts, the phase's zero
    regularisation sharpens the policy from there, and the update count (the env steps) goes
    on; the phase's own start, untouched, is where the config schedules it."""
    env = toy_env()
    strong = TOY.replace(ent_coef=0.3, uniform_coef=0.3, anneal_lr=False,
                         polish=Polish(share=0.5, lr=TOY.lr, reg_scale=0.0))
    tr = make_train(strong, env)
    assert tr.polish_updates == strong.polish_updates == 15
    assert make_train(TOY, env).polish is None
    update = jax.jit(tr.update)
    runner = jax.jit(tr.init)(KEY0)
    for _ in range(3):
        runner, _ = update(runner)
    assert tr.polish_from(runner) is None
    early = tr.polish(runner)
    assert tr.polish_from(early) == 3
    kept, polished = runner, early
    kept_ent, pol_ent = [], []
    for i in range(strong.polish_updates):
        kept, mk = update(kept)
        polished, mp = update(polished)
        assert int(mp["env_steps"]) == int(mk["env_steps"]) == strong.batch_size * (4 + i)
        kept_ent.append(float(mk["entropy"]))
        pol_ent.append(float(mp["entropy"]))
        if i == 0:  # Adam restarted at the phase's first update
            adam = [n for n in jax.tree.leaves(
                polished.train_state.opt_state, is_leaf=lambda n: hasattr(n, "mu"))
                if hasattr(n, "mu")][0]
            assert int(adam.count) == strong.update_epochs * strong.num_minibatches
    assert tr.polish_from(polished) == 3 and int(polished.update) == 3 + 15
    assert pol_ent[-1] < kept_ent[-1] - 0.2, (kept_ent[-1], pol_ent[-1])
    # the run left alone entered its phase where the config schedules it
    assert int(kept.update) == 18 and tr.polish_from(kept) == 30 - 15


def test_simhash_buckets():
    """SimHash buckets lie in ``[0, 2**bits)``, are the same for the same observation (a fixed
    key, with and without jit) and tell one-hot observations apart."""
    bucket = simhash(16, 12)
    eye = jnp.eye(16, dtype=jnp.float32)
    b = np.asarray(bucket(eye))
    chex.assert_type(bucket(eye), jnp.int32)
    assert b.shape == (16,) and b.min() >= 0 and b.max() < 2**12
    assert len(set(b.tolist())) == 16
    np.testing.assert_array_equal(np.asarray(jax.jit(bucket)(eye)), b)
    np.testing.assert_array_equal(np.asarray(simhash(16, 12)(eye[::-1])), b[::-1])


def novel(coef: float) -> PPOConfig:
    return TOY.replace(novelty=Novelty(coef=coef, bits=12))


def test_novelty_bonus_counts_every_step_and_is_not_logged():
    """With a novelty bonus every env step adds one visit to the run's counts; the bonus
    (``metrics["novelty_bonus"]``, in ``(0, coef]``) decays as the counts grow; it is paid into
    the training reward but not the logged return: the first update (before any gradient step,
    so the same actions) logs the same returns as the run without it, on a bare env (no
    ``unshaped_reward`` in its info) and through a bolt. Off, the counts are one unused cell
    and the bonus is 0."""
    for env in (Corridor(8), toy_env()):
        on = train_fn(novel(0.5), env)(KEY0)
        off = train_fn(TOY, env)(KEY0)
        counts = np.asarray(on.runner_state.counts)
        assert counts.shape == (2**12,) and int(counts.sum()) == TOY.num_updates * TOY.batch_size
        bonus = np.asarray(on.metrics["novelty_bonus"])
        assert 0.0 < bonus[-1] < bonus[0] <= 0.5
        np.testing.assert_allclose(on.metrics["episode_return"][0],
                                   off.metrics["episode_return"][0], rtol=1e-6)
        assert not np.allclose(on.metrics["actor_loss"][1:], off.metrics["actor_loss"][1:])
        assert off.runner_state.counts.shape == (1,)
        assert float(jnp.abs(off.metrics["novelty_bonus"]).max()) == 0.0


def test_novelty_bonus_drives_the_policy_to_rarely_seen_states():
    """On a rewardless 16-cell corridor (every episode starts at the left end), the bonus
    makes the policy visit the far end: the last quarter of the cells gets at least twice
    the visits it gets with a negligible coefficient (which keeps the same counts)."""
    env = Corridor(16)
    far = np.asarray(simhash(16, 12)(jnp.eye(16, dtype=jnp.float32)))[12:]
    visits = {}
    for coef in (1e-6, 1.0):
        out = train_fn(novel(coef), env)(KEY0)
        visits[coef] = int(np.asarray(out.runner_state.counts)[far].sum())
    assert visits[1.0] >= 2 * visits[1e-6], visits


class BoolCorridor(Corridor):
    """The corridor with its one-hot observation as ``bool`` (as MinAtar's grids are)."""

    def obs(self, state):
        return super().obs(state).astype(bool)


def test_bool_observations_are_stored_as_bool_and_train_as_float():
    """A ``bool`` observation stays ``bool`` in the runner (a quarter of the bytes to store
    and gather) and trains exactly as the same observation given as ``float32``; the novelty
    hash reads it too."""
    cfg = novel(0.5)
    as_bool = train_fn(cfg, BoolCorridor(8))(KEY0)
    as_float = train_fn(cfg, Corridor(8))(KEY0)
    chex.assert_type(as_bool.runner_state.obs, bool)
    chex.assert_type(as_float.runner_state.obs, jnp.float32)
    chex.assert_trees_all_equal(as_bool.params, as_float.params)
    chex.assert_trees_all_equal(as_bool.runner_state.counts, as_float.runner_state.counts)


def test_dfa_heads_select_the_head_of_the_dfa_state():
    env = toy_env()
    q = env.dfa_one_hot_size
    assert q == env.tables.n_states[0]
    net = make_network(Network(dfa_heads=True), env.num_actions, env)
    obs0 = env.reset(KEY0)[0]
    obs = jnp.stack([obs0.at[-q:].set(jax.nn.one_hot(i, q)) for i in range(q)])
    p = net.init(KEY0, obs)
    n = len(TOY.network.hidden_sizes)
    head, vhead = p["params"][f"Dense_{n}"], p["params"][f"Dense_{2 * n + 1}"]
    assert head["kernel"].shape[-1] == q * env.num_actions and vhead["kernel"].shape[-1] == q
    logits, value = net.apply(p, obs)
    # move head 1 only: the logits and value of DFA state 1 change, the others do not
    head["bias"] = head["bias"].at[env.num_actions:2 * env.num_actions].add(5.0)
    vhead["bias"] = vhead["bias"].at[1].add(5.0)
    logits2, value2 = net.apply(p, obs)
    changed = np.any(np.abs(np.asarray(logits2 - logits)) > 1e-3, axis=-1)
    np.testing.assert_array_equal(changed, np.arange(q) == 1)
    np.testing.assert_allclose(np.asarray(value2 - value), 5.0 * (np.arange(q) == 1), atol=1e-5)
    # it trains (jit) and the evaluation rebuilds the same network from the env
    cfg = TOY.replace(network=Network(dfa_heads=True), uniform_coef=0.03)
    res = train_fn(cfg, env)(KEY0)
    ev = evaluate(env, None, res.params, cfg, KEY0, num_episodes=16, judge=a_then_b())
    assert np.isfinite(ev["mean_return"])


def test_dfa_heads_need_a_bolt():
    with pytest.raises(ValueError, match="restraining bolt"):
        make_network(Network(dfa_heads=True), 3, Corridor())
    with pytest.raises(ValueError, match="restraining bolt"):
        make_train(TOY.replace(network=Network(dfa_heads=True)), Corridor())


# ------------------------------------------------------------------------------ learning


def test_learns_toy_task(toy_train, toy_result):
    env, _ = toy_train
    m = toy_result.metrics
    assert m["goal_success"].shape == (TOY.num_updates,)
    assert np.nanmean(m["goal_success"][:2]) < 0.5  # starts off failing
    assert np.nanmean(m["goal_success"][-5:]) > 0.9
    assert np.nanmean(m["episode_length"][-5:]) < 8  # the optimum is 6 steps
    assert np.all(np.diff(m["env_steps"]) == TOY.batch_size)
    for k in ("actor_loss", "value_loss", "entropy", "approx_kl"):
        assert np.all(np.isfinite(m[k])), k
    check_finite(m)
    ev = evaluate(env, env.default_params, toy_result.params, TOY, jax.random.PRNGKey(5),
                  num_episodes=200, judge=a_then_b())
    assert ev["success_rate"] > 0.9
    assert 6.0 <= ev["mean_steps_to_success"] < 8
    assert ev["mean_return"] > 0.9
    # the judge reads the env's fluents, not the bolt: a judge over reordered fluents agrees
    ev2 = evaluate(env, env.default_params, toy_result.params, TOY, jax.random.PRNGKey(5),
                   num_episodes=200, judge=a_then_b(("b", "a")))
    assert ev2["success_rate"] == ev["success_rate"]
    # several judges, one rollout: each judge's rate equals its own evaluation's
    from toy_corridor import eventually_a

    ev3 = evaluate(env, env.default_params, toy_result.params, TOY, jax.random.PRNGKey(5),
                   num_episodes=200, judge=a_then_b(),
                   also_judge={"a": eventually_a(), "same": a_then_b()})
    alone = evaluate(env, env.default_params, toy_result.params, TOY, jax.random.PRNGKey(5),
                     num_episodes=200, judge=eventually_a())
    assert ev3["success_rate"] == ev3["success_rate_same"] == ev["success_rate"]
    assert ev3["success_rate_a"] == alone["success_rate"]


def test_untrained_policy_evaluates_poorly(toy_train):
    env, _ = toy_train
    runner = make_train(TOY, env).init(jax.random.PRNGKey(0))
    ev = evaluate(env, env.default_params, runner.train_state.params, TOY,
                  jax.random.PRNGKey(5), num_episodes=200, judge=a_then_b(), greedy=False)
    assert ev["success_rate"] < 0.5


def test_deterministic(toy_train, toy_result):
    _, train = toy_train
    again = jax.device_get(train(jax.random.PRNGKey(0)))
    for k, v in toy_result.metrics.items():
        np.testing.assert_array_equal(v, again.metrics[k], err_msg=k)
    other = jax.device_get(train(jax.random.PRNGKey(1)))
    assert not np.array_equal(other.metrics["actor_loss"], toy_result.metrics["actor_loss"])


def test_vmap_over_seeds(toy_train, toy_result):
    env, _ = toy_train
    train = make_train(TOY, env).train
    keys = jax.numpy.stack([jax.random.PRNGKey(0), jax.random.PRNGKey(7)])
    many = jax.device_get(jax.jit(jax.vmap(train))(keys))
    assert many.metrics["goal_success"].shape == (2, TOY.num_updates)
    # vmapped and single runs agree up to float reassociation, which training amplifies
    # over updates: compare the first updates tightly
    np.testing.assert_allclose(many.metrics["actor_loss"][0, :3],
                               toy_result.metrics["actor_loss"][:3], rtol=1e-3, atol=1e-5)
    np.testing.assert_allclose(many.metrics["episode_return"][0, :3],
                               toy_result.metrics["episode_return"][:3], rtol=1e-4)
    assert np.nanmean(many.metrics["goal_success"][:, -5:], axis=1).min() > 0.9


REPEATED_VMAP_SCRIPT = textwrap.dedent("""
    import sys
    sys.path[:0] = [{root!r}, {tests!r}]
    import jax
    from test_ppo import TOY, toy_env
    from rbil_jax.learners.ppo import make_train
    env = toy_env()
    cfg = TOY.replace(num_envs=64, total_timesteps=64 * 16 * 2)
    fn = jax.jit(jax.vmap(make_train(cfg, env).train)).lower(
        jax.random.split(jax.random.PRNGKey(0), 4)).compile()
    keys = jax.random.split(jax.random.PRNGKey(0), 4)
    for _ in range(6):
        jax.block_until_ready(fn(keys))
    print("OK")
""")


def test_compiled_vmap_over_seeds_can_be_called_again():
    """A compiled ``jit(vmap(train))`` over 4 seeds, called 6 times. With flax's orthogonal
    initialiser (a batched LAPACK QR under vmap) XLA:CPU deadlocked on the second or third call
    in most runs on this machine; :func:`rbil_jax.learners.networks.orthogonal` maps the QRs
    one by one."""
    script = REPEATED_VMAP_SCRIPT.format(root=str(ROOT), tests=str(ROOT / "tests"))
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          timeout=180, env={**os.environ, "JAX_PLATFORMS": "cpu"})
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "OK" in proc.stdout


@pytest.mark.parametrize("shape", [(45, 128), (128, 128), (128, 15), (64, 1)])
def test_orthogonal_init_equals_flax_with_and_without_vmap(shape):
    import flax.linen as nn

    from rbil_jax.learners.networks import orthogonal

    keys = jax.random.split(jax.random.PRNGKey(3), 3)
    ours = jax.jit(jax.vmap(lambda k: orthogonal(0.5)(k, shape)))(keys)
    theirs = np.stack([nn.initializers.orthogonal(0.5)(k, shape) for k in keys])
    np.testing.assert_array_equal(ours, theirs)
    np.testing.assert_array_equal(orthogonal(0.5)(keys[0], shape), theirs[0])
    q = np.asarray(theirs[0]) / 0.5
    small = min(shape)
    gram = q.T @ q if shape[0] >= shape[1] else q @ q.T
    np.testing.assert_allclose(gram, np.eye(small), atol=1e-5)


# ------------------------------------------------------------------------------ permutation


@pytest.mark.parametrize("n", [1, 7, 1000, 8192])
def test_permutation_is_a_permutation(n):
    perms = np.stack([np.asarray(jax.jit(permutation, static_argnums=1)(
        jax.random.PRNGKey(i), n)) for i in range(40)])
    assert perms.dtype == np.int32
    np.testing.assert_array_equal(np.sort(perms, axis=1), np.tile(np.arange(n), (40, 1)))
    if n >= 256:
        assert len({p.tobytes() for p in perms}) == 40
        # element 0 lands anywhere: its mean position is near the middle
        pos0 = np.argmax(perms == 0, axis=1)
        assert abs(pos0.mean() - (n - 1) / 2) < 0.25 * n


# ------------------------------------------------------------------------------ checkpoints


def test_checkpoint_resume_equals_uninterrupted(tmp_path):
    env = toy_env()
    cfg = TOY.replace(total_timesteps=TOY.batch_size * 4)
    train = make_train(cfg, env)
    run2 = jax.jit(lambda r, n: run_updates(train, r, n), static_argnums=1)
    key = jax.random.PRNGKey(3)
    whole = jax.jit(train.train)(key)
    full, m_full = whole.runner_state, whole.metrics
    half, m_a = run2(train.init(key), 2)
    path = save_checkpoint(tmp_path / "ckpt.msgpack", half)
    restored = load_checkpoint(path, train.init(jax.random.PRNGKey(99)))
    assert int(restored.update) == 2
    resumed, m_b = run2(restored, 2)
    for k in m_full:
        np.testing.assert_array_equal(
            np.concatenate([m_a[k], m_b[k]]), m_full[k], err_msg=k
        )
    for a, b in zip(jax.tree.leaves(full.train_state.params),
                    jax.tree.leaves(resumed.train_state.params), strict=True):
        np.testing.assert_array_equal(a, b)
    with pytest.raises(ValueError, match="cannot read"):
        load_checkpoint(tmp_path / "missing.msgpack", half)


# ------------------------------------------------------------------------------ devices

TWO_DEVICE_SCRIPT = textwrap.dedent(
    """
    import sys
    sys.path[:0] = [{root!r}, {tests!r}]
    import jax, numpy as np
    from toy_corridor import Corridor, a_then_b
    from rbil_jax.bolt import BoltWrapper, RestrainingBolt
    from rbil_jax.learners.ppo import PPOConfig, make_train, make_train_seeds
    assert len(jax.devices()) == 2, jax.devices()
    env = BoltWrapper(Corridor(), RestrainingBolt([(a_then_b(), 1.0)], gamma=0.9))
    cfg = PPOConfig(num_envs=8, num_steps=16, total_timesteps=8 * 16 * 3, num_minibatches=2,
                    lr=3e-3, gamma=0.9)
    key = jax.random.PRNGKey(0)
    one = jax.jit(make_train(cfg, env, devices=jax.devices()[:1]).train)(key)
    two = jax.jit(make_train(cfg, env).train)(key)
    shards = two.runner_state.obs.sharding
    assert len(shards.device_set) == 2, shards
    for k in ("actor_loss", "value_loss", "entropy", "episode_return"):
        np.testing.assert_allclose(one.metrics[k], two.metrics[k], rtol=1e-4, atol=1e-5,
                                   err_msg=k)
    many = make_train_seeds(cfg, env)(jax.numpy.stack([key, jax.random.PRNGKey(1)]))
    assert len(many.metrics["actor_loss"].sharding.device_set) == 2
    np.testing.assert_allclose(many.metrics["actor_loss"][0], one.metrics["actor_loss"],
                               rtol=1e-3, atol=1e-5)
    print("OK")
    """
)


def test_one_and_two_devices_agree():
    script = TWO_DEVICE_SCRIPT.format(root=str(ROOT), tests=str(ROOT / "tests"))
    env = {**os.environ, "XLA_FLAGS": "--xla_force_host_platform_device_count=2",
           "JAX_PLATFORMS": "cpu"}
    proc = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "OK" in proc.stdout


# ------------------------------------------------------------------------------ NaN, callback


def test_nan_detection_names_the_update():
    env = Corridor()  # a raw env (no bolt) whose rewards are NaN
    params = env.default_params.replace(reward_scale=float("nan"))
    cfg = TOY.replace(total_timesteps=TOY.batch_size * 2)
    result = train_fn(cfg, env, params)(jax.random.PRNGKey(0))
    assert bool(result.metrics["nonfinite"][0])
    with pytest.raises(FloatingPointError, match="update 0"):
        check_finite(result.metrics)


def test_progress_callback():
    calls = []
    env = toy_env()
    cfg = TOY.replace(total_timesteps=TOY.batch_size * 4)
    train = make_train(cfg, env, callback=lambda u, m: calls.append((u, m)), log_every=2)
    result = jax.block_until_ready(jax.jit(train.train)(jax.random.PRNGKey(0)))
    jax.effects_barrier()
    assert [u for u, _ in calls] == [2, 4]
    assert calls[-1][1]["env_steps"] == 4 * cfg.batch_size
    assert calls[-1][1]["actor_loss"] == pytest.approx(float(result.metrics["actor_loss"][-1]))
    with pytest.raises(ValueError, match="log_every"):
        make_train(cfg, env, callback=print, log_every=0)

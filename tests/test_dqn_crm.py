"""Tests of DQN with counterfactual updates (rbil_jax.learners.dqn_crm): the counterfactual
minibatch against a host loop over DFA states, learning the toy task, jit / vmap over seeds
and the pipeline's chunked checkpointed runner with resume, validation."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from tabular_helpers import TabCorridor
from test_q_crm import BOLTS, PROGRESS, host_cf, host_tables
from toy_corridor import Corridor, a_then_b, eventually_a

from rbil_jax.bolt import BoltWrapper, RestrainingBolt
from rbil_jax.learners import dqn_crm as D
from rbil_jax.pipeline.rollout import evaluate
from rbil_jax.pipeline.training import train_chunked

KEY = jax.random.PRNGKey(5)


def corridor(goals=None, **opts):
    goals = goals or BOLTS[PROGRESS][0]
    opts = opts or BOLTS[PROGRESS][1]
    return BoltWrapper(Corridor(4), RestrainingBolt(goals, gamma=0.9, **opts))


def test_counterfactual_batch_equals_a_host_loop():
    benv = corridor([(eventually_a(), 1.0), (a_then_b(), 3.0)], shaping="progress",
                    terminate_on="accept", fail_reward=-1.0)
    cfg = D.DQNCRMConfig(num_envs=2, num_steps=4, total_timesteps=8, buffer_size=16)
    trainer = D.make_train(cfg, benv)
    runner = trainer.init(KEY)
    rng = np.random.default_rng(1)
    n = 16
    buf = runner.buffer.replace(
        obs=jnp.asarray(rng.random((n, 4)), jnp.float32), action=jnp.arange(n) % 3,
        next_obs=jnp.asarray(rng.random((n, 4)), jnp.float32),
        symbol=jnp.asarray(rng.integers(0, 4, n), jnp.int32),
        reward=jnp.asarray(rng.normal(size=n), jnp.float32),
        terminated=jnp.asarray(rng.random(n) < 0.2), time_limit=jnp.asarray(rng.random(n) < 0.3),
        size=jnp.int32(n), ptr=jnp.int32(0))
    setup = D._Setup(cfg, None, None, None, benv.tables, 4, 3)
    rows = jnp.asarray([3, 0, 7, 7, 15])
    obs, action, reward, nxt, done = D.cf_batch(setup, buf, rows)
    t, n_dfa = host_tables(benv), benv.dfa_size
    assert obs.shape == (5, n_dfa, 4 + 2 + 4) and nxt.shape == obs.shape
    for i, row in enumerate(np.asarray(rows)):
        for q in range(n_dfa):
            q2, r, terminated = host_cf(t, q, int(buf.symbol[row]), float(buf.reward[row]),
                                        bool(buf.terminated[row]), bool(buf.time_limit[row]))
            hot = lambda j: np.concatenate([np.eye(2)[j % 2], np.eye(4)[j // 2]])  # noqa: E731
            np.testing.assert_array_equal(obs[i, q], np.concatenate([buf.obs[row], hot(q)]))
            np.testing.assert_array_equal(nxt[i, q],
                                          np.concatenate([buf.next_obs[row], hot(q2)]))
            np.testing.assert_allclose(float(reward[i, q]), r, rtol=1e-6, atol=1e-7)
            assert bool(done[i, q]) == terminated
        assert int(action[i]) == int(buf.action[row])


@pytest.mark.slow
def test_learns_the_corridor_and_resumes(tmp_path):
    benv = corridor()
    cfg = D.DQNCRMConfig(num_envs=8, num_steps=16, total_timesteps=8 * 16 * 40, gamma=0.9,
                         lr=1e-3, hidden_sizes=(64,), buffer_size=4096, batch_size=32,
                         learning_starts=256, target_every=50, eps_start=1.0, eps_end=0.05,
                         eps_steps=500)
    trainer = D.make_train(cfg, benv)
    whole = jax.jit(trainer.train)(KEY)
    params = trainer.policy(whole.runner_state)
    ev = evaluate(benv, benv.default_params, trainer.actor(params, True), KEY, 50, a_then_b())
    assert ev["success_rate"] == 1.0 and ev["mean_steps_to_success"] == 8
    ckpt = tmp_path / "dqn.msgpack"
    train_chunked(trainer, 10, KEY, ckpt, chunk_updates=5)
    resumed, metrics, _ = train_chunked(trainer, cfg.num_updates, KEY, ckpt, chunk_updates=5)
    for a, b in zip(jax.tree.leaves(resumed), jax.tree.leaves(params), strict=True):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(metrics["loss"], np.asarray(whole.metrics["loss"]), rtol=1e-4,
                               atol=1e-6)


@pytest.mark.slow
def test_vmap_over_seeds():
    cfg = D.DQNCRMConfig(num_envs=4, num_steps=8, total_timesteps=4 * 8 * 4,
                         hidden_sizes=(16,), buffer_size=256, learning_starts=32)
    trainer = D.make_train(cfg, corridor())
    keys = jax.random.split(KEY, 2)
    many = jax.jit(jax.vmap(trainer.train))(keys)
    one = jax.jit(trainer.train)(keys[1])
    np.testing.assert_allclose(many.metrics["loss"][1], one.metrics["loss"], rtol=1e-4,
                               atol=1e-6)
    assert many.runner_state.buffer.size.tolist() == [128, 128]


def test_validation():
    with pytest.raises(ValueError, match="bolted env"):
        D.make_train(D.DQNCRMConfig(), TabCorridor(4))
    for bad, match in (({"buffer_size": 0}, "buffer_size"), ({"hidden_sizes": ()}, "hidden"),
                       ({"max_grad_norm": 0.0}, "max_grad_norm"), ({"lr": -1.0}, "lr")):
        with pytest.raises(ValueError, match=match):
            D.DQNCRMConfig(**bad)

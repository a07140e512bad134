"""Tests of Sarsa(lambda) (rbil_jax.learners.sarsa_lambda): the Q table, traces and actions
equal a plain-Python replay of the same draws (a chain MDP, and a bolted corridor with several
envs), jit and vmap over seeds, the pipeline's chunked checkpointed runner with resume,
learning the toy task, config validation."""

from __future__ import annotations

import jax
import numpy as np
import pytest
from tabular_helpers import Chain, HostBolted, HostChain, TabCorridor, host_choose, host_draws
from toy_corridor import a_then_b

from rbil_jax.bolt import BoltWrapper, RestrainingBolt
from rbil_jax.learners import tabular as T
from rbil_jax.learners.sarsa_lambda import SarsaLambdaConfig, make_train
from rbil_jax.pipeline.rollout import evaluate
from rbil_jax.pipeline.training import train_chunked

KEY = jax.random.PRNGKey(7)


def bolted_corridor(**bolt):
    opts = {"shaping": "progress", "terminate_on": "accept", "fail_reward": -0.5, **bolt}
    return BoltWrapper(TabCorridor(4), RestrainingBolt([(a_then_b(), 1.0)], gamma=0.9, **opts))


def host_sarsa(cfg, envs, n_states, n_actions, n_dfa, key, num_updates):
    """Plain-Python Sarsa(lambda) over ``envs`` (host envs, one per parallel env) with the
    trainer's draws: ``(Q, traces, next actions, counts)``."""
    key = np.asarray(key)
    key, _, k_act = jax.random.split(key, 3)
    n = len(envs)
    q = np.full((n_states, n_actions), cfg.q_init, np.float32)
    e = np.zeros((n, n_states * n_actions), np.float32)
    counts = np.zeros(n_dfa, np.int64)
    rows = [env.reset() for env in envs]
    explore, rand, tie = host_draws(T.draws(k_act, (n,), n_actions))
    actions = host_choose(cfg, q, rows, counts, explore, rand, tie, n_dfa)
    gl = np.float32(cfg.gamma * cfg.lam)
    for _ in range(num_updates):
        key, d, _ = T.update_draws(key, cfg.num_steps, n, n_actions)
        explore, rand, tie = host_draws(d)
        for t in range(cfg.num_steps):
            out = [env.step(a) for env, a in zip(envs, actions, strict=True)]
            rows2 = [o[0] for o in out]
            acts2 = host_choose(cfg, q, rows2, counts, explore[t], rand[t], tie[t], n_dfa)
            deltas = []
            for i, (s, a) in enumerate(zip(rows, actions, strict=True)):
                _, r, done = out[i][:3]
                boot = np.float32(0.0) if done else q[rows2[i], acts2[i]]
                deltas.append(np.float32(r + np.float32(cfg.gamma) * boot) - q[s, a])
                if cfg.traces == "replacing":
                    e[i, s * n_actions + a] = 1.0
                else:
                    e[i, s * n_actions + a] += 1.0
            num = sum(d_ * e[i] for i, d_ in enumerate(deltas))
            den = np.maximum(np.minimum(e, 1.0).sum(axis=0), 1.0)
            q = q + np.float32(cfg.lr) * (num / den).reshape(q.shape)
            e = e * gl
            e[e < cfg.trace_cutoff] = 0.0
            for i, o in enumerate(out):
                if o[2]:
                    e[i] = 0.0
            rows, actions = rows2, acts2
    return q, e, np.array(actions), counts


@pytest.mark.parametrize("traces,tie", [pytest.param("replacing", "first", marks=pytest.mark.slow),
                                        ("accumulating", "random")])
def test_chain_equals_plain_python_replay(traces, tie):
    cfg = SarsaLambdaConfig(num_envs=1, num_steps=20, total_timesteps=20 * 15, gamma=0.9,
                            lr=0.3, lam=0.8, traces=traces, eps_start=1.0, eps_end=0.05,
                            eps_steps=120, tie_break=tie)
    env = Chain(5)
    trainer = make_train(cfg, env)
    res = jax.jit(trainer.train)(KEY)
    p = env.default_params
    host = [HostChain(5, p.max_steps_in_episode, p.step_reward)]
    q, e, actions, counts = host_sarsa(cfg, host, 5, 2, 1, KEY, cfg.num_updates)
    rs = res.runner_state
    np.testing.assert_allclose(np.asarray(rs.q_table), q, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(np.asarray(rs.traces), e, rtol=1e-5, atol=1e-6)
    np.testing.assert_array_equal(np.asarray(rs.action), actions)
    np.testing.assert_array_equal(np.asarray(rs.counts), counts)
    assert float(np.asarray(res.metrics["episodes"]).sum()) > 5  # episodes did end
    assert np.abs(q).max() > 0.1  # and the table moved


@pytest.mark.slow
def test_bolted_corridor_with_parallel_envs_equals_replay():
    """Three envs in one vmap, the DFA state in the table and in the per-state epsilon; the
    parallel updates merged by their batch mean."""
    cfg = SarsaLambdaConfig(num_envs=3, num_steps=16, total_timesteps=3 * 16 * 10, gamma=0.9,
                            lr=0.4, lam=0.7, eps_start=1.0, eps_end=0.1, eps_steps=150)
    benv = bolted_corridor()
    trainer = make_train(cfg, benv)
    res = jax.jit(trainer.train)(KEY)
    horizon = benv.default_params.max_steps_in_episode
    host = [HostBolted(benv, horizon) for _ in range(3)]
    n_dfa = benv.dfa_size
    q, e, actions, counts = host_sarsa(cfg, host, benv.tabular_size, 3, n_dfa, KEY,
                                       cfg.num_updates)
    rs = res.runner_state
    np.testing.assert_allclose(np.asarray(rs.q_table), q, rtol=1e-5, atol=1e-6)
    np.testing.assert_array_equal(np.asarray(rs.action), actions)
    np.testing.assert_array_equal(np.asarray(rs.counts), counts)
    assert counts.sum() == cfg.env_steps + cfg.num_envs  # one visit per step and start


@pytest.mark.slow
def test_vmap_over_seeds_equals_one_seed_at_a_time():
    cfg = SarsaLambdaConfig(num_envs=4, num_steps=8, total_timesteps=4 * 8 * 5, gamma=0.9)
    trainer = make_train(cfg, bolted_corridor())
    keys = jax.random.split(KEY, 3)
    many = jax.jit(jax.vmap(trainer.train))(keys)
    one = jax.jit(trainer.train)
    for i in range(3):
        single = one(keys[i])
        np.testing.assert_allclose(np.asarray(many.runner_state.q_table[i]),
                                   np.asarray(single.runner_state.q_table), rtol=1e-6)
        np.testing.assert_array_equal(np.asarray(many.metrics["episodes"][i]),
                                      np.asarray(single.metrics["episodes"]))
    assert not np.allclose(many.runner_state.q_table[0], many.runner_state.q_table[1])


@pytest.mark.slow
def test_train_chunked_checkpoint_resume_equals_one_call(tmp_path):
    cfg = SarsaLambdaConfig(num_envs=4, num_steps=8, total_timesteps=4 * 8 * 6, gamma=0.9)
    trainer = make_train(cfg, bolted_corridor())
    whole = jax.jit(trainer.train)(KEY)
    ckpt = tmp_path / "sarsa.msgpack"
    train_chunked(trainer, 4, KEY, ckpt, chunk_updates=2)  # "interrupted" after 4 updates
    q, metrics, _ = train_chunked(trainer, 6, KEY, ckpt, chunk_updates=2)
    np.testing.assert_array_equal(np.asarray(q), np.asarray(whole.runner_state.q_table))
    for k, v in whole.metrics.items():
        np.testing.assert_array_equal(metrics[k], np.asarray(v), err_msg=k)
    assert set(metrics) == {"episode_return", "episode_length", "episodes", "goal_success",
                            "failure", "env_steps", "epsilon", "td_error", "nonfinite"}
    assert int(metrics["env_steps"][-1]) == cfg.env_steps


@pytest.mark.slow
def test_learns_the_bolted_corridor():
    cfg = SarsaLambdaConfig(num_envs=8, num_steps=16, total_timesteps=8 * 16 * 40, gamma=0.9,
                            lr=0.3, lam=0.5, eps_start=0.8, eps_end=0.05, eps_steps=500)
    benv = bolted_corridor()
    trainer = make_train(cfg, benv)
    res = jax.jit(trainer.train)(KEY)
    q = trainer.policy(res.runner_state)
    ev = evaluate(benv, benv.default_params, trainer.actor(q, True), KEY, 50, a_then_b())
    assert ev["success_rate"] == 1.0
    assert ev["mean_steps_to_success"] == 8  # 3 right, beep (a), 3 left, beep (b): shortest
    untrained = trainer.policy(trainer.init(KEY))
    ev0 = evaluate(benv, benv.default_params, trainer.actor(untrained, True), KEY, 50,
                   a_then_b())
    assert ev0["success_rate"] == 0.0


@pytest.mark.parametrize("changes,match", [
    ({"num_envs": 0}, "num_envs"), ({"total_timesteps": 3}, "less than one update"),
    ({"gamma": 1.5}, "gamma"), ({"lr": 0.0}, "lr"), ({"lam": -0.1}, "lam"),
    ({"traces": "dutch"}, "traces"), ({"tie_break": "last"}, "tie_break"),
    ({"eps_end": 2.0}, "eps_end"), ({"eps_steps": -1}, "eps_steps"),
])
def test_config_validation(changes, match):
    with pytest.raises(ValueError, match=match):
        SarsaLambdaConfig(**changes)


def test_needs_the_tabular_protocol():
    from toy_corridor import Corridor

    with pytest.raises(ValueError, match="tabular protocol"):
        make_train(SarsaLambdaConfig(), Corridor())
    with pytest.raises(ValueError, match="SarsaLambdaConfig"):
        make_train(object(), Chain())

"""Tests of model-based CRM with optimistic exploration (rbil_jax.learners.rmax_crm): a sweep
checked transition by transition against a host loop over DFA states, the model's ring of
slots, a whole run equal to a plain-Python replay of the same draws, jit and vmap over seeds
with the pipeline's chunked resume, breakout-ball's Markov index, exhaustive exploration
solving a small breakout-ball from its fixed start, config and env validation."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from tabular_helpers import HostBolted, host_draws
from test_q_crm import BOLTS, PROGRESS, corridor, host_cf, host_tables

from rbil_jax.learners import tabular as T
from rbil_jax.learners.q_crm import counterfactual
from rbil_jax.learners.rmax_crm import (
    Model,
    RMaxCRMConfig,
    make_train,
    record,
    state_index,
    sweep,
)
from rbil_jax.pipeline.rollout import evaluate
from rbil_jax.pipeline.training import train_chunked

KEY = jax.random.PRNGKey(5)
v_cf = jax.vmap(counterfactual, in_axes=(None, 0, 0, 0, 0))


def progress_corridor():
    goals, opts = BOLTS[PROGRESS]
    return corridor(goals, **opts)


def host_backup(t, gamma, table, transitions, n_dfa):
    """Plain Python: every ``(s, a, s', symbol, r_env, env_term, limit)`` of ``transitions``
    (env rows) backed up from every DFA state against ``table`` as it was (Jacobi)."""
    out = table.copy()
    for s, a, s2, sym, r_env, term, limit in transitions:
        for q in range(n_dfa):
            q2, r, terminated = host_cf(t, q, sym, r_env, term, limit)
            boot = np.float32(0.0) if terminated else table[s2 * n_dfa + q2].max()
            out[s * n_dfa + q, a] = r + np.float32(gamma) * boot
    return out


def model_of(benv, rows):
    """A :class:`Model` of ``rows`` ``(s, a, s', symbol, r_env, env_term, limit, valid)``."""
    s, a, s2, sym, r_env, term, limit, valid = (np.asarray(c) for c in zip(*rows, strict=True))
    cf = v_cf(benv.tables, jnp.asarray(sym, jnp.int32), jnp.asarray(r_env, jnp.float32),
              jnp.asarray(term), jnp.asarray(limit))
    return Model(s=jnp.asarray(s, jnp.int32), a=jnp.asarray(a, jnp.int32),
                 s_next=jnp.asarray(s2, jnp.int32), cf=cf, valid=jnp.asarray(valid))


def test_a_sweep_equals_a_host_loop_over_dfa_states():
    goals, opts = BOLTS["two goals progress accept"]
    benv = corridor(goals, **opts)
    t, n_dfa = host_tables(benv), benv.dfa_size
    rng = np.random.default_rng(0)
    pairs = [(s, a) for s in range(4) for a in range(3)]
    rows = [(s, a, int(rng.integers(4)), int(rng.integers(4)), float(rng.normal()),
             bool(rng.random() < 0.2), bool(rng.random() < 0.2), bool(rng.random() < 0.8))
            for s, a in (pairs[i] for i in rng.permutation(len(pairs)))]
    table = rng.normal(size=(benv.tabular_size, 3)).astype(np.float32)
    cfg = RMaxCRMConfig(gamma=0.9)
    got = jax.jit(sweep, static_argnums=(0, 1))(cfg, n_dfa, jnp.asarray(table),
                                                model_of(benv, rows))
    want = host_backup(t, 0.9, table, [r[:7] for r in rows if r[7]], n_dfa)
    np.testing.assert_allclose(np.asarray(got), want, rtol=1e-6, atol=1e-6)
    invalid = [r for r in rows if not r[7]]
    assert invalid and all(np.array_equal(np.asarray(got)[r[0] * n_dfa: (r[0] + 1) * n_dfa, r[1]],
                                          table[r[0] * n_dfa: (r[0] + 1) * n_dfa, r[1]])
                           for r in invalid)


def test_the_model_is_a_ring_of_the_latest_transitions():
    benv = progress_corridor()
    cap, n = 5, 2
    zi = jnp.zeros((cap,), jnp.int32)
    zq = jnp.zeros((cap, benv.dfa_size), jnp.int32)
    from rbil_jax.learners.q_crm import Counterfactual

    m = Model(s=zi, a=zi, s_next=zi, valid=zi.astype(bool),
              cf=Counterfactual(zq, zq.astype(jnp.float32), zq.astype(bool)))
    for step in range(3):  # transitions 0..5: the 6th overwrites slot 0
        s = jnp.arange(n, dtype=jnp.int32) + 10 * step
        cf = v_cf(benv.tables, jnp.zeros(n, jnp.int32), jnp.zeros(n), jnp.zeros(n, bool),
                  jnp.zeros(n, bool))
        m = jax.jit(record)(m, jnp.int32(step), s, s % 3, s + 1, cf)
        if step == 1:
            assert np.asarray(m.valid).tolist() == [True] * 4 + [False]
    assert np.asarray(m.s).tolist() == [21, 1, 10, 11, 20]
    assert np.asarray(m.s_next).tolist() == [22, 2, 11, 12, 21]
    assert np.asarray(m.valid).all()


def host_run(cfg, benv, params, key):
    """Plain Python: the whole run of ``cfg`` on the corridor bolt, from the same draws."""
    t, n_dfa, n = host_tables(benv), benv.dfa_size, cfg.num_envs
    envs = [HostBolted(benv, params.max_steps_in_episode) for _ in range(n)]
    rows = [e.reset() for e in envs]
    explore = np.full((benv.tabular_size, 3), cfg.v_max, np.float32)
    exploit = np.full((benv.tabular_size, 3), -cfg.v_max, np.float32)
    ring: list = [None] * cfg.capacity
    step_no = 0
    key = np.asarray(jax.random.split(np.asarray(key))[0])
    for _ in range(cfg.num_updates):
        key, d, _ = T.update_draws(key, cfg.num_steps, n, 3)
        ex, rand, tie = host_draws(d)
        for step in range(cfg.num_steps):
            batch = []
            for i, e in enumerate(envs):
                qs = explore[rows[i]]
                cand = np.flatnonzero(qs == qs.max())
                a = int(rand[step][i]) if ex[step][i] < cfg.epsilon else int(
                    cand[np.argmax(tie[step][i][cand])])
                nxt, _, _, final, sym, r_env, limit = e.step(a)
                batch.append((rows[i] // n_dfa, a, final // n_dfa, sym, r_env, False, limit))
                ring[(step_no * n + i) % cfg.capacity] = batch[-1]
                rows[i] = nxt
            step_no += 1
            explore = host_backup(t, cfg.gamma, explore, batch, n_dfa)
            exploit = host_backup(t, cfg.gamma, exploit, batch, n_dfa)
        known = [x for x in ring if x is not None]
        for _ in range(cfg.sweeps):
            explore = host_backup(t, cfg.gamma, explore, known, n_dfa)
            exploit = host_backup(t, cfg.gamma, exploit, known, n_dfa)
    return explore, exploit


def test_whole_run_equals_plain_python_replay():
    """Two envs, random actions and tie-breaking, a ring that wraps: both tables after the run
    as a host loop gives them."""
    benv = progress_corridor()
    params = benv.default_params
    cfg = RMaxCRMConfig(num_envs=2, num_steps=8, total_timesteps=2 * 8 * 6, gamma=0.9,
                        v_max=3.0, sweeps=2, model_size=40, epsilon=0.2)
    res = jax.jit(make_train(cfg, benv, params).train)(KEY)
    explore, exploit = host_run(cfg, benv, params, KEY)
    rs = res.runner_state
    np.testing.assert_allclose(np.asarray(rs.q_explore), explore, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(np.asarray(rs.q_exploit), exploit, rtol=1e-5, atol=1e-5)
    assert int(rs.steps) == 48 and float(res.metrics["episodes"].sum()) > 1
    assert (explore < cfg.v_max).all()  # optimism has driven it to every pair of the corridor


def test_vmap_over_seeds_and_chunked_resume(tmp_path):
    benv = progress_corridor()
    cfg = RMaxCRMConfig(num_envs=2, num_steps=8, total_timesteps=2 * 8 * 6, gamma=0.9,
                        v_max=3.0, epsilon=0.3)
    trainer = make_train(cfg, benv)
    keys = jax.random.split(KEY, 3)
    many = jax.jit(jax.vmap(trainer.train))(keys)
    ckpt = tmp_path / "rmax.msgpack"
    train_chunked(trainer, 4, keys[1], ckpt, chunk_updates=2)
    q, metrics, _ = train_chunked(trainer, 6, keys[1], ckpt, chunk_updates=2)
    np.testing.assert_allclose(np.asarray(q), np.asarray(many.runner_state.q_exploit[1]))
    for k, v in many.metrics.items():
        np.testing.assert_allclose(metrics[k], np.asarray(v[1]), rtol=1e-6, err_msg=k)
    actions = np.asarray(many.runner_state.model.a)  # the seeds explore differently
    assert not np.array_equal(actions[0], actions[2])


def ball(**geometry):
    from rbil_jax.bolt import BoltWrapper, RestrainingBolt
    from rbil_jax.envs.base import make
    from rbil_jax.envs.breakout import left_to_right_task

    env, params = make("breakout-ball", random_start=False, **geometry)
    dfa = left_to_right_task(env.cols).dfa()
    bolt = RestrainingBolt([(dfa, 30.0)], gamma=0.99, shaping="progress",
                           terminate_on="accept_or_fail")
    return env, BoltWrapper(env, bolt), params, dfa


def test_breakout_ball_markov_index_is_its_state_without_time():
    env, benv, params, _ = ball()
    assert env.markov_size == env.tabular_size * 2 ** (env.rows * env.cols)
    assert benv.markov_size == env.markov_size * benv.dfa_size
    assert state_index(benv)[1] == benv.markov_size
    assert state_index(progress_corridor())[1] == progress_corridor().tabular_size

    def rollout(key):
        def one(st, k):
            k1, k2 = jax.random.split(k)
            a = jax.random.randint(k1, (), 0, 3)
            obs, st, _, _, _, _ = env.step(k2, st, a, params)
            return st, (env.markov_index(obs), st)

        _, st = env.reset(key, params)
        return jax.lax.scan(one, st, jax.random.split(key, 300))[1]

    idx, st = jax.jit(jax.vmap(rollout))(jax.random.split(KEY, 16))
    fields = np.concatenate([np.stack([np.asarray(getattr(st, f)).reshape(-1) for f in (
        "paddle", "ball_x", "ball_y", "ball_dx", "ball_dy")], 1),
        np.asarray(st.bricks).reshape(idx.size, -1)], 1)
    by_index: dict[int, tuple] = {}
    for i, row in zip(np.asarray(idx).reshape(-1), map(tuple, fields), strict=True):
        assert by_index.setdefault(int(i), row) == row  # one state per index
    assert len(set(by_index.values())) == len(by_index) > 150  # one index per state
    assert max(by_index) < env.markov_size


def test_explores_a_small_breakout_ball_to_its_solution():
    """A 1x2 wall from the fixed start: the exploiter accepts every episode, greedy and as
    trained, after a few thousand steps."""
    env, benv, params, dfa = ball(rows=1, cols=2, brick_width=2, gap=2)
    cfg = RMaxCRMConfig(total_timesteps=64 * 60, v_max=50.0)
    trainer = make_train(cfg, benv, params)
    res = jax.jit(trainer.train)(KEY)
    q = trainer.policy(res.runner_state)
    for greedy in (True, False):
        ev = evaluate(benv, params, trainer.actor(q, greedy), KEY, 20, dfa)
        assert ev["success_rate"] == 1.0, greedy


def test_validation():
    from tabular_helpers import Chain

    with pytest.raises(ValueError, match="bolted env"):
        make_train(RMaxCRMConfig(), Chain())
    with pytest.raises(ValueError, match="RMaxCRMConfig"):
        make_train(object(), progress_corridor())
    for bad, match in (({"v_max": 0.0}, "v_max"), ({"v_max": float("nan")}, "v_max"),
                       ({"sweeps": -1}, "sweeps"), ({"model_size": 1.5}, "model_size"),
                       ({"epsilon": 2.0}, "epsilon"), ({"tie_break": "max"}, "tie_break"),
                       ({"gamma": 1.5}, "gamma"), ({"num_envs": 0}, "num_envs")):
        with pytest.raises(ValueError, match=match):
            RMaxCRMConfig(**bad)
    _, benv, params, _ = ball(rows=4, cols=4)
    with pytest.raises(ValueError, match="table entries"):
        make_train(RMaxCRMConfig(), benv, params)

"""Tests of Q-learning with counterfactual updates (rbil_jax.learners.q_crm): the
counterfactual transitions and the update checked transition by transition against a host loop
over DFA states (one and two goals, each termination and shaping mode), a whole run equal to a
plain-Python replay of the same draws, jit and vmap over seeds, the pipeline's chunked
checkpointed runner with resume, learning, config and env validation."""

from __future__ import annotations

import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from tabular_helpers import HostBolted, TabCorridor, host_choose, host_draws
from toy_corridor import a_then_b, eventually_a

from rbil_jax.bolt import BoltWrapper, RestrainingBolt
from rbil_jax.learners import tabular as T
from rbil_jax.learners.q_crm import QCRMConfig, counterfactual, crm_update, make_train
from rbil_jax.pipeline.rollout import evaluate
from rbil_jax.pipeline.training import train_chunked

KEY = jax.random.PRNGKey(11)


def corridor(goals, **opts):
    return BoltWrapper(TabCorridor(4), RestrainingBolt(goals, gamma=0.9, **opts))


def host_cf(t, joint, symbol, r_env, env_term, limit):
    """Plain Python: the transition on ``symbol`` from joint DFA state ``joint`` (goal 0 the
    least significant digit), the goal counted paid in an accepting state: ``(joint', reward,
    terminated)``; the time limit ends the episode (for potential shaping) but is no
    termination."""
    n_states = t["n_states"]
    qs, rest = [], joint
    for n in n_states:
        qs.append(rest % n)
        rest //= n
    new = [int(t["trans"][g, q, symbol]) for g, q in enumerate(qs)]
    acc = [bool(t["acc"][g, q2]) for g, q2 in enumerate(new)]
    sink = [bool(t["sink"][g, q2]) for g, q2 in enumerate(new)]
    goal = np.float32(sum(float(t["rewards"][g]) for g in range(len(qs))
                          if acc[g] and not t["acc"][g, qs[g]]))
    if t["fail_reward"] and any(sink[g] and not t["sink"][g, qs[g]] for g in range(len(qs))):
        goal = goal + np.float32(t["fail_reward"])
    bolt_ends = {"accept": all(acc), "fail": any(sink), "accept_or_fail": all(acc) or any(sink),
                 "never": False}[t["terminate_on"]]
    ends = env_term or bolt_ends or limit
    phi = t["phi"]
    if t["mode"] == "progress":
        f = [(phi[g, q] if sink[g] else phi[g, q2]) - phi[g, q]
             for g, (q, q2) in enumerate(zip(qs, new, strict=True))]
    elif t["mode"] == "potential":
        f = [np.float32(t["gamma"]) * (np.float32(0.0) if ends else phi[g, q2]) - phi[g, q]
             for g, (q, q2) in enumerate(zip(qs, new, strict=True))]
    else:
        f = [np.float32(0.0)]
    joint2 = 0
    for g in reversed(range(len(qs))):
        joint2 = joint2 * n_states[g] + new[g]
    return joint2, (np.float32(r_env) + goal) + np.float32(sum(f)), env_term or bolt_ends


def host_tables(benv):
    t = benv.tables
    return {"trans": np.asarray(t.transitions), "acc": np.asarray(t.accepting),
            "sink": np.asarray(t.sink), "phi": np.asarray(t.potential, np.float32),
            "rewards": np.asarray(t.rewards), "n_states": t.n_states, "gamma": t.gamma,
            "fail_reward": t.fail_reward, "terminate_on": t.terminate_on,
            "mode": t.shaping_mode}


def host_update(cfg, t, q_table, transitions, n_dfa):
    """The batch-mean counterfactual Q-learning update of ``transitions`` ``(s, a, s', symbol,
    r_env, env_term, limit)`` (env rows, without the DFA part), by loops."""
    num = np.zeros_like(q_table)
    den = np.zeros_like(q_table)
    for s, a, s2, sym, r_env, term, limit in transitions:
        for q in range(n_dfa):
            q2, r, terminated = host_cf(t, q, sym, r_env, term, limit)
            boot = np.float32(0.0) if terminated else q_table[s2 * n_dfa + q2].max()
            target = r + np.float32(cfg.gamma) * boot
            num[s * n_dfa + q, a] += target - q_table[s * n_dfa + q, a]
            den[s * n_dfa + q, a] += 1.0
    return q_table + np.float32(cfg.lr) * num / np.maximum(den, 1.0)


PROGRESS = "a_then_b progress accept"
BOLTS = {
    "a_then_b progress accept": ([(a_then_b(), 1.0)], {"shaping": "progress",
                                                       "terminate_on": "accept",
                                                       "fail_reward": -0.5}),
    "a_then_b potential accept_or_fail": ([(a_then_b(), 2.0)], {"shaping": "potential"}),
    "two goals no shaping fail": ([(eventually_a(), 1.0), (a_then_b(), 3.0)],
                                  {"shaping": "none", "terminate_on": "fail"}),
    "two goals progress accept": ([(eventually_a(), 1.0), (a_then_b(), 3.0)],
                                  {"shaping": "progress", "terminate_on": "accept",
                                   "fail_reward": -1.0}),
}


# one of the bolts in the default suite (compiles are the cost), all four under -m slow
FAST_BOLTS = ("two goals progress accept",)


@pytest.mark.parametrize("name", [n if n in FAST_BOLTS else pytest.param(n, marks=pytest.mark.slow)
                                  for n in BOLTS])
def test_counterfactual_and_update_equal_a_host_loop_over_dfa_states(name):
    goals, opts = BOLTS[name]
    benv = corridor(goals, **opts)
    t, n_dfa = host_tables(benv), benv.dfa_size
    cfg = QCRMConfig(gamma=0.9, lr=0.5)
    rng = np.random.default_rng(0)
    lay = T.Layout(benv.tabular_size, n_dfa, 3)
    q_table = rng.normal(size=(lay.n_states, 3)).astype(np.float32)
    cases = list(itertools.product(range(4), [False, True], [False, True]))  # symbol, term, lim
    one = jax.jit(counterfactual)
    for sym, term, limit in cases:  # every joint state, one transition
        cf = one(benv.tables, jnp.int32(sym), jnp.float32(0.25), jnp.bool_(term),
                 jnp.bool_(limit))
        for q in range(n_dfa):
            q2, r, terminated = host_cf(t, q, sym, 0.25, term, limit)
            assert (int(cf.next_q[q]), bool(cf.done[q])) == (q2, terminated), (q, sym)
            np.testing.assert_allclose(float(cf.reward[q]), r, rtol=1e-6, atol=1e-7)
    # a batch of transitions, some on the same entries (merged by their mean)
    n = 12
    s = rng.integers(0, 4, n)
    s[3] = s[0]
    a = rng.integers(0, 3, n)
    a[3] = a[0]
    s2 = rng.integers(0, 4, n)
    sym = rng.integers(0, 4, n)
    r_env = rng.normal(size=n).astype(np.float32)
    term, limit = rng.random(n) < 0.2, rng.random(n) < 0.2
    cf = jax.vmap(counterfactual, in_axes=(None, 0, 0, 0, 0))(
        benv.tables, jnp.asarray(sym, jnp.int32), jnp.asarray(r_env), jnp.asarray(term),
        jnp.asarray(limit))
    got, _ = crm_update(cfg, lay, jnp.asarray(q_table), jnp.asarray(s, jnp.int32),
                        jnp.asarray(a, jnp.int32), jnp.asarray(s2, jnp.int32), cf)
    want = host_update(cfg, t, q_table, zip(s, a, s2, sym, r_env, term, limit, strict=True),
                       n_dfa)
    np.testing.assert_allclose(np.asarray(got), want, rtol=1e-5, atol=1e-6)
    assert not np.allclose(want, q_table)


def test_whole_run_equals_plain_python_replay():
    """Two envs, epsilon annealed per DFA state, random tie-breaking, an env reward: the table
    after the run, the visit counts and every update's transitions as a host loop gives them."""
    benv = corridor(BOLTS[PROGRESS][0], **BOLTS[PROGRESS][1])
    params = benv.default_params.replace(reward_scale=0.5)
    cfg = QCRMConfig(num_envs=2, num_steps=16, total_timesteps=2 * 16 * 12, gamma=0.9, lr=0.5,
                     eps_start=1.0, eps_end=0.1, eps_steps=200, q_init=0.3)
    res = jax.jit(make_train(cfg, benv, params).train)(KEY)
    t, n_dfa = host_tables(benv), benv.dfa_size
    envs = [HostBolted(benv, params.max_steps_in_episode, reward_scale=0.5) for _ in range(2)]
    rows = [e.reset() for e in envs]
    q_table = np.full((benv.tabular_size, 3), cfg.q_init, np.float32)
    counts = np.zeros(n_dfa, np.int64)
    key = np.asarray(jax.random.split(np.asarray(KEY))[0])
    for _ in range(cfg.num_updates):
        key, d, _ = T.update_draws(key, cfg.num_steps, 2, 3)
        explore, rand, tie = host_draws(d)
        for step in range(cfg.num_steps):
            acts = host_choose(cfg, q_table, rows, counts, explore[step], rand[step], tie[step],
                               n_dfa)
            batch = []
            for i, (e, s, a) in enumerate(zip(envs, rows, acts, strict=True)):
                nxt, _, _, final, sym, r_env, limit = e.step(a)
                batch.append((s // n_dfa, a, final // n_dfa, sym, r_env, False, limit))
                rows[i] = nxt
            q_table = host_update(cfg, t, q_table, batch, n_dfa)
    rs = res.runner_state
    np.testing.assert_allclose(np.asarray(rs.q_table), q_table, rtol=1e-5, atol=1e-6)
    np.testing.assert_array_equal(np.asarray(rs.counts), counts)
    assert float(res.metrics["episodes"].sum()) > 3


def test_vmap_over_seeds_and_chunked_resume(tmp_path):
    benv = corridor(BOLTS[PROGRESS][0], **BOLTS[PROGRESS][1])
    cfg = QCRMConfig(num_envs=4, num_steps=8, total_timesteps=4 * 8 * 6, gamma=0.9)
    trainer = make_train(cfg, benv)
    keys = jax.random.split(KEY, 3)
    many = jax.jit(jax.vmap(trainer.train))(keys)
    ckpt = tmp_path / "crm.msgpack"
    train_chunked(trainer, 4, keys[1], ckpt, chunk_updates=2)
    q, metrics, _ = train_chunked(trainer, 6, keys[1], ckpt, chunk_updates=2)
    np.testing.assert_allclose(np.asarray(q), np.asarray(many.runner_state.q_table[1]),
                               rtol=1e-6, atol=1e-7)
    for k, v in many.metrics.items():
        np.testing.assert_allclose(metrics[k], np.asarray(v[1]), rtol=1e-6, err_msg=k)
    assert not np.allclose(many.runner_state.q_table[0], many.runner_state.q_table[2])


@pytest.mark.slow
def test_learns_the_corridor_task_in_few_steps():
    benv = corridor(BOLTS[PROGRESS][0], **BOLTS[PROGRESS][1])
    cfg = QCRMConfig(num_envs=4, num_steps=16, total_timesteps=4 * 16 * 8, gamma=0.9,
                     q_init=1.0)  # optimistic: explores the corridor in 512 steps
    trainer = make_train(cfg, benv)
    res = jax.jit(trainer.train)(KEY)
    q = trainer.policy(res.runner_state)
    for greedy in (True, False):
        ev = evaluate(benv, benv.default_params, trainer.actor(q, greedy), KEY, 50, a_then_b())
        assert ev["success_rate"] == 1.0 and ev["mean_steps_to_success"] == 8


def test_validation():
    from tabular_helpers import Chain

    with pytest.raises(ValueError, match="bolted env"):
        make_train(QCRMConfig(), Chain())
    with pytest.raises(ValueError, match="QCRMConfig"):
        make_train(object(), corridor([(a_then_b(), 1.0)]))
    with pytest.raises(ValueError, match="tie_break"):
        QCRMConfig(tie_break="max")
    with pytest.raises(ValueError, match="q_init"):
        QCRMConfig(q_init=float("inf"))

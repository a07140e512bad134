"""Tests of the restraining bolt: symbols, one-gather stepping, rewards, termination, shaping,
the last-transition/auto-reset case, multiple goals, alphabet alignment, gymnax envs, the info
keys (episode statistics come from ``LogWrapper``), the brax wrapper's fail reward."""

from __future__ import annotations

import dataclasses

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from flax import struct
from hypothesis import given, settings
from hypothesis import strategies as st
from toy_corridor import Corridor, CorridorState, a_then_b, eventually_a

from rbil_jax.automata.dfa import DFA, random_dfa
from rbil_jax.bolt import (
    BoltEnvState,
    BoltState,
    BoltWrapper,
    RestrainingBolt,
    align_dfa,
    bolt_reset,
    bolt_step,
    fluent_bits,
    potentials,
)
from rbil_jax.envs.wrappers import LogWrapper

LEFT, RIGHT, BEEP = 0, 1, 2
KEY = jax.random.PRNGKey(0)


def run_actions(env, actions, params=None, jit=True):
    params = env.default_params if params is None else params
    step = jax.jit(env.step) if jit else env.step
    obs, state = env.reset(KEY, params)
    out = []
    for i, a in enumerate(actions):
        obs, state, r, term, trunc, info = step(jax.random.PRNGKey(i + 1), state, a, params)
        out.append((obs, state, float(r), bool(term), bool(trunc), info))
    return out


# ------------------------------------------------------------------------------ symbols


@settings(deadline=None)  # each new length compiles; slow on a loaded machine
@given(st.lists(st.booleans(), min_size=0, max_size=8))
def test_fluent_bits(bits):
    got = int(fluent_bits(jnp.array(bits, bool).reshape(len(bits))))
    assert got == sum(1 << i for i, b in enumerate(bits) if b)


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**31 - 1), st.integers(1, 5), st.integers(1, 6), st.integers(0, 12))
def test_one_gather_matches_dfa_run(seed, n1, n2, length):
    rng = np.random.default_rng(seed)
    fl = ("x", "y", "z")
    d1, d2 = random_dfa(rng, n1, fl), random_dfa(rng, n2, fl)
    bolt = RestrainingBolt([(d1, 1.0), (d2, 2.0)], shaping=False, terminate_on="never")
    tables = bolt.tables(fl)
    syms = rng.integers(0, 8, size=length).astype(np.int32)

    def body(s, sym):
        s, _, _, _ = bolt_step(tables, s, sym)
        return s, s.q

    final, _ = jax.lax.scan(body, bolt_reset(tables), jnp.asarray(syms))
    assert int(final.q[0]) == d1.run_host([int(s) for s in syms])
    assert int(final.q[1]) == d2.run_host([int(s) for s in syms])
    assert int(final.q[0]) == int(d1.jax().run(jnp.asarray(syms)))


# ------------------------------------------------------------------------------ rewards


def last_is_a() -> DFA:
    """Accepting iff the last step had ``a``: acceptance can be left and re-entered."""
    t = np.array([[0, 1, 0, 1], [0, 1, 0, 1]])
    return DFA.create(t, [False, True], 0, ("a", "b"))


@pytest.mark.parametrize("jit", [True, False])
def test_goal_reward_paid_once(jit):
    env = BoltWrapper(Corridor(), RestrainingBolt([(last_is_a(), 5.0)], shaping=False,
                                                 terminate_on="never"))
    out = run_actions(env, [RIGHT, RIGHT, BEEP, LEFT, RIGHT, BEEP, BEEP], jit=jit)
    rewards = [o[2] for o in out]
    assert rewards == [0, 0, 5.0, 0, 0, 0, 0]
    reached = [bool(o[5]["goal_reached"][0]) for o in out]
    assert reached == [False, False, True, False, False, True, True]


def test_reward_adds_env_reward():
    env = BoltWrapper(Corridor(), RestrainingBolt([(eventually_a(), 2.0)], shaping=False,
                                                 terminate_on="never"))
    params = env.default_params.replace(reward_scale=0.5)
    out = run_actions(env, [RIGHT, RIGHT, BEEP, BEEP], params)
    assert [o[2] for o in out] == [0, 0, 2.5, 0.5]
    assert [float(o[5]["unshaped_reward"]) for o in out] == [0, 0, 2.5, 0.5]


# ------------------------------------------------------------------------------ termination

FAIL_SEQ = [BEEP]  # b at the left end before any a: a_then_b's sink
ACCEPT_SEQ = [RIGHT, RIGHT, BEEP, LEFT, LEFT, BEEP]


@pytest.mark.parametrize(
    "mode, on_fail, on_accept",
    [("accept_or_fail", True, True), ("accept", False, True), ("fail", True, False),
     ("never", False, False)],
)
def test_termination_modes(mode, on_fail, on_accept):
    env = LogWrapper(BoltWrapper(Corridor(), RestrainingBolt([(a_then_b(), 1.0)],
                                                            terminate_on=mode)))
    out = run_actions(env, FAIL_SEQ)
    assert out[-1][3] == on_fail
    assert bool(out[-1][5]["failed"]) and bool(out[-1][5]["failure"])
    assert bool(out[-1][5]["returned_episode_failure"]) == on_fail
    out = run_actions(env, ACCEPT_SEQ)
    assert [o[3] for o in out] == [False] * 5 + [on_accept]
    assert bool(out[-1][5]["goal_reached"][0]) and bool(out[-1][5]["success"])
    assert bool(out[-1][5]["returned_episode_success"]) == on_accept
    if on_accept:  # auto-reset: the next observation is a fresh episode's
        obs, state = out[-1][0], out[-1][1]
        assert int(state.env_state.bolt.q[0]) == 0 and int(state.episode_length) == 0
        np.testing.assert_array_equal(obs, env.reset(KEY)[0])
        assert float(out[-1][5]["returned_episode_return"]) == 1.0
        assert int(out[-1][5]["returned_episode_length"]) == 6


def test_bad_terminate_on_and_goals():
    with pytest.raises(ValueError, match="terminate_on"):
        RestrainingBolt([(eventually_a(), 1.0)], terminate_on="sometimes")
    with pytest.raises(ValueError, match="at least one"):
        RestrainingBolt([])
    with pytest.raises(ValueError, match="gamma"):
        RestrainingBolt([(eventually_a(), 1.0)], gamma=1.5)
    with pytest.raises(ValueError, match="finite"):
        RestrainingBolt([(eventually_a(), float("nan"))])


# ------------------------------------------------------------------------------ last transition


@pytest.mark.parametrize("jit", [True, False])
def test_goal_on_truncation_step_counts(jit):
    """The episode's last step (a truncation, where the env auto-resets) satisfies the goal:
    the bolt sees its fluents, pays, and reports the goal reached."""
    env = BoltWrapper(Corridor(), RestrainingBolt([(eventually_a(), 1.0)], shaping=False,
                                                 terminate_on="never"))
    params = env.default_params.replace(max_steps_in_episode=3)
    out = run_actions(env, [RIGHT, RIGHT, BEEP, RIGHT], params, jit=jit)
    obs, state, r, term, trunc, info = out[2]
    assert trunc and not term and r == 1.0
    assert bool(info["goal_reached"][0]) and bool(info["success"]) and not bool(info["failure"])
    np.testing.assert_array_equal(info["fluents"], [True, False])
    np.testing.assert_array_equal(info["dfa_state"], [1])
    # the final observation is the accepting one, the returned one a fresh episode's
    np.testing.assert_array_equal(info["final_observation"][-2:], [0.0, 1.0])
    np.testing.assert_array_equal(obs[-2:], [1.0, 0.0])
    assert int(state.bolt.q[0]) == 0 and int(state.env_state.time) == 0
    # and the new episode starts from scratch
    assert not bool(out[3][5]["goal_reached"][0]) and out[3][2] == 0.0


# ------------------------------------------------------------------------------ several goals


def eventually_b() -> DFA:
    t = np.array([[0, 0, 1, 1], [1, 1, 1, 1]])
    return DFA.create(t, [False, True], 0, ("a", "b"))


def test_multiple_goals():
    bolt = RestrainingBolt([(eventually_a(), 1.0), (eventually_b(), 3.0)], shaping=False,
                           terminate_on="accept")
    env = BoltWrapper(Corridor(), bolt)
    assert env.observation_space().shape == (3 + 2 + 2,)
    out = run_actions(env, [BEEP, RIGHT, RIGHT, BEEP])
    assert [o[2] for o in out] == [3.0, 0, 0, 1.0]
    assert [o[3] for o in out] == [False, False, False, True]
    np.testing.assert_array_equal(out[0][5]["goal_reached"], [False, True])
    np.testing.assert_array_equal(out[3][5]["goal_reached"], [True, True])
    # success: all goals accepting at once
    assert [bool(o[5]["success"]) for o in out] == [False, False, False, True]
    # observation = position one-hot, then the one-hot of each DFA state
    np.testing.assert_array_equal(out[2][0], [0, 0, 1, 1, 0, 0, 1])


# ------------------------------------------------------------------------------ alphabets


def test_fluent_mismatch_raises():
    d = DFA.create(np.zeros((1, 4), int), [True], 0, ("a", "c"))
    with pytest.raises(ValueError, match="'c'"):
        BoltWrapper(Corridor(), RestrainingBolt([(d, 1.0)]))
    with pytest.raises(ValueError, match="fluent_names"):
        BoltWrapper(Corridor(), RestrainingBolt([(eventually_a(), 1.0)]),
                    fluents_fn=lambda s: jnp.zeros(2, bool))


@pytest.mark.parametrize("fluents", [("b", "a"), ("a",)])
def test_reordered_and_subset_dfas(fluents):
    ref = BoltWrapper(Corridor(), RestrainingBolt([(a_then_b(), 1.0)]))
    if fluents == ("a",):
        d, d_ref = eventually_a(("a",)), eventually_a()
        ref = BoltWrapper(Corridor(), RestrainingBolt([(d_ref, 1.0)]))
    else:
        d = a_then_b(fluents)
    env = BoltWrapper(Corridor(), RestrainingBolt([(d, 1.0)]))
    assert env.tables.transitions.shape[-1] == 4
    for seq in (FAIL_SEQ, ACCEPT_SEQ, [RIGHT, RIGHT, BEEP]):
        got, want = run_actions(env, seq), run_actions(ref, seq)
        for g, w in zip(got, want, strict=True):
            assert g[2:5] == w[2:5]
            np.testing.assert_array_equal(g[5]["dfa_state"], w[5]["dfa_state"])


def test_align_dfa_projection():
    d = eventually_a(("a",))
    aligned = align_dfa(d, ("z", "a", "y"))
    for s in range(8):
        assert aligned.transitions[0, s] == (1 if (s >> 1) & 1 else 0)


# ------------------------------------------------------------------------------ shaping


def test_potential_values():
    np.testing.assert_allclose(potentials(a_then_b(), 2.0), [0.0, 1.0, 2.0, -1.0])
    np.testing.assert_allclose(potentials(eventually_a(), 1.0), [0.0, 1.0])
    accepting_start = DFA.create(np.zeros((1, 4), int), [True], 0, ("a", "b"))
    np.testing.assert_allclose(potentials(accepting_start, 1.0), [0.0])


def test_potentials_count_only_the_symbols_the_env_can_emit():
    """make_bridge: over every valuation, ``wood & iron & factory`` in one step accepts from
    anywhere (flat potentials); over one-event symbols the stages are 0, 1 or 2 items away."""
    from rbil_jax.automata.dfa import distance_to_accept
    from rbil_jax.bolt import feasible_symbols
    from rbil_jax.envs.base import make
    from rbil_jax.envs.minecraft import TASKS

    dfa = TASKS["make_bridge"].dfa()
    env, _ = make("minecraft-diff")
    assert env.exclusive_fluents
    symbols = feasible_symbols(env, len(env.fluent_names))
    assert symbols == [0, 1, 2, 4, 8, 16, 32]
    assert sorted(distance_to_accept(dfa).tolist()) == [0, 1, 1, 1, 1]
    assert sorted(distance_to_accept(dfa, symbols).tolist()) == [0, 1, 2, 2, 3]
    np.testing.assert_allclose(sorted(potentials(dfa, 30.0, symbols)), [0, 10, 10, 20, 30])
    # the wrapper reads the env's flag
    tables = BoltWrapper(env, RestrainingBolt([(dfa, 30.0)])).tables
    np.testing.assert_allclose(sorted(np.asarray(tables.potential[0])), [0, 10, 10, 20, 30])
    assert feasible_symbols(Corridor(), 2) is None


def test_shaping_step_values():
    gamma = 0.9
    env = BoltWrapper(Corridor(), RestrainingBolt([(a_then_b(), 1.0)], gamma=gamma))
    out = run_actions(env, ACCEPT_SEQ)
    phi = [0.0, 0.5, 1.0]
    want = [0, 0, gamma * phi[1] - phi[0], gamma * phi[1] - phi[1], gamma * phi[1] - phi[1],
            1.0 + 0.0 - phi[1]]  # terminal potential is 0
    np.testing.assert_allclose([o[2] for o in out], want, rtol=1e-6)
    np.testing.assert_allclose([float(o[5]["shaping"]) for o in out],
                               np.array(want) - np.array([0, 0, 0, 0, 0, 1.0]), atol=1e-6)
    # truncation also ends the episode: potential 0 there
    params = env.default_params.replace(max_steps_in_episode=3)
    out = run_actions(env, [RIGHT, RIGHT, BEEP], params)
    assert out[-1][4] and out[-1][2] == pytest.approx(0.0 - 0.0)


def product_q_values(bolt: RestrainingBolt, gamma: float, iters: int = 400) -> np.ndarray:
    """Value iteration on corridor x DFA (terminal states absorbing, value 0), transitions
    read off the wrapper's step_env; Q[pos, q, action]."""
    env = BoltWrapper(Corridor(), bolt)
    params = env.default_params.replace(max_steps_in_episode=10**6)
    n_pos, n_q = 3, env.tables.n_states[0]
    step = jax.jit(env.step_env)
    nxt = np.zeros((n_pos, n_q, 3, 2), int)
    rew = np.zeros((n_pos, n_q, 3))
    term = np.zeros((n_pos, n_q, 3), bool)
    for p in range(n_pos):
        for q in range(n_q):
            s = BoltEnvState(
                env_state=CorridorState(jnp.int32(p), jnp.int32(0), jnp.int32(0)),
                bolt=BoltState(jnp.array([q], jnp.int32), jnp.array([False])),
            )
            for a in range(3):
                _, s2, r, te, _ = step(KEY, s, a, params)
                nxt[p, q, a] = int(s2.env_state.pos), int(s2.bolt.q[0])
                rew[p, q, a], term[p, q, a] = float(r), bool(te)
    v = np.zeros((n_pos, n_q))
    for _ in range(iters):
        qv = rew + gamma * np.where(term, 0.0, v[nxt[..., 0], nxt[..., 1]])
        v = qv.max(-1)
    return qv


def test_shaping_preserves_optimal_policy():
    gamma = 0.9
    q_plain = product_q_values(RestrainingBolt([(a_then_b(), 1.0)], shaping=False,
                                               gamma=gamma), gamma)
    q_shaped = product_q_values(RestrainingBolt([(a_then_b(), 1.0)], shaping=True,
                                                gamma=gamma), gamma)
    phi = potentials(a_then_b(), 1.0)
    # non-terminal product states: DFA states 0 and 1 (2 accepts, 3 fails -> terminated)
    live = (slice(None), slice(0, 2))
    # Ng et al.: Q_shaped(s, a) = Q(s, a) - phi(s) exactly, hence the same greedy policy
    np.testing.assert_allclose(q_shaped[live], q_plain[live] - phi[None, :2, None], atol=1e-5)
    best = lambda q: q >= q.max(-1, keepdims=True) - 1e-6
    np.testing.assert_array_equal(best(q_shaped[live]), best(q_plain[live]))
    assert not np.allclose(q_shaped[live], q_plain[live])  # shaping did change the values


# ------------------------------------------------------------------------------ gymnax


def test_gymnax_breakout_with_fluents_fn():
    import gymnax

    genv, gparams = gymnax.make("Breakout-MinAtar")
    hit_once = DFA.create(np.array([[0, 1], [1, 1]]), [False, True], 0, ("hit",))
    bolt = RestrainingBolt([(hit_once, 10.0)], shaping=False, terminate_on="accept")
    env = BoltWrapper(genv, bolt, fluents_fn=lambda s: jnp.array([s.strike]),
                      fluent_names=("hit",))
    assert env.fluent_names == ("hit",)
    assert env.observation_space(gparams).shape == (10 * 10 * 4 + 2,)
    n = 32
    keys = jax.random.split(jax.random.PRNGKey(1), n)
    obs, state = jax.vmap(env.reset, in_axes=(0, None))(keys, gparams)
    chex.assert_shape(obs, (n, 402))
    chex.assert_type(obs, jnp.float32)
    step = jax.jit(jax.vmap(env.step, in_axes=(0, 0, 0, None)))
    hits = 0
    for t in range(80):
        k = jax.random.split(jax.random.PRNGKey(100 + t), 2 * n)
        action = jax.random.randint(k[0], (n,), 0, 3)
        obs, state, r, term, trunc, info = step(k[n:], state, action, gparams)
        hit = np.asarray(info["fluents"][:, 0])
        env_r = np.asarray(info["unshaped_reward"]) - 10.0 * hit
        # the fluent is exactly "a brick was hit", i.e. env reward > 0
        np.testing.assert_array_equal(hit, env_r > 0)
        # on a hit the goal is reached and the episode ends (terminate_on="accept")
        np.testing.assert_array_equal(np.asarray(info["goal_reached"][:, 0]), hit)
        assert np.all(np.asarray(term)[hit])
        fresh = np.asarray(obs)[hit, -2:]
        np.testing.assert_array_equal(fresh, np.tile([1.0, 0.0], (hit.sum(), 1)))
        hits += hit.sum()
    assert hits > 0


# ------------------------------------------------------------------------------ progress shaping


def _walk(bolt, symbols, ends=None):
    """Rewards (goal/fail reward + shaping) along ``symbols`` through the pure bolt functions."""
    from rbil_jax.bolt import bolt_shaping

    tables = bolt.tables(("a", "b"))
    state = bolt_reset(tables)
    out = []
    for i, s in enumerate(symbols):
        new, r, _, _ = bolt_step(tables, state, jnp.int32(s))
        end = jnp.bool_(ends is not None and ends[i])
        out.append(float(r) + float(bolt_shaping(tables, state.q, new.q, end)))
        state = new
    return out


def test_progress_shaping_keeps_progress_on_failure_and_at_the_end():
    a, b = 1, 2
    bolt = RestrainingBolt([(a_then_b(), 2.0)], shaping="progress", gamma=0.9)
    # potentials [0, 1, 2, sink]: a pays +1 undiscounted, staying pays nothing
    np.testing.assert_allclose(_walk(bolt, [0, a, 0, 0]), [0.0, 1.0, 0.0, 0.0])
    # the episode's end does not undo it (unlike the invariant form)
    np.testing.assert_allclose(_walk(bolt, [a, 0], ends=[False, True]), [1.0, 0.0])
    # reaching acceptance: goal reward + the last level of progress
    np.testing.assert_allclose(_walk(bolt, [a, b]), [1.0, 2.0 + 1.0])
    # failing (b before a) keeps the potential reached: F = 0
    np.testing.assert_allclose(_walk(bolt, [b, a]), [0.0, 0.0])
    inv = RestrainingBolt([(a_then_b(), 2.0)], shaping="potential", gamma=0.9)
    np.testing.assert_allclose(_walk(inv, [a, 0], ends=[False, True]), [0.9, -1.0], rtol=1e-6)


def test_fail_reward_paid_once_on_entering_a_sink():
    a, b = 1, 2
    bolt = RestrainingBolt([(a_then_b(), 1.0)], shaping=False, fail_reward=-3.0)
    np.testing.assert_allclose(_walk(bolt, [0, b, b, a]), [0.0, -3.0, 0.0, 0.0])
    np.testing.assert_allclose(_walk(bolt, [a, b]), [0.0, 1.0])


def test_shaping_mode_validation():
    with pytest.raises(ValueError, match="unknown shaping"):
        RestrainingBolt([(a_then_b(), 1.0)], shaping="sometimes")
    with pytest.raises(ValueError, match="fail_reward"):
        RestrainingBolt([(a_then_b(), 1.0)], fail_reward=float("nan"))
    assert RestrainingBolt([(a_then_b(), 1.0)], shaping=True).shaping == "potential"
    assert RestrainingBolt([(a_then_b(), 1.0)], shaping=False).shaping == "none"


# ------------------------------------------------------------------------------ info keys

BOLT_INFO = {"fluents", "dfa_state", "goal_reached", "success", "failed", "failure", "goal_reward",
             "shaping", "unshaped_reward", "terminated", "truncated"}


def test_info_keys_and_state_hold_no_episode_statistics():
    """The bolt's info keys (statistics are LogWrapper's), with ``success`` = all goals
    accepting and ``failure`` = ``failed``, on ``step`` and on ``step_env``."""
    env = BoltWrapper(Corridor(), RestrainingBolt([(a_then_b(), 1.0)], terminate_on="never"))
    out = run_actions(env, [BEEP, RIGHT])  # b first: a_then_b's sink
    assert set(out[0][5]) == BOLT_INFO | {"final_observation"}
    assert [f.name for f in dataclasses.fields(BoltEnvState)] == ["env_state", "bolt"]
    for o in out:
        assert bool(o[5]["failure"]) == bool(o[5]["failed"]) is True
        assert not bool(o[5]["success"])
        assert o[5]["success"].dtype == o[5]["failure"].dtype == jnp.bool_
    params = env.default_params
    _, s = env.reset_env(KEY, params)
    for a in ACCEPT_SEQ:
        _, s, _, _, info = env.step_env(KEY, s, a, params)
    assert set(info) == BOLT_INFO
    assert bool(info["success"]) and not bool(info["failure"])


# ------------------------------------------------------------------------------ brax fail reward


@struct.dataclass
class _FlState:
    fluents: jax.Array
    time: jax.Array


def _brax_corridor():
    """A brax env whose action is the fluent valuation ``(a, b)`` (``> 0.5``), reward 0 (as the
    corridor's)."""
    from brax.envs.base import Env, State

    class BraxFluents(Env):
        fluent_names = ("a", "b")
        observation_size = 2
        action_size = 2
        backend = "jnp"

        def reset(self, rng):
            ps = _FlState(jnp.zeros(2, bool), jnp.int32(0))
            return State(ps, jnp.zeros(2), jnp.float32(0), jnp.float32(0), {}, {})

        def step(self, state, action):
            ps = _FlState(action > 0.5, state.pipeline_state.time + 1)
            return state.replace(pipeline_state=ps, reward=jnp.float32(0.0))

        def fluents(self, state):
            return state.pipeline_state.fluents

    return BraxFluents()


@pytest.mark.parametrize("shaping", ["none", "progress", "potential"])
def test_brax_wrapper_pays_the_bolts_fail_reward_exactly_once(shaping):
    """The fail reward is the RestrainingBolt's, paid once on entering the sink (it was paid
    twice when the brax wrapper had its own as well); rewards equal the grid BoltWrapper's."""
    from rbil_jax.bolt import BraxBoltWrapper

    bolt = RestrainingBolt([(a_then_b(), 1.0)], shaping=shaping, terminate_on="accept",
                           fail_reward=-3.0)
    env = BraxBoltWrapper(_brax_corridor(), bolt)
    grid = BoltWrapper(Corridor(), bolt)
    gp = grid.default_params
    _, gs = grid.reset_env(KEY, gp)
    s = env.reset(KEY)
    step = jax.jit(env.step)
    # b before a enters the sink; it stays there (terminate_on="accept": no termination)
    fluents = [(0, 0), (0, 1), (0, 1), (0, 0), (0, 0), (1, 0)]
    grid_actions = [LEFT, BEEP, BEEP, RIGHT, RIGHT, BEEP]  # the same fluents in the corridor
    bolt_rewards, failed_steps = [], []
    for f, a in zip(fluents, grid_actions, strict=True):
        s = step(s, jnp.array(f, jnp.float32))
        _, gs, gr, _, ginfo = grid.step_env(KEY, gs, a, gp)
        np.testing.assert_array_equal(ginfo["fluents"], np.array(f, bool))
        assert np.float32(s.reward) == np.float32(gr)  # the same float32 arithmetic
        bolt_rewards.append(float(s.metrics["goal_reward"]))
        failed_steps.append(float(s.metrics["bolt_failed"]))
        assert not bool(s.done)
    assert bolt_rewards == [0.0, -3.0, 0.0, 0.0, 0.0, 0.0]
    assert failed_steps == [0.0, 1.0, 0.0, 0.0, 0.0, 0.0]
    if shaping == "none":  # the step into the sink pays -3 once, not -6
        s2 = step(step(env.reset(KEY), jnp.zeros(2)), jnp.array([0.0, 1.0]))
        assert float(s2.reward) == -3.0
    with pytest.raises(TypeError):
        BraxBoltWrapper(_brax_corridor(), bolt, fail_reward=-3.0)  # the removed second one


def test_feasible_words_follows_the_declared_fluents():
    """``feasible_words``: exclusive (one fluent per step), once (each fluent once), both, or
    None; its fluent order is the caller's; foreign fluents raise."""
    import types

    from rbil_jax.automata.dfa import accepts_symbols
    from rbil_jax.bolt import feasible_words

    def env(exclusive, once):
        return types.SimpleNamespace(fluent_names=("a", "b"), exclusive_fluents=exclusive,
                                     once_fluents=once)

    words = [(), (1, 1), (3,), (1, 2), (2, 0, 2), (3, 1)]
    assert feasible_words(env(False, False), ("a", "b")) is None
    expect = {(True, False): [1, 1, 0, 1, 1, 0], (False, True): [1, 0, 1, 1, 0, 0],
              (True, True): [1, 0, 0, 1, 0, 0]}
    for (ex, once), want in expect.items():
        got = accepts_symbols(feasible_words(env(ex, once), ("a", "b")), words)
        assert got.tolist() == [bool(w) for w in want], (ex, once)
    swapped = feasible_words(env(False, True), ("b", "a"))
    assert swapped.fluents == ("b", "a")
    with pytest.raises(ValueError, match="are not the env's"):
        feasible_words(env(True, True), ("a", "c"))

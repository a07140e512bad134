"""DFA learning: consistency, exact identification, SAT minimality, L* vs AALpy, reports."""

from __future__ import annotations

import itertools
import json

import chex
import jax
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from rbil_jax.automata.dfa import DFA, accepts_symbols, equivalent, is_sink, minimize, random_dfa
from rbil_jax.automata.learn import dfa_report, learn_dfa
from rbil_jax.automata.lstar import DatasetEquivalence, dataset_membership, run_lstar
from rbil_jax.automata.passive import build_apta, edsm, rpni, sat_identify
from rbil_jax.automata.traces import TraceSet, sample_traces

AB = ("a", "b")
CONFIGS = [
    ("rpni", {}),
    ("rpni", {"sinks": True}),
    ("edsm", {}),
    ("edsm", {"sinks": True}),
    ("sat", {}),
    ("sat", {"sinks": True}),
    ("lstar", {"oracle": "open"}),
    ("lstar", {"oracle": "closed"}),
    ("lstar", {"oracle": "hybrid", "passive": "rpni"}),
    ("lstar", {"oracle": "hybrid", "passive": "edsm"}),
    ("lstar", {"oracle": "hybrid", "passive": "sat"}),
]
CONFIG_IDS = [a + "-" + "-".join(str(v) for v in o.values()) for a, o in CONFIGS]

labelled = st.dictionaries(
    keys=st.lists(st.integers(0, 3), max_size=8).map(tuple), values=st.booleans(), max_size=30
)


def traceset(d: dict, drop_empty: bool = False) -> TraceSet:
    pos = [w for w, y in d.items() if y]
    neg = [w for w, y in d.items() if not y]
    if drop_empty:  # keep labels consistent after dropping empty steps
        seen: dict = {}
        for w, y in d.items():
            seen.setdefault(tuple(s for s in w if s), y)
        pos = [w for w, y in seen.items() if y]
        neg = [w for w, y in seen.items() if not y]
    return TraceSet(AB, pos, neg, drop_empty=drop_empty)


def consistent(dfa: DFA, ts: TraceSet) -> bool:
    words, labels = ts.words_and_labels()
    return bool(np.array_equal(accepts_symbols(dfa, words), labels)) if words else True


# ------------------------------------------------------------------ consistency (property)
@pytest.mark.parametrize("algorithm, opts", CONFIGS, ids=CONFIG_IDS)
@settings(max_examples=50, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=labelled, drop_empty=st.booleans(), unseen=st.sampled_from(["sink", "self"]))
def test_learned_dfa_is_consistent_complete_minimal(algorithm, opts, data, drop_empty, unseen):
    ts = traceset(data, drop_empty)
    dfa = learn_dfa(ts, algorithm, unseen=unseen, **opts)
    chex.assert_shape(dfa.transitions, (dfa.n_states, 4))
    chex.assert_type([dfa.transitions, dfa.accepting], [np.int32, bool])
    assert consistent(dfa, ts)
    assert minimize(dfa).n_states == dfa.n_states
    if drop_empty:
        np.testing.assert_array_equal(dfa.transitions[:, 0], np.arange(dfa.n_states))


def test_unseen_symbols_sink_or_self():
    ts = TraceSet(AB, [[1, 2], [1, 2, 1, 2]], [[1], [2], [1, 2, 1]])  # symbols 0, 3 unseen
    sink = learn_dfa(ts, "rpni", unseen="sink")
    loop = learn_dfa(ts, "rpni", unseen="self")
    t_sink, t_loop = np.asarray(sink.transitions), np.asarray(loop.transitions)
    for s in (0, 3):
        assert is_sink(sink)[t_sink[:, s]].all()
        np.testing.assert_array_equal(t_loop[:, s], np.arange(loop.n_states))


# ------------------------------------------------------------------ exact identification
def complete_sample(target: DFA, max_len: int) -> TraceSet:
    words = [w for n in range(max_len + 1) for w in itertools.product(range(4), repeat=n)]
    acc = accepts_symbols(target, words)
    pos = [w for w, y in zip(words, acc, strict=True) if y]
    neg = [w for w, y in zip(words, acc, strict=True) if not y]
    return TraceSet(target.fluents, pos, neg)


@pytest.mark.parametrize("algorithm", ["rpni", "edsm", "sat"])
@pytest.mark.parametrize("seed", [0, 1])
def test_exact_identification_from_complete_sample(algorithm, seed):
    target = minimize(random_dfa(np.random.default_rng(seed), 3, AB))
    ts = complete_sample(target, 4)
    dfa = learn_dfa(ts, algorithm)
    same, cex = equivalent(dfa, target)
    assert same, cex
    assert dfa.n_states == target.n_states


def test_sat_finds_target_from_random_traces():
    target = minimize(random_dfa(np.random.default_rng(0), 4, AB))
    ts = sample_traces(target, 200, 10, seed=1)
    dfa, info = learn_dfa(ts, "sat", return_info=True)
    assert equivalent(dfa, target)[0]
    assert info["sat_states"] == target.n_states
    assert info["clique_size"] <= info["sat_states"]


def brute_force_min_states(words, labels, m: int, max_n: int) -> int | None:
    """Fewest states of a complete DFA over m symbols consistent with the data (None if
    more than max_n)."""
    for n in range(1, max_n + 1):
        for flat in itertools.product(range(n), repeat=n * m):
            table = np.array(flat).reshape(n, m)
            finals = []
            for w in words:
                q = 0
                for a in w:
                    q = table[q, a]
                finals.append(q)
            finals = np.array(finals)
            need_acc = set(finals[labels].tolist())
            need_rej = set(finals[~labels].tolist())
            if not need_acc & need_rej:
                return n
    return None


@settings(max_examples=25, deadline=None)
@given(
    st.dictionaries(
        keys=st.lists(st.integers(0, 1), max_size=5).map(tuple), values=st.booleans(),
        min_size=1, max_size=10,
    ),
    st.booleans(),
)
def test_sat_minimum_matches_brute_force(data, clique):
    words = list(data)
    labels = np.array([data[w] for w in words])
    _, _, info = sat_identify(build_apta(words, labels, 2), clique=clique)
    brute = brute_force_min_states(words, labels, 2, 3)
    if brute is None:
        assert info["sat_states"] > 3
    else:
        assert info["sat_states"] == brute


# ------------------------------------------------------------------ L*
@pytest.mark.parametrize("seed", range(4))
def test_lstar_perfect_teacher_returns_minimal_target(seed):
    target = random_dfa(np.random.default_rng(seed), 6, AB)
    ts = sample_traces(target, 30, 6, seed=seed)
    dfa, info = learn_dfa(ts, "lstar", oracle=target, return_info=True)
    assert equivalent(dfa, target)[0]
    assert dfa.n_states == minimize(target).n_states
    assert info["membership_unique"] <= info["membership_total"]
    assert info["equivalence_queries"] >= 1 and info["converged"]


def test_lstar_teacher_in_other_fluent_order():
    target = random_dfa(np.random.default_rng(7), 5, AB)
    flipped = DFA.create(np.asarray(target.transitions)[:, [0, 2, 1, 3]], target.accepting, 0,
                         ("b", "a"))
    ts = sample_traces(target, 20, 5, seed=0)
    dfa = learn_dfa(ts, "lstar", oracle=flipped)
    assert equivalent(dfa, target)[0]


def test_run_lstar_direct_and_counts():
    target = minimize(random_dfa(np.random.default_rng(3), 5, AB))
    table, acc = np.asarray(target.transitions), np.asarray(target.accepting)

    def member(w):
        q = 0
        for a in w:
            q = table[q, a]
        return bool(acc[q])

    words = [w for n in range(7) for w in itertools.product(range(4), repeat=n)]
    eq = DatasetEquivalence(words, [member(w) for w in words])
    res = run_lstar(4, member, eq)
    hyp = DFA.create(res.transitions, res.accepting, 0, AB)
    assert equivalent(hyp, target)[0]
    assert res.stats["equivalence_queries"] == eq.queries
    assert len(res.access) == hyp.n_states
    with pytest.raises(RuntimeError, match="max_states"):
        run_lstar(4, member, eq, max_states=1)


def test_dataset_equivalence_shortest_lexicographic_counterexample():
    words = [(3, 1), (0, 2), (1,), (2,)]
    eq = DatasetEquivalence(words, [True, True, True, True])
    rejecting = np.zeros((1, 4), np.int32), np.array([False])
    assert eq(*rejecting) == (1,)
    accepting = np.zeros((1, 4), np.int32), np.array([True])
    assert eq(*accepting) is None


def test_dataset_oracles():
    words, labels = [(1,), (2,), (1, 2)], [True, False, True]
    op = dataset_membership(words, labels, "open")
    cl = dataset_membership(words, labels, "closed")
    assert op((1,)) and not op((2,)) and op((3, 3))
    assert cl((1,)) and not cl((2,)) and not cl((3, 3))
    model = (np.array([[0, 0, 0, 1], [1, 1, 1, 1]]), np.array([False, True]))
    hy = dataset_membership(words, labels, "hybrid", model)
    assert hy((1,)) and not hy((2,)) and hy((3, 0)) and not hy((0, 0))
    with pytest.raises(ValueError, match="passive model"):
        dataset_membership(words, labels, "hybrid")
    with pytest.raises(ValueError, match="unknown oracle"):
        dataset_membership(words, labels, "magic")


def test_open_oracle_lstar_overfits_and_sat_does_not():
    """The paper's failure mode, as measured while planning: open-oracle L* blows up."""
    target = minimize(random_dfa(np.random.default_rng(0), 4, AB))
    train, test = sample_traces(target, 400, 10, seed=1).split(0.5, seed=0)
    lstar = learn_dfa(train, "lstar", oracle="open")
    sat = learn_dfa(train, "sat")
    assert lstar.n_states > 5 * target.n_states
    assert dfa_report(sat, target, test)["accuracy"] == 1.0
    assert dfa_report(lstar, target, test)["accuracy"] < 0.9


# ------------------------------------------------------------------ AALpy cross-check
def _aalpy_lstar(m: int, member, equivalence_fn):
    from aalpy.base import SUL, Oracle
    from aalpy.learning_algs import run_Lstar

    class DataSUL(SUL):
        def __init__(self):
            super().__init__()
            self.prefix = ()

        def pre(self):
            self.prefix = ()

        def post(self):
            pass

        def step(self, letter):
            if letter is not None:
                self.prefix += (letter,)
            return member(self.prefix)

    class DataOracle(Oracle):
        def find_cex(self, hypothesis):
            table, acc = aalpy_table(hypothesis, m)
            cex = equivalence_fn(table, acc)
            return None if cex is None else tuple(cex)

    sul = DataSUL()
    model = run_Lstar(list(range(m)), sul, DataOracle(list(range(m)), sul), "dfa", print_level=0)
    return aalpy_table(model, m)


def aalpy_table(model, m: int):
    states = [model.initial_state] + [s for s in model.states if s is not model.initial_state]
    index = {id(s): i for i, s in enumerate(states)}
    table = np.array([[index[id(s.transitions[a])] for a in range(m)] for s in states], np.int32)
    acc = np.array([s.is_accepting for s in states])
    return table, acc


@pytest.mark.parametrize("oracle", ["open", "closed"])
def test_lstar_agrees_with_aalpy(oracle):
    target = minimize(random_dfa(np.random.default_rng(2), 4, AB))
    ts = sample_traces(target, 60, 6, seed=3)
    ours = learn_dfa(ts, "lstar", oracle=oracle)
    words, labels = ts.words_and_labels()
    member = dataset_membership(words, labels, oracle)
    t, a = _aalpy_lstar(4, member, DatasetEquivalence(words, labels))
    theirs = minimize(DFA.create(t, a, 0, AB))
    assert consistent(ours, ts) and consistent(theirs, ts)
    # on the same (now exact) membership function, both L*s learn the same minimal DFA
    learned_t, learned_a = np.asarray(ours.transitions), np.asarray(ours.accepting)

    def exact_member(w):
        q = 0
        for s in w:
            q = learned_t[q, s]
        return bool(learned_a[q])

    def exact_eq(table, acc):
        same, cex = equivalent(DFA.create(table, acc, 0, AB), ours)
        return None if same else tuple(sum(1 << AB.index(f) for f in v) for v in cex)

    t2, a2 = _aalpy_lstar(4, exact_member, exact_eq)
    res = run_lstar(4, exact_member, exact_eq)
    ours2 = minimize(DFA.create(res.transitions, res.accepting, 0, AB))
    theirs2 = minimize(DFA.create(t2, a2, 0, AB))
    assert equivalent(ours2, theirs2)[0] and equivalent(ours2, ours)[0]
    assert ours2.n_states == theirs2.n_states == ours.n_states


# ------------------------------------------------------------------ Sapientino-like prefixes
def test_prefix_labelling_distinguishes_green_alone():
    fl = ("red", "green", "blue")
    t = np.full((5, 8), 4)
    for q, nxt in ((0, 1), (1, 2), (2, 4)):
        t[q, 0] = q
        t[q, nxt] = q + 1
    t[3, :] = 3
    target = DFA.create(t, [False, False, False, True, False], 0, fl)
    eps = [
        [{"red"}, {"green"}, {"blue"}],
        [{"green"}, {"red"}, {"blue"}],
        [{"red"}, {"blue"}, {"green"}],
        [{"red"}, set(), {"green"}, {"blue"}, {"red"}],
    ]
    whole = TraceSet.from_episodes(eps, target, fl, drop_empty=True)
    pre = TraceSet.from_episodes(eps, target, fl, prefixes=True, drop_empty=True)
    assert (2,) not in whole.labels()
    assert pre.labels()[(2,)] is False and pre.labels()[(1, 2, 4)] is True
    for alg in ("rpni", "edsm", "sat", "lstar"):
        dfa = learn_dfa(pre, alg)
        assert not dfa.accepts([{"green"}])
        assert dfa.accepts([{"red"}, {"green"}, {"blue"}])
        assert dfa.accepts([{"red"}, set(), {"green"}, set(), {"blue"}])  # empty steps ignored


# ------------------------------------------------------------------ errors, determinism, report
@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"algorithm": "gold"}, "unknown algorithm 'gold'"),
        ({"algorithm": "lstar", "oracle": "magic"}, "unknown oracle 'magic'"),
        ({"algorithm": "lstar", "passive": "x"}, "unknown passive learner"),
        ({"unseen": "wrap"}, "unknown unseen 'wrap'"),
        ({"algorithm": "rpni", "solver": "g4"}, "unknown options"),
        ({"algorithm": "sat", "solver": "nosuch"}, "unknown SAT solver"),
    ],
)
def test_learn_dfa_value_errors(kwargs, match):
    ts = TraceSet(AB, [[1]], [[2]])
    with pytest.raises(ValueError, match=match):
        learn_dfa(ts, **kwargs)


def test_teacher_disagreeing_with_labels_raises():
    target = minimize(random_dfa(np.random.default_rng(0), 4, AB))
    ts = sample_traces(target, 30, 5, seed=0)
    wrong = TraceSet(AB, ts.negative[:1], ts.positive)
    with pytest.raises(ValueError, match="teacher labels trace"):
        learn_dfa(wrong, "lstar", oracle=target)
    with pytest.raises(ValueError, match="TraceSet"):
        learn_dfa([[1]], "rpni")


def test_sat_max_states():
    target = minimize(random_dfa(np.random.default_rng(0), 4, AB))
    ts = sample_traces(target, 200, 10, seed=1)
    with pytest.raises(RuntimeError, match="at most 2 states"):
        learn_dfa(ts, "sat", max_states=2)


@pytest.mark.parametrize("algorithm, opts", CONFIGS, ids=CONFIG_IDS)
def test_determinism(algorithm, opts):
    target = minimize(random_dfa(np.random.default_rng(5), 4, AB))
    ts = sample_traces(target, 80, 7, seed=9)
    a = learn_dfa(ts, algorithm, **opts)
    b = learn_dfa(sample_traces(target, 80, 7, seed=9), algorithm, **opts)
    np.testing.assert_array_equal(a.transitions, b.transitions)
    np.testing.assert_array_equal(a.accepting, b.accepting)


def test_empty_and_trivial_data():
    assert learn_dfa(TraceSet(AB, [], []), "rpni").n_states == 1
    d = learn_dfa(TraceSet(AB, [[]], []), "lstar")
    assert d.accepts([]) and not d.accepts([1])  # unseen symbols go to the sink
    d = learn_dfa(TraceSet(AB, [[]], [], drop_empty=True), "sat", unseen="self")
    assert d.n_states == 1 and d.accepts([1, 0, 3])


def test_dfa_report():
    target = minimize(random_dfa(np.random.default_rng(0), 4, AB))
    train, test = sample_traces(target, 300, 8, seed=2).split(0.5, seed=1)
    sat, info = learn_dfa(train, "sat", return_info=True)
    rep = dfa_report(sat, target, test, info)
    json.dumps(rep)
    assert rep["equivalent"] and rep["counterexample"] is None
    assert rep["accuracy"] == rep["bcr"] == 1.0
    assert rep["false_accept_rate"] == rep["false_reject_rate"] == 0.0
    assert rep["states_learned"] == rep["states_true"] == target.n_states
    assert rep["algorithm"] == "sat" and rep["sat_states"] == target.n_states
    always = DFA.create(np.zeros((1, 4), int), [True], 0, AB)
    rep = dfa_report(always, target, test)
    words, labels = test.words_and_labels()
    assert not rep["equivalent"]
    cex = rep["counterexample"]
    assert isinstance(cex, list) and all(isinstance(s, list) for s in cex)
    assert always.accepts(cex) != target.accepts(cex)
    assert rep["accuracy"] == pytest.approx(labels.mean())
    assert rep["sensitivity"] == 1.0 and rep["specificity"] == 0.0 and rep["bcr"] == 0.0
    assert rep["false_accept_rate"] == 1.0
    only_pos = TraceSet(AB, test.positive, [])
    assert dfa_report(always, target, only_pos)["bcr"] is None


@pytest.mark.parametrize("use_jit", [False, True])
def test_learned_dfa_runs_on_device(use_jit):
    target = minimize(random_dfa(np.random.default_rng(4), 4, AB))
    ts = sample_traces(target, 100, 6, seed=0, min_length=6)
    dfa = learn_dfa(ts, "rpni").jax()
    words, labels = ts.words_and_labels()
    syms = jax.numpy.asarray(np.array(words, dtype=np.int32))

    def accept(d, s):
        return jax.vmap(lambda w: d.is_accepting(d.run(w)))(s)

    fn = jax.jit(accept) if use_jit else accept
    out = fn(dfa, syms)
    chex.assert_shape(out, (len(words),))
    np.testing.assert_array_equal(np.asarray(out), labels)


def test_apta_is_shortlex_numbered():
    words = [(2, 1), (0,), (1, 3, 0), (2,), ()]
    apta = build_apta(words, [True, False, True, False, True], 4)
    prefixes = sorted({w[:t] for w in words for t in range(len(w) + 1)},
                      key=lambda w: (len(w), w))
    assert apta.n_nodes == len(prefixes)
    for i, w in enumerate(prefixes):  # walking each prefix ends at its shortlex rank
        v = 0
        for a in w:
            v = int(apta.delta[v, a])
        assert v == i
        if w:
            assert apta.parent[i] == prefixes.index(w[:-1]) and apta.parent_sym[i] == w[-1]
    assert apta.label[prefixes.index((0,))] == 0 and apta.label[0] == 1
    with pytest.raises(ValueError, match="both positive and negative"):
        build_apta([(1,), (1,)], [True, False], 4)
    with pytest.raises(ValueError, match="symbol 4 out of range"):
        build_apta([(4,)], [True], 4)


# ------------------------------------------------------------------ RPNI: the standard order
def og_rpni_reference(delta: np.ndarray, label: np.ndarray,
                      sinks: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Oncina & Garcia's RPNI written on a partition of the APTA nodes, independently of
    passive.py: union-find blocks named by their smallest node (shortlex-first word), nodes
    visited in shortlex order, a node that is the smallest of its block merged into the first
    red block (in order) that gives a consistent deterministic quotient, else made red. Each
    trial runs on a copy of the partition. With ``sinks``, a node from whose block no
    positive label is reachable in the quotient (without passing a red block but the sink's)
    goes to an extra rejecting node that loops on every symbol, its block listed last."""
    n, m = delta.shape
    kids = [{a: int(c) for a, c in enumerate(delta[v]) if c >= 0} for v in range(n)]

    def dead(par, kd, lb, reds, v):
        todo, seen = [find(par, v)], set()
        while todo:
            x = todo.pop()
            if x in seen or x == find(par, n):
                continue
            if lb[x] == 1 or (x in reds and x != find(par, v)):
                return False
            seen.add(x)
            todo += [find(par, c) for c in kd[x].values()]
        return True

    kids.append({a: n for a in range(m)})  # the sink, node n
    label = np.append(label, 0)

    def find(par, v):
        while par[v] != v:
            v = par[v]
        return v

    def merge(par, kd, lb, x, y):
        work = [(x, y)]
        while work:
            x, y = (find(par, v) for v in work.pop())
            if x == y:
                continue
            x, y = min(x, y), max(x, y)
            if lb[x] >= 0 and lb[y] >= 0 and lb[x] != lb[y]:
                return False
            lb[x] = lb[y] if lb[x] < 0 else lb[x]
            par[y] = x
            for a, c in kd[y].items():
                if a in kd[x]:
                    work.append((kd[x][a], c))
                else:
                    kd[x][a] = c
        return True

    state = (list(range(n + 1)), kids, [int(v) for v in label])
    red = [0]
    used_sink = False
    for i in range(1, n):
        if find(state[0], i) != i:
            continue
        if sinks and dead(*state, {find(state[0], r) for r in red}, i):
            assert merge(*state, n, i)
            used_sink = True
            continue
        for r in red:
            trial = (list(state[0]), [dict(k) for k in state[1]], list(state[2]))
            if merge(*trial, r, i):
                state = trial
                break
        else:
            red.append(i)
    par, kd, lb = state
    if used_sink:
        red.append(find(par, n))
    index = {r: j for j, r in enumerate(red)}
    table = np.full((len(red), m), -1, dtype=np.int32)
    for j, r in enumerate(red):
        for a, c in kd[r].items():
            table[j, a] = index[find(par, c)]
    return table, np.array([lb[r] == 1 for r in red])


@settings(max_examples=150, deadline=None)
@given(
    st.dictionaries(
        keys=st.lists(st.integers(0, 2), max_size=7).map(tuple), values=st.booleans(),
        max_size=40,
    )
)
def test_rpni_equals_oncina_garcia_reference(data):
    words = list(data)
    apta = build_apta(words, [data[w] for w in words], 3)
    for sinks in (False, True):
        table, acc, info = rpni(apta, sinks=sinks)
        ref_t, ref_a = og_rpni_reference(apta.delta, apta.label, sinks)
        np.testing.assert_array_equal(table, ref_t)
        np.testing.assert_array_equal(acc, ref_a)
        assert info["apta_nodes"] == apta.n_nodes


def test_rpni_sinks_fail_a_prefix_no_trace_continues_to_acceptance():
    """The MinAtar case: "right first" (2) is only ever followed by "left" (1) and rejected;
    plain RPNI folds it into the initial state, so "right, left, right" is accepted; with
    ``sinks`` it goes to a rejecting sink, as the task has it."""
    ts = TraceSet(AB, [[1, 2]], [[], [1], [2], [2, 1]])
    plain, sunk = learn_dfa(ts, "rpni"), learn_dfa(ts, "rpni", sinks=True)
    assert plain.accepts([2, 1, 2]) and not sunk.accepts([2, 1, 2])
    assert consistent(plain, ts) and consistent(sunk, ts)
    assert is_sink(sunk)[int(sunk.transitions[0, 2])]
    with pytest.raises(ValueError, match="sinks must be a bool"):
        learn_dfa(ts, "rpni", sinks="yes")


ABC = ("c0", "c1", "c2")


def test_sinks_fail_a_column_out_of_order_for_every_passive_learner():
    """Breakout's data (each column emptied at most once; success only for c0, c1, c2 in
    order): the smallest DFAs send "c1 first" back to the start, which only a word with c1
    twice tells apart; with ``sinks`` every passive learner sends it to failure, exact or
    with conflicting labels, and the DFA is the task's up to its first acceptance."""
    from rbil_jax.automata.dfa import stop_at_accept
    from rbil_jax.automata.logic import compile_ldlf
    from rbil_jax.envs.breakout import left_to_right_formula

    c0, c1, c2 = ({"c0"}, {"c1"}, {"c2"})
    words = [list(w[:k]) for w in itertools.permutations([c0, c1, c2]) for k in range(4)]
    pos = [w for w in words if w == [c0, c1, c2]]
    neg = [w for w in words if w != [c0, c1, c2]]
    true = compile_ldlf(left_to_right_formula(3), ABC)
    exact = TraceSet(ABC, pos, neg, drop_empty=True)
    noisy = TraceSet(ABC, pos * 40 + [[c1]], neg * 40 + [[c0, c1, c2]], drop_empty=True,
                     conflicts="keep")
    twice = [c1, c0, c1, c2]
    for ts, learners in ((exact, ["rpni", "edsm", "sat"]), (noisy, ["maxsat", "edsm_noisy"])):
        for alg in learners:
            plain, sunk = learn_dfa(ts, alg), learn_dfa(ts, alg, sinks=True)
            assert not sunk.accepts(twice), alg
            assert equivalent(stop_at_accept(sunk), stop_at_accept(true))[0], alg
            if alg in ("rpni", "sat", "maxsat"):
                assert plain.accepts(twice), alg  # the loophole the option closes
    for alg in ("sat", "maxsat", "edsm", "edsm_noisy"):
        with pytest.raises(ValueError, match="sinks must be a bool"):
            learn_dfa(exact, alg, sinks=1)
    with pytest.raises(ValueError, match="unknown options"):
        learn_dfa(exact, "lstar", sinks=True)


@pytest.mark.parametrize("seed", range(3))
def test_rpni_equals_reference_on_random_targets(seed):
    target = minimize(random_dfa(np.random.default_rng(seed), 6, AB))
    ts = sample_traces(target, 200, 10, seed=seed)
    words, labels = ts.words_and_labels()
    apta = build_apta(words, labels, 4)
    table, acc, _ = rpni(apta)
    ref_t, ref_a = og_rpni_reference(apta.delta, apta.label)
    np.testing.assert_array_equal(table, ref_t)
    np.testing.assert_array_equal(acc, ref_a)


def test_fold_order_does_not_change_the_result():
    """Blocks are named by their smallest APTA node, so folding breadth-first (as AALpy
    does) instead of depth-first gives the same hypothesis (it did not before: the stored
    node named the block)."""
    import collections
    import inspect

    from rbil_jax.automata import passive

    src = inspect.getsource(passive)
    dfs = "stack = [(r, b)]\n        pop, push = stack.pop, stack.append"
    assert dfs in src
    ns: dict = {"collections": collections}
    exec(compile(src.replace(dfs, "stack = collections.deque([(r, b)])\n        "
                             "pop, push = stack.popleft, stack.append"), "bfs", "exec"), ns)
    rng = np.random.default_rng(0)
    for _ in range(30):
        words = {tuple(rng.integers(0, 3, rng.integers(0, 8)).tolist()) for _ in range(60)}
        words = sorted(words)
        labels = rng.random(len(words)) < 0.5
        apta = build_apta(words, labels, 3)
        for name, fn in (("rpni", rpni), ("edsm", edsm)):
            a, b = fn(apta), ns[name](apta)
            np.testing.assert_array_equal(a[0], b[0])
            np.testing.assert_array_equal(a[1], b[1])


def _aalpy_rpni_states(ts: TraceSet) -> DFA:
    from aalpy.learning_algs import run_RPNI

    alphabet = ts.alphabet()
    index = {s: i for i, s in enumerate(alphabet)}
    words, labels = ts.words_and_labels()
    data = [(tuple(index[s] for s in w), bool(y)) for w, y in zip(words, labels, strict=True)]
    model = run_RPNI(data, "dfa", algorithm="gsm", print_info=False)
    states = [model.initial_state] + [q for q in model.states if q is not model.initial_state]
    pos = {id(q): i for i, q in enumerate(states)}
    sink = len(states)
    full = np.full((sink + 1, 1 << len(ts.fluents)), sink)
    for i, q in enumerate(states):
        for a, nxt in q.transitions.items():
            full[i, alphabet[a]] = pos[id(nxt)]
    acc = [q.is_accepting for q in states] + [False]
    return minimize(DFA.create(full, acc, 0, ts.fluents))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_rpni_state_counts_equal_aalpy_on_characteristic_samples(seed):
    """On a sample that contains a characteristic set, RPNI identifies the target whatever
    the merge order: ours and AALpy's give the same minimal DFA. On sparse random samples the
    counts may differ for a documented reason (docs/learning.md): AALpy's GSM RPNI orders
    blue states by word length only (ties by red order and symbol insertion order) and names
    a merged block by the node its breadth-first fold reached first; ours follows Oncina &
    Garcia (test_rpni_equals_oncina_garcia_reference)."""
    target = minimize(random_dfa(np.random.default_rng(seed), 3, AB))
    ts = complete_sample(target, 4)
    ours = learn_dfa(ts, "rpni")
    theirs = _aalpy_rpni_states(ts)
    assert ours.n_states == theirs.n_states == target.n_states
    np.testing.assert_array_equal(ours.transitions, theirs.transitions)
    np.testing.assert_array_equal(ours.accepting, theirs.accepting)


def test_rpni_and_aalpy_both_consistent_on_random_data():
    target = minimize(random_dfa(np.random.default_rng(0), 6, AB))
    ts = sample_traces(target, 200, 10, seed=0)
    ours, theirs = learn_dfa(ts, "rpni"), _aalpy_rpni_states(ts)
    assert consistent(ours, ts) and consistent(theirs, ts)


# ------------------------------------------------------------------ hybrid oracle options
def test_hybrid_passes_sat_options_to_the_model():
    target = minimize(random_dfa(np.random.default_rng(0), 4, AB))
    ts = sample_traces(target, 200, 10, seed=1)
    dfa, info = learn_dfa(ts, "lstar", oracle="hybrid", passive="sat", solver="glucose4",
                          max_states=target.n_states, return_info=True)
    assert info["passive_sat_states"] == target.n_states and equivalent(dfa, target)[0]
    _, info2 = learn_dfa(ts, "lstar", oracle="hybrid", passive="sat", clique=False,
                         return_info=True)
    assert info2["passive_clique_size"] == 0
    with pytest.raises(RuntimeError, match="at most 2 states"):
        learn_dfa(ts, "lstar", oracle="hybrid", passive="sat", max_states=2)
    with pytest.raises(ValueError, match="unknown SAT solver 'nope'"):
        learn_dfa(ts, "lstar", oracle="hybrid", passive="sat", solver="nope")
    for kw in ({"oracle": "open"}, {"oracle": "hybrid", "passive": "rpni"}):
        with pytest.raises(ValueError, match=r"options \['solver'\] are for the SAT model"):
            learn_dfa(ts, "lstar", solver="glucose4", **kw)

"""Learning a bolt's DFA from labelled traces, and judging it against the true DFA.

``learn_dfa(traces, algorithm)`` runs one of

* ``"lstar"``: Angluin's L* against a teacher simulated from the traces (:mod:`.lstar`); the
  paper's method with ``oracle="open"``;
* ``"rpni"``, ``"edsm"``, ``"sat"``: passive learners on the prefix tree (:mod:`.passive`);
* ``"maxsat"`` (:mod:`.maxsat`) and ``"edsm_noisy"`` (:mod:`.noisy`): the noise-tolerant
  learners, for trace sets whose labels may be wrong (``TraceSet(..., conflicts="keep")``):
  they overrule some traces, listed in ``info["overruled"]``,

on the *local* alphabet (the symbols that occur in the data; with ``drop_empty`` symbol 0 is
never in it) and returns a complete, minimal :class:`~rbil_jax.automata.dfa.DFA` over all
``2**k`` symbols that classifies every trace as labelled. Symbols outside the local alphabet
(and transitions the learner left undefined) go to a rejecting sink (``unseen="sink"``) or
loop on the state (``unseen="self"``); with ``drop_empty`` symbol 0 always self-loops.

The choice tuples :data:`ALGORITHMS`, :data:`ORACLES`, :data:`PASSIVE` are defined here only.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

from rbil_jax.automata.dfa import (
    DFA,
    accepts_padded,
    accepts_symbols,
    encode_trace,
    equivalent,
    minimize,
    pad_symbols,
)
from rbil_jax.automata.lstar import (
    CachedMembership,
    DatasetEquivalence,
    dataset_membership,
    run_lstar,
)
from rbil_jax.automata.passive import (
    build_apta,
    build_apta_counts,
    build_apta_padded,
    edsm,
    rpni,
    sat_identify,
    sink_ties,
)
from rbil_jax.automata.traces import TraceSet, _names, random_walks

#: the learners of :func:`learn_dfa`
ALGORITHMS = ("edsm", "edsm_noisy", "lstar", "maxsat", "rpni", "sat")
#: L*'s membership oracles built from the traces
ORACLES = ("closed", "hybrid", "open", "vote")
#: the passive models behind ``oracle="hybrid"``
PASSIVE = ("edsm", "rpni", "sat")
#: the learners that accept conflicting labels and overrule some traces
NOISY = ("edsm_noisy", "maxsat")
UNSEEN = ("self", "sink")
_OPTIONS = {
    "rpni": {"sinks"},
    "edsm": {"sinks"},
    "sat": {"solver", "max_states", "clique", "sinks"},
    "lstar": {"max_rounds", "max_states", "solver", "clique", "noise", "alpha"},
    "maxsat": {"noise", "max_states", "time_limit", "solver", "clique", "random_walks", "seed",
               "sinks"},
    "edsm_noisy": {"tolerance", "alpha", "sinks"},
}
_LSTAR_OWN = ("max_rounds", "max_states")  # L*'s; the rest go to the hybrid's SAT model
_VOTE_OPTIONS = ("noise", "alpha")  # the vote oracle's (TraceSet.voted)
_SAT_OPTIONS = ("solver", "max_states", "clique")


def _check_choice(name: str, value: Any, valid: tuple[str, ...]) -> None:
    if not isinstance(value, str) or value not in valid:
        raise ValueError(f"unknown {name} {value!r}; valid: {list(valid)}")


def _run_passive(
    name: str, words: list, labels: np.ndarray, m: int, options: dict[str, Any]
) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
    return _passive_on(name, build_apta(words, labels, m), options)


def _passive_on(
    name: str, apta: Any, options: dict[str, Any]
) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
    if name == "rpni":
        return rpni(apta, **options)
    own = {k: v for k, v in options.items() if k != "sinks"}
    table, acc, info = edsm(apta) if name == "edsm" else sat_identify(apta, **own)
    return _with_sinks(apta, table, acc, info, options.get("sinks", False))


def _with_sinks(apta: Any, table: np.ndarray, acc: np.ndarray, info: dict[str, Any],
                sinks: bool) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
    """The learner's ``(table, acc, info)``, with ``sinks`` after
    :func:`~rbil_jax.automata.passive.sink_ties` (``info["sinks_redirected"]``; a ``cost``
    in ``info`` becomes the new one)."""
    if not sinks:
        return table, acc, info
    res = sink_ties(apta, table, acc)
    info = {**info, "sinks_redirected": len(res.redirected), "sinks_untaken": res.untaken}
    if "cost" in info:
        info["cost"] = res.cost
    return res.table, res.accepting, info


def _complete_local(table: np.ndarray, acc: np.ndarray, unseen: str) -> tuple[np.ndarray, Any]:
    """Fill the ``-1`` entries of a local table (sink state appended, or self-loops)."""
    n, m = table.shape
    if unseen == "self":
        rows = np.arange(n)[:, None].repeat(m, 1)
        return np.where(table < 0, rows, table), acc
    t = np.vstack([np.where(table < 0, n, table), np.full((1, m), n)])
    return t, np.append(acc, False)


def _expand(
    table: np.ndarray,
    acc: np.ndarray,
    alphabet: list[int],
    fluents: tuple[str, ...],
    unseen: str,
    drop_empty: bool,
) -> DFA:
    """A complete DFA over ``2**k`` symbols from a partial local table (initial state 0)."""
    n = table.shape[0]
    full_m = 1 << len(fluents)
    sink = n
    own = np.arange(n + 1)
    default = np.full(n + 1, sink) if unseen == "sink" else own
    out = np.repeat(default[:, None], full_m, axis=1)
    if len(alphabet):
        out[:n, alphabet] = np.where(table < 0, default[:n, None], table)
    out[sink, :] = sink
    if drop_empty:
        out[:, 0] = own
    return minimize(DFA.create(out, np.append(acc, False), 0, fluents))


def _seen_symbols(syms: np.ndarray, lengths: np.ndarray, k_sym: int) -> list[int]:
    """The sorted symbols that occur in padded words (the local alphabet)."""
    valid = np.arange(syms.shape[1])[None, :] < lengths[:, None]
    return np.flatnonzero(np.bincount(syms[valid], minlength=k_sym)).tolist()


def _local_index(alphabet: list[int], k_sym: int) -> np.ndarray:
    """``int64[2**k]``: each symbol's index in the local alphabet (-1 outside it)."""
    lut = np.full(k_sym, -1, dtype=np.int64)
    lut[alphabet] = np.arange(len(alphabet))
    return lut


def learn_dfa(
    traces: TraceSet,
    algorithm: str = "rpni",
    oracle: str | DFA | Callable[[tuple[int, ...]], bool] = "open",
    passive: str = "rpni",
    unseen: str = "sink",
    return_info: bool = False,
    **options: Any,
) -> DFA | tuple[DFA, dict[str, Any]]:
    """Learn a DFA consistent with labelled traces.

    Args:
      traces: the labelled traces.
      algorithm: ``"rpni" | "edsm" | "sat" | "lstar"`` (exact fits) or ``"maxsat" |
        "edsm_noisy"`` (noise-tolerant; see :func:`_learn_noisy` for their options).
      oracle: for ``"lstar"``: ``"open"`` (the paper's), ``"closed"`` (the original code's),
        ``"hybrid"`` (trace labels, else a ``passive`` model), ``"vote"`` (noise-tolerant:
        ``"closed"`` on each distinct trace's voted label, :meth:`TraceSet.voted`; it takes
        conflicting labels and lists the traces it overrules), or a perfect teacher: a
        :class:`DFA` over the same fluents (membership by the DFA, equivalence on the traces
        and then exact) or a callable on ``tuple[int, ...]`` symbol words (membership only).
      passive: the passive learner behind ``oracle="hybrid"``: ``"rpni" | "edsm" | "sat"``.
      unseen: ``"sink"`` or ``"self"``: where symbols absent from the data lead.
      return_info: also return a JSON-ready info dict (algorithm, time, states, queries...).
      **options: ``sinks`` (bool, default false) for every learner but L*: a prefix after
        which the traces are all negative goes to a rejecting sink (``rpni`` while merging,
        :func:`~rbil_jax.automata.passive.rpni`; the others after learning,
        :func:`~rbil_jax.automata.passive.sink_ties`, never overruling more traces);
        ``sat``: ``solver`` (pysat name, default ``"cadical153"``), ``max_states``,
        ``clique`` (bool); ``lstar``: ``max_rounds``, ``max_states``, and with
        ``oracle="hybrid", passive="sat"`` also ``solver`` and ``clique``, which go to the
        passive SAT model together with ``max_states`` (the model then has at most
        ``max_states`` states, or ``RuntimeError``), and with ``oracle="vote"`` the vote's
        ``noise`` (a flip-probability bound, default 0: the majority) and ``alpha`` (default
        0.01); ``maxsat``: ``noise`` (``None``: MDL, or
        a bound in ``[0, 1)``), ``max_states``, ``time_limit`` (seconds), ``solver`` (RC2's,
        default ``"g3"``), ``clique``, ``random_walks`` (int: learn from few negatives),
        ``seed`` (the walks' and the incumbent's local search); ``edsm_noisy``:
        ``tolerance`` (default 0.1), ``alpha`` (default 0.05).

    Returns:
      The minimal complete DFA over ``2**k`` symbols (initial state 0), or ``(dfa, info)``.
      For the noise-tolerant learners (and ``oracle="vote"``), ``info["overruled"]`` lists
      the traces the DFA overrules (``trace`` as fluent-name lists, the ``label`` it
      overrules, ``count``) and ``info["n_overruled"]`` counts them.

    Raises:
      ValueError: an unknown algorithm, oracle, passive learner, unseen policy or option (or
        a bad option value); a teacher DFA over other fluents or that disagrees with a trace's
        label; conflicting labels for an exact learner.
    """
    teacher = _check_learn_args(traces, algorithm, oracle, passive, unseen, options)
    if algorithm == "lstar" and oracle == "vote":
        return _learn_voted(traces, passive, unseen, return_info, options)
    if algorithm in NOISY:
        return _learn_noisy(traces, algorithm, unseen, return_info, options)
    dfa, info = _learn_exact(traces, algorithm, oracle, teacher, passive, unseen, options)
    return (dfa, info) if return_info else dfa


def _learn_exact(
    traces: TraceSet, algorithm: str, oracle: Any, teacher: Any, passive: str, unseen: str,
    options: dict[str, Any],
) -> tuple[DFA, dict[str, Any]]:
    """:func:`learn_dfa` for the exact learners (checked arguments): ``(dfa, info)``."""
    fl = traces.fluents
    t0 = time.perf_counter()
    k_sym = 1 << len(fl)
    # every trace once per occurrence (duplicates are harmless), padded: the passive learners
    # and the final consistency check work on this matrix
    all_words = traces.positive + traces.negative
    syms, lengths = pad_symbols(all_words)
    all_labels = np.zeros(len(all_words), dtype=bool)
    all_labels[: len(traces.positive)] = True
    if teacher is not None:
        alphabet = [s for s in range(k_sym) if not (traces.drop_empty and s == 0)]
    else:
        alphabet = _seen_symbols(syms, lengths, k_sym)
    m = len(alphabet)
    lut = _local_index(alphabet, k_sym)
    info: dict[str, Any] = {"algorithm": algorithm, "alphabet": alphabet, "unseen": unseen}

    if m == 0:  # only empty traces (or none)
        table = np.zeros((1, 0), dtype=np.int32)
        acc = np.array([bool(all_labels[0]) if len(all_words) else False])
    elif algorithm in PASSIVE:
        apta = build_apta_padded(lut[syms], lengths, all_labels, m)
        table, acc, extra = _passive_on(algorithm, apta, options)
        info.update(extra)
    else:
        words_sym, labels = traces.words_and_labels()
        lut_l = lut.tolist()
        words = [tuple(map(lut_l.__getitem__, w)) for w in words_sym]
        table, acc, extra = _lstar(
            traces, words, labels, alphabet, oracle, teacher, passive, unseen, options
        )
        info.update(extra)
    info["raw_states"] = int(table.shape[0])
    dfa = _expand(table, acc, alphabet, fl, unseen, traces.drop_empty)
    if not np.array_equal(accepts_padded(dfa, syms, lengths), all_labels):
        raise RuntimeError(f"{algorithm} returned a DFA inconsistent with the traces (a bug)")
    info["time_s"] = time.perf_counter() - t0
    info["states"] = dfa.n_states
    return dfa, info


def _learn_voted(
    traces: TraceSet, passive: str, unseen: str, return_info: bool, options: dict[str, Any]
) -> DFA | tuple[DFA, dict[str, Any]]:
    """L* with the vote oracle: the closed-world oracle on :meth:`TraceSet.voted`'s labels
    (``noise``, ``alpha``); ``info["overruled"]`` lists the traces whose labels the vote, and
    so the DFA, overrules."""
    t0 = time.perf_counter()
    voted = traces.voted(options.get("noise", 0.0), options.get("alpha", 0.01))
    own = {k: options[k] for k in _LSTAR_OWN if k in options}
    dfa, info = _learn_exact(voted, "lstar", "closed", None, passive, unseen, own)
    info["oracle"] = "vote"
    words, counts = traces.words_and_counts()
    pred = accepts_symbols(dfa, words) if words else np.zeros(0, bool)
    _overruled_info(info, traces, words, counts, pred, np.zeros(0, bool))
    info["time_s"] = time.perf_counter() - t0
    return (dfa, info) if return_info else dfa


def _check_learn_args(
    traces: Any, algorithm: str, oracle: Any, passive: str, unseen: str, options: dict
) -> DFA | Callable | None:
    """:func:`learn_dfa`'s arguments checked; returns the perfect teacher (``oracle`` when it
    is a DFA or a callable, else ``None``).

    Raises:
      ValueError: as :func:`learn_dfa` says.
    """
    if not isinstance(traces, TraceSet):
        raise ValueError(f"traces must be a TraceSet, got {type(traces).__name__}")
    _check_choice("unseen", unseen, UNSEEN)
    check_options(algorithm, oracle, passive, options)
    teacher = oracle if algorithm == "lstar" and not isinstance(oracle, str) else None
    if not tolerates_conflicts(algorithm, oracle) and traces.conflicting():
        w = traces.conflicting()[0]
        raise ValueError(
            f"trace {_names(w, traces.fluents)} is labelled both positive and negative "
            f"({len(traces.conflicting())} conflicting traces): {algorithm!r} fits the labels "
            f"exactly; use a noise-tolerant learner: {list(NOISY)} (or lstar, oracle 'vote')"
        )
    return teacher


def tolerates_conflicts(algorithm: str, oracle: Any = None) -> bool:
    """Whether :func:`learn_dfa` with ``algorithm`` (and ``oracle``) takes conflicting labels:
    the noise-tolerant learners (:data:`NOISY`) and L* with the vote oracle."""
    return algorithm in NOISY or (algorithm == "lstar" and oracle == "vote")


def noise_tolerant(algorithm: str, oracle: Any = None) -> tuple[str, Any]:
    """The noise-tolerant form of a learner, for traces with conflicting labels.

    A learner that already takes conflicts is itself; L* (any data oracle) becomes L* with the
    vote oracle (each distinct trace's voted label, then the closed world); an exact passive
    learner (``rpni``, ``edsm``, ``sat``) becomes ``"maxsat"``, the exact fit with soft labels
    (its size by minimum description length unless given a ``noise`` bound).

    Args:
      algorithm: one of :data:`ALGORITHMS`.
      oracle: L*'s oracle (ignored by the other learners).

    Returns:
      ``(algorithm, oracle)``: ``oracle`` is ``"vote"`` for L*, else the one given.

    Raises:
      ValueError: an unknown ``algorithm``.
    """
    _check_choice("algorithm", algorithm, ALGORITHMS)
    if tolerates_conflicts(algorithm, oracle):
        return algorithm, oracle
    if algorithm == "lstar":
        return "lstar", "vote"
    return "maxsat", oracle


def learner_takes(algorithm: str, oracle: Any = None, passive: str = "rpni") -> frozenset[str]:
    """The names of the ``**options`` :func:`learn_dfa` takes with ``algorithm`` (and for L*,
    ``oracle`` and ``passive``).

    Raises:
      ValueError: an unknown ``algorithm``.
    """
    _check_choice("algorithm", algorithm, ALGORITHMS)
    if algorithm != "lstar":
        return frozenset(_OPTIONS[algorithm])
    names = set(_LSTAR_OWN)
    if oracle == "vote":
        names |= set(_VOTE_OPTIONS)
    if oracle == "hybrid" and passive == "sat":
        names |= set(_SAT_OPTIONS)
    return frozenset(names)


def check_options(algorithm: str, oracle: Any, passive: str, options: dict[str, Any]) -> None:
    """Check :func:`learn_dfa`'s ``algorithm``, ``oracle``, ``passive`` and ``**options``
    (names, and the values of the noise-tolerant learners' and the vote oracle's options)
    without learning anything.

    Raises:
      ValueError: as :func:`learn_dfa` says.
    """
    from rbil_jax.automata.maxsat import _check_search_args
    from rbil_jax.automata.noisy import check_merge_args
    from rbil_jax.automata.traces import check_vote_args

    _check_choice("algorithm", algorithm, ALGORITHMS)
    _check_choice("passive learner", passive, PASSIVE)
    bad = set(options) - _OPTIONS[algorithm]
    if bad:
        raise ValueError(
            f"unknown options {sorted(bad)} for {algorithm!r}; valid: {sorted(_OPTIONS[algorithm])}"
        )
    if not isinstance(options.get("sinks", False), bool):
        raise ValueError(f"sinks must be a bool, got {options['sinks']!r}")
    if algorithm == "maxsat":
        _check_search_args(options.get("noise"), options.get("max_states"),
                           options.get("time_limit"), options.get("solver", "g3"))
    if algorithm == "edsm_noisy":
        check_merge_args(options.get("tolerance", 0.1), options.get("alpha", 0.05))
    if algorithm == "lstar":
        if not (isinstance(oracle, DFA) or callable(oracle)):
            _check_choice("oracle", oracle, ORACLES)
        if oracle == "vote":
            check_vote_args(options.get("noise", 0.0), options.get("alpha", 0.01))
        vote_only = sorted(set(options) & set(_VOTE_OPTIONS))
        if vote_only and oracle != "vote":
            raise ValueError(f"options {vote_only} are for oracle='vote', got oracle="
                             f"{oracle if isinstance(oracle, str) else type(oracle).__name__!r}")
        sat_only = sorted(set(options) - set(_LSTAR_OWN) - set(_VOTE_OPTIONS))
        if sat_only and not (oracle == "hybrid" and passive == "sat"):
            raise ValueError(
                f"options {sat_only} are for the SAT model of oracle='hybrid', passive='sat' "
                f"(got oracle={oracle if isinstance(oracle, str) else type(oracle).__name__!r}, "
                f"passive={passive!r}); L*'s own options: {list(_LSTAR_OWN)}"
            )


def _lstar(
    traces: TraceSet,
    words: list,
    labels: np.ndarray,
    alphabet: list[int],
    oracle: Any,
    teacher: Any,
    passive: str,
    unseen: str,
    options: dict[str, Any],
) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
    """L* on local-alphabet ``words``: with the traces as oracle (``oracle``, a passive model
    behind ``"hybrid"``) or a perfect ``teacher``; ``(table, accepting, info)``."""
    data_eq = DatasetEquivalence(words, labels)
    extra: dict[str, Any] = {}
    if teacher is None:
        extra["oracle"] = oracle
        model = None
        if oracle == "hybrid":
            model = _hybrid_model(words, labels, len(alphabet), passive, unseen, options, extra)
        member, equiv = dataset_membership(words, labels, oracle, model), data_eq
    else:
        member, equiv, extra["oracle"] = _teacher_oracles(teacher, traces, alphabet, data_eq)
        for w, y in zip(words, labels, strict=True):
            if member(w) != bool(y):
                trace = [sorted(v) for v in _valuations([alphabet[a] for a in w], traces.fluents)]
                raise ValueError(
                    f"the teacher labels trace {trace} {'negative' if y else 'positive'}, "
                    f"the traces say {'positive' if y else 'negative'}"
                )
    res = run_lstar(len(alphabet), CachedMembership(member), equiv,
                    **{k: options[k] for k in _LSTAR_OWN if k in options})
    extra.update(res.stats)
    return res.transitions, res.accepting, extra


def _hybrid_model(words: list, labels: np.ndarray, m: int, passive: str, unseen: str,
                  options: dict[str, Any], extra: dict[str, Any]) -> Any:
    """The passive model behind ``oracle="hybrid"`` (its figures added to ``extra``)."""
    extra["passive"] = passive
    popts = {k: options[k] for k in _SAT_OPTIONS if k in options} if passive == "sat" else {}
    pt, pa, pinfo = _run_passive(passive, words, labels, m, popts)
    extra["passive_states"] = int(pt.shape[0])
    extra.update({f"passive_{k}": v for k, v in pinfo.items()
                  if k in ("sat_states", "clique_size", "sat_calls")})
    return _complete_local(pt, pa, unseen)


def _teacher_oracles(
    teacher: DFA | Callable, traces: TraceSet, alphabet: list[int], data_eq: Any
) -> tuple[Callable, Callable, str]:
    """``(membership, equivalence, name)`` of a perfect teacher: a DFA (membership by it,
    equivalence on the traces and then exact) or a callable on symbol words (membership; the
    traces for equivalence).

    Raises:
      ValueError: a teacher DFA over other fluents than the traces'.
    """
    fl = traces.fluents
    if not isinstance(teacher, DFA):

        def call(w: tuple[int, ...]) -> bool:
            return bool(teacher(tuple(alphabet[a] for a in w)))

        return call, data_eq, "callable"
    if set(teacher.fluents) != set(fl):
        raise ValueError(f"teacher DFA is over fluents {teacher.fluents}, traces over {fl}")
    target = teacher.numpy()
    if target.fluents != fl:
        from rbil_jax.automata.dfa import _align

        target = _align(DFA.create(np.zeros((1, 1 << len(fl)), int), [False], 0, fl), target)
    t_table = np.asarray(target.transitions).tolist()
    t_acc = np.asarray(target.accepting).tolist()
    t_init = int(target.initial)
    index = {s: i for i, s in enumerate(alphabet)}

    def member(w: tuple[int, ...]) -> bool:
        q = t_init
        for a in w:
            q = t_table[q][alphabet[a]]
        return t_acc[q]

    def equiv(table: np.ndarray, acc: np.ndarray) -> tuple[int, ...] | None:
        cex = data_eq(table, acc)
        if cex is not None:
            return cex
        hyp = _expand(table, acc, alphabet, fl, "sink", traces.drop_empty)
        same, word = equivalent(target, hyp)
        if same:
            return None
        return tuple(index[s] for s in encode_trace(word, fl) if s in index)

    return member, equiv, "dfa"


def _valuations(word: list[int], fluents: tuple[str, ...]) -> list[frozenset[str]]:
    from rbil_jax.automata.dfa import valuation

    return [valuation(s, fluents) for s in word]


def dfa_report(
    learned: DFA, true: DFA, test_traces: TraceSet, info: dict[str, Any] | None = None
) -> dict[str, Any]:
    """Compare a learned DFA with the true one (JSON-serialisable dict).

    Keys: ``states_learned``, ``states_true`` (minimal), ``equivalent`` (bool),
    ``counterexample`` (shortest word on which they differ, as lists of fluent names, or None),
    ``n_test``, ``accuracy``, ``sensitivity``, ``specificity``, ``bcr`` (harmonic mean of the
    two), ``false_accept_rate``, ``false_reject_rate`` (None where a class is absent), and from
    ``info`` the algorithm, time and query counts where present.
    """
    same, cex = equivalent(learned.numpy(), true.numpy())
    if set(test_traces.fluents) != set(learned.fluents):
        raise ValueError(
            f"test traces over {test_traces.fluents}, learned DFA over {learned.fluents}"
        )
    words, labels = test_traces.words_and_labels()
    if test_traces.fluents != learned.fluents:
        words = [
            encode_trace(_valuations(list(w), test_traces.fluents), learned.fluents)
            for w in words
        ]
    pred = accepts_symbols(learned.numpy(), words) if words else np.zeros(0, bool)
    pos, neg = labels, ~labels
    n_pos, n_neg = int(pos.sum()), int(neg.sum())
    sens = float((pred & pos).sum() / n_pos) if n_pos else None
    spec = float((~pred & neg).sum() / n_neg) if n_neg else None
    if sens is None or spec is None:
        bcr = None
    else:
        bcr = 0.0 if sens + spec == 0 else 2 * sens * spec / (sens + spec)
    rep: dict[str, Any] = {
        "states_learned": int(minimize(learned.numpy()).n_states),
        "states_true": int(minimize(true.numpy()).n_states),
        "equivalent": bool(same),
        "counterexample": None if cex is None else [sorted(v) for v in cex],
        "n_test": len(words),
        "n_test_positive": n_pos,
        "n_test_negative": n_neg,
        "accuracy": float((pred == labels).mean()) if len(words) else None,
        "sensitivity": sens,
        "specificity": spec,
        "bcr": bcr,
        "false_accept_rate": None if spec is None else 1.0 - spec,
        "false_reject_rate": None if sens is None else 1.0 - sens,
    }
    if info:
        for k in (
            "algorithm", "oracle", "passive", "time_s", "membership_total", "membership_unique",
            "equivalence_queries", "sat_states", "clique_size",
        ):
            if k in info:
                v = info[k]
                rep[k] = v.item() if isinstance(v, np.generic) else v
    return rep


# --------------------------------------------------------------------------------------------
# noise-tolerant learners
# --------------------------------------------------------------------------------------------


def _learn_noisy(
    traces: TraceSet, algorithm: str, unseen: str, return_info: bool, options: dict[str, Any]
) -> DFA | tuple[DFA, dict[str, Any]]:
    """``maxsat`` / ``edsm_noisy`` on the distinct traces weighted by their label counts.

    ``maxsat`` with ``random_walks=R`` learns from few negatives: ``R`` random walks of the
    positives' lengths (:func:`~rbil_jax.automata.traces.random_walks`, ``seed``) are added as
    soft negatives, the traces' own labels are hard; the size criterion (``noise`` or MDL)
    counts the walks the DFA accepts (``info["walks_accepted"]``).
    """
    from rbil_jax.automata.maxsat import maxsat_identify
    from rbil_jax.automata.noisy import edsm_noisy

    t0 = time.perf_counter()  # (the options were checked by check_options)
    fl, k_sym = traces.fluents, 1 << len(traces.fluents)
    words, counts = traces.words_and_counts()
    n_walks, seed = options.get("random_walks", 0), options.get("seed", 0)
    for name, v in (("random_walks", n_walks), ("seed", seed)):
        if isinstance(v, bool) or not isinstance(v, int | np.integer) or v < 0:
            raise ValueError(f"{name} must be a non-negative int, got {v!r}")
    if n_walks and (algorithm != "maxsat" or traces.conflicting()):
        raise ValueError("random_walks is for maxsat on traces without conflicting labels")
    walks = random_walks(traces, n_walks, seed) if n_walks else []
    heavy = len(walks) + 1  # a trace outweighs all the walks: its label is hard
    syms, lengths = pad_symbols(words + walks)
    weights = np.vstack([counts * (heavy if walks else 1),
                         np.tile([[0, 1]], (len(walks), 1))]).astype(np.int64)
    alphabet = _seen_symbols(syms, lengths, k_sym)
    lut = _local_index(alphabet, k_sym)
    info: dict[str, Any] = {"algorithm": algorithm, "alphabet": alphabet, "unseen": unseen}
    if not alphabet:  # only empty traces (or none): one state, by majority
        table = np.zeros((1, 0), np.int32)
        acc = np.array([bool(weights[:, 0].sum() > weights[:, 1].sum())])
    else:
        apta = build_apta_counts(lut[syms], lengths, weights, len(alphabet))
        if algorithm == "edsm_noisy":
            table, acc, extra = edsm_noisy(apta, options.get("tolerance", 0.1),
                                           options.get("alpha", 0.05))
        else:
            noise = options.get("noise")

            def incumbent(deadline: float | None) -> tuple[np.ndarray, np.ndarray, int]:
                return _best_heuristic(apta, noise, seed, deadline)

            table, acc, extra = maxsat_identify(
                apta, noise, options.get("max_states"), options.get("time_limit"),
                options.get("solver", "g3"), options.get("clique", True),
                total=len(walks) or None, incumbent=None if walks else incumbent,
                hard_above=heavy if walks else None)
        table, acc, extra = _with_sinks(apta, table, acc, extra, options.get("sinks", False))
        info.update(extra)
    info["raw_states"] = int(table.shape[0])
    dfa = _expand(table, acc, alphabet, fl, unseen, traces.drop_empty)
    pred = accepts_padded(dfa, syms, lengths)
    _overruled_info(info, traces, words, counts, pred[: len(words)], pred[len(words):])
    info["time_s"] = time.perf_counter() - t0
    info["states"] = dfa.n_states
    return (dfa, info) if return_info else dfa


def _best_heuristic(apta: Any, noise: float | None, seed: int, deadline: float | None
                    ) -> tuple[np.ndarray, np.ndarray, int]:
    """MaxSAT's incumbent: of ``edsm_noisy`` at a few tolerances (and ``noise``) and the local
    search (:func:`~rbil_jax.automata.local_search.mdl_local_search`, ``seed``, no size begun
    after ``deadline``), the DFA of the shortest description
    (:func:`~rbil_jax.automata.maxsat.description_length`; ties: the first)."""
    from rbil_jax.automata.local_search import mdl_local_search
    from rbil_jax.automata.maxsat import _states_of, description_length
    from rbil_jax.automata.noisy import edsm_noisy

    total = int(apta.counts.sum())
    found = []
    for tol in sorted({0.05, 0.1, 0.2} | ({noise} if noise else set())):
        t, a, e = edsm_noisy(apta, tol)
        found.append((t, a, e["cost"]))
    fit = mdl_local_search(apta, seed=seed, deadline=deadline)
    found.append((fit.table, fit.accepting, fit.cost))
    return min(found, key=lambda f: description_length(_states_of(f[0]), apta.n_symbols, f[2],
                                                       total))


def _overruled_info(
    info: dict[str, Any], traces: TraceSet, words: list, counts: np.ndarray,
    pred: np.ndarray, walks_pred: np.ndarray,
) -> None:
    """``info["overruled"]`` (each distinct trace whose label the DFA overrules: ``trace``,
    ``label``, ``count``), ``n_overruled``, and ``walks_accepted`` for random walks."""
    over = np.where(pred, counts[:, 1], counts[:, 0]) if len(words) else np.zeros(0, np.int64)
    info["overruled"] = [
        {"trace": _names(words[i], traces.fluents), "label": not bool(pred[i]),
         "count": int(over[i])}
        for i in np.flatnonzero(over)
    ]
    info["n_overruled"] = int(over.sum())
    info["n_traces"] = len(traces)
    if len(walks_pred):
        info["walks_accepted"] = int(walks_pred.sum())
        info["random_walks"] = int(len(walks_pred))
    elif "cost" in info and info["cost"] != info["n_overruled"]:
        raise RuntimeError(f"maxsat's cost {info['cost']} differs from the {info['n_overruled']} "
                           "traces its DFA overrules (a bug)")

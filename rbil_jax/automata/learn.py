"""Learning a bolt's DFA from labelled traces, and judging it against the true DFA.

``learn_dfa(traces, algorithm)`` runs one of

* ``"lstar"``: Angluin's L* against a teacher simulated from the traces (:mod:`.lstar`); the
  paper's method with ``oracle="open"``;
* ``"rpni"``, ``"edsm"``, ``"sat"``: passive learners on the prefix tree (:mod:`.passive`),

on the *local* alphabet (the symbols that occur in the data; with ``drop_empty`` symbol 0 is
never in it) and returns a complete, minimal :class:`~rbil_jax.automata.dfa.DFA` over all
``2**k`` symbols that classifies every trace as labelled. Symbols outside the local alphabet
(and transitions the learner left undefined) go to a rejecting sink (``unseen="sink"``) or
loop on the state (``unseen="self"``); with ``drop_empty`` symbol 0 always self-loops.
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
    build_apta_padded,
    edsm,
    rpni,
    sat_identify,
)
from rbil_jax.automata.traces import TraceSet

ALGORITHMS = ("edsm", "lstar", "rpni", "sat")
ORACLES = ("closed", "hybrid", "open")
PASSIVE = ("edsm", "rpni", "sat")
UNSEEN = ("self", "sink")
_OPTIONS = {
    "rpni": set(),
    "edsm": set(),
    "sat": {"solver", "max_states", "clique"},
    "lstar": {"max_rounds", "max_states", "solver", "clique"},
}
_LSTAR_OWN = ("max_rounds", "max_states")  # L*'s; the rest go to the hybrid's SAT model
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
        return rpni(apta)
    if name == "edsm":
        return edsm(apta)
    return sat_identify(apta, **options)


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
      algorithm: ``"rpni" | "edsm" | "sat" | "lstar"``.
      oracle: for ``"lstar"``: ``"open"`` (the paper's), ``"closed"`` (the original code's),
        ``"hybrid"`` (trace labels, else a ``passive`` model), or a perfect teacher: a
        :class:`DFA` over the same fluents (membership by the DFA, equivalence on the traces
        and then exact) or a callable on ``tuple[int, ...]`` symbol words (membership only).
      passive: the passive learner behind ``oracle="hybrid"``: ``"rpni" | "edsm" | "sat"``.
      unseen: ``"sink"`` or ``"self"``: where symbols absent from the data lead.
      return_info: also return a JSON-ready info dict (algorithm, time, states, queries...).
      **options: ``sat``: ``solver`` (pysat name, default ``"cadical153"``), ``max_states``,
        ``clique`` (bool); ``lstar``: ``max_rounds``, ``max_states``, and with
        ``oracle="hybrid", passive="sat"`` also ``solver`` and ``clique``, which go to the
        passive SAT model together with ``max_states`` (the model then has at most
        ``max_states`` states, or ``RuntimeError``).

    Returns:
      The minimal complete DFA over ``2**k`` symbols (initial state 0), or ``(dfa, info)``.

    Raises:
      ValueError: an unknown algorithm, oracle, passive learner, unseen policy or option; a
        teacher DFA over other fluents or that disagrees with a trace's label.
    """
    if not isinstance(traces, TraceSet):
        raise ValueError(f"traces must be a TraceSet, got {type(traces).__name__}")
    _check_choice("algorithm", algorithm, ALGORITHMS)
    _check_choice("unseen", unseen, UNSEEN)
    _check_choice("passive learner", passive, PASSIVE)
    bad = set(options) - _OPTIONS[algorithm]
    if bad:
        raise ValueError(
            f"unknown options {sorted(bad)} for {algorithm!r}; valid: {sorted(_OPTIONS[algorithm])}"
        )
    teacher: DFA | Callable | None = None
    if algorithm == "lstar":
        if isinstance(oracle, DFA) or callable(oracle):
            teacher = oracle
        else:
            _check_choice("oracle", oracle, ORACLES)
        sat_only = sorted(set(options) - set(_LSTAR_OWN))
        if sat_only and not (oracle == "hybrid" and passive == "sat"):
            raise ValueError(
                f"options {sat_only} are for the SAT model of oracle='hybrid', passive='sat' "
                f"(got oracle={oracle if isinstance(oracle, str) else type(oracle).__name__!r}, "
                f"passive={passive!r}); L*'s own options: {list(_LSTAR_OWN)}"
            )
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
        valid = np.arange(syms.shape[1])[None, :] < lengths[:, None]
        alphabet = np.flatnonzero(np.bincount(syms[valid], minlength=k_sym)).tolist()
    m = len(alphabet)
    lut = np.full(k_sym, -1, dtype=np.int64)
    lut[alphabet] = np.arange(m)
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
    return (dfa, info) if return_info else dfa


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
    m = len(alphabet)
    fl = traces.fluents
    data_eq = DatasetEquivalence(words, labels)
    extra: dict[str, Any] = {}
    if teacher is None:
        extra["oracle"] = oracle
        model = None
        if oracle == "hybrid":
            extra["passive"] = passive
            popts = {k: options[k] for k in _SAT_OPTIONS if k in options}
            if passive != "sat":
                popts = {}
            pt, pa, pinfo = _run_passive(passive, words, labels, m, popts)
            extra["passive_states"] = int(pt.shape[0])
            extra.update({f"passive_{k}": v for k, v in pinfo.items()
                          if k in ("sat_states", "clique_size", "sat_calls")})
            model = _complete_local(pt, pa, unseen)
        member = dataset_membership(words, labels, oracle, model)
        equiv = data_eq
    else:
        if isinstance(teacher, DFA):
            if set(teacher.fluents) != set(fl):
                raise ValueError(f"teacher DFA is over fluents {teacher.fluents}, traces over {fl}")
            target = teacher.numpy()
            if target.fluents != fl:
                from rbil_jax.automata.dfa import _align

                target = _align(DFA.create(np.zeros((1, 1 << len(fl)), int), [False], 0, fl),
                                target)
            t_table = np.asarray(target.transitions).tolist()
            t_acc = np.asarray(target.accepting).tolist()
            t_init = int(target.initial)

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
                syms = encode_trace(word, fl)
                index = {s: i for i, s in enumerate(alphabet)}
                return tuple(index[s] for s in syms if s in index)

            extra["oracle"] = "dfa"
        else:
            fn = teacher

            def member(w: tuple[int, ...]) -> bool:
                return bool(fn(tuple(alphabet[a] for a in w)))

            equiv = data_eq
            extra["oracle"] = "callable"
        for w, y in zip(words, labels, strict=True):
            if member(w) != bool(y):
                trace = [sorted(v) for v in _valuations([alphabet[a] for a in w], fl)]
                raise ValueError(
                    f"the teacher labels trace {trace} {'negative' if y else 'positive'}, "
                    f"the traces say {'positive' if y else 'negative'}"
                )
    res = run_lstar(m, CachedMembership(member), equiv,
                    **{k: options[k] for k in _LSTAR_OWN if k in options})
    extra.update(res.stats)
    return res.transitions, res.accepting, extra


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

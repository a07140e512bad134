"""How far to trust a learned DFA without the true one: cross-validation and the bootstrap.

:func:`dfa_confidence` learns a DFA from the traces (the *reference*) and reports

* ``cv_accuracy``: the learner's held-out accuracy, ``folds``-fold cross-validation over the
  distinct traces (a trace and its duplicates stay on one side), scored on trace occurrences
  against their labels (so label noise caps it below 1);
* ``n_overruled``: the traces the reference overrules (0 for the exact learners);
* ``stability``: the share of ``resamples`` bootstrap resamples of the traces (drawn with
  replacement, as many as there are traces) whose learned DFA is equivalent to the reference on
  the traces' symbols;
* ``disagreements``: the shortest words on which a resampled DFA and the reference disagree,
  with the reference's verdict and the share of resampled DFAs that accept: where to collect
  more data.

With ``until_accept=True`` the DFAs are compared as a bolt that ends the episode at the first
acceptance sees them (:func:`~rbil_jax.automata.dfa.stop_at_accept`): traces that stop at
their first acceptance say nothing about what follows it, so resampled DFAs that differ only
there count as the same.

Deterministic for a seed (the learner itself must be: no ``time_limit``).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from rbil_jax.automata.dfa import DFA, accepts_symbols, encode_trace, equivalent, stop_at_accept
from rbil_jax.automata.learn import ALGORITHMS, learn_dfa
from rbil_jax.automata.traces import TraceSet, Word, _names


def _subset(traces: TraceSet, pos: Sequence[Word], neg: Sequence[Word]) -> TraceSet:
    return TraceSet(traces.fluents, pos, neg, traces.drop_empty, traces.conflicts)


def _folds(traces: TraceSet, folds: int, rng: np.random.Generator) -> list[tuple[TraceSet, list]]:
    """``(training set, held-out distinct words)`` per fold."""
    words, _ = traces.words_and_counts()
    order = rng.permutation(len(words))
    out = []
    for k in range(folds):
        held = {words[i] for i in order[k::folds]}
        train = _subset(traces, [w for w in traces.positive if w not in held],
                        [w for w in traces.negative if w not in held])
        out.append((train, sorted(held, key=lambda w: (len(w), w))))
    return out


def _accuracy(dfa: DFA, words: list[Word], counts: dict[Word, tuple[int, int]]) -> float | None:
    """Share of the occurrences of ``words`` whose label the DFA agrees with."""
    if not words:
        return None
    pred = accepts_symbols(dfa.numpy(), words)
    right = sum(counts[w][0] if y else counts[w][1] for w, y in zip(words, pred, strict=True))
    return float(right / sum(sum(counts[w]) for w in words))


def _resample(traces: TraceSet, rng: np.random.Generator) -> TraceSet:
    """A bootstrap resample: ``len(traces)`` occurrences drawn with replacement."""
    pool = [(w, True) for w in traces.positive] + [(w, False) for w in traces.negative]
    pick = rng.integers(0, len(pool), size=len(pool))
    return _subset(traces, [pool[i][0] for i in pick if pool[i][1]],
                   [pool[i][0] for i in pick if not pool[i][1]])


def _learn(traces: TraceSet, algorithm: str, options: dict[str, Any]) -> DFA | None:
    """The learner's DFA, or None where it gives up (RuntimeError: e.g. a noise bound)."""
    try:
        return learn_dfa(traces, algorithm, **options)
    except RuntimeError:
        return None


def _disagreements(
    reference: DFA, others: list[DFA], symbols: list[int], n_words: int
) -> list[dict[str, Any]]:
    """The shortest distinct words on which one of ``others`` and ``reference`` differ."""
    found: set[tuple[int, ...]] = set()
    for d in others:
        same, word = equivalent(reference, d, symbols=symbols)
        if not same:
            found.add(tuple(encode_trace(word, reference.fluents)))
    words = sorted(found, key=lambda w: (len(w), w))[:n_words]
    out = []
    for w in words:
        votes = [bool(d.accepts(w)) for d in others]
        out.append({"trace": _names(w, reference.fluents), "reference": reference.accepts(w),
                    "accepted_by": float(np.mean(votes))})
    return out


def _check(traces: Any, algorithm: Any, folds: Any, resamples: Any, n_words: Any,
           until_accept: Any) -> None:
    if not isinstance(traces, TraceSet):
        raise ValueError(f"traces must be a TraceSet, got {type(traces).__name__}")
    if algorithm not in ALGORITHMS:
        raise ValueError(f"unknown algorithm {algorithm!r}; valid: {list(ALGORITHMS)}")
    for name, v, lo in (("folds", folds, 2), ("resamples", resamples, 1), ("n_words", n_words, 0)):
        if isinstance(v, bool) or not isinstance(v, int) or v < lo:
            raise ValueError(f"{name} must be an int >= {lo}, got {v!r}")
    if not isinstance(until_accept, bool):
        raise ValueError(f"until_accept must be a bool, got {until_accept!r}")
    if len(set(traces.positive + traces.negative)) < folds:
        raise ValueError(f"{folds}-fold cross-validation needs at least {folds} distinct traces")


def dfa_confidence(
    traces: TraceSet,
    algorithm: str = "edsm_noisy",
    seed: int = 0,
    folds: int = 5,
    resamples: int = 10,
    n_words: int = 10,
    until_accept: bool = False,
    **options: Any,
) -> dict[str, Any]:
    """Confidence figures for ``learn_dfa(traces, algorithm, **options)`` (module docstring).

    Args:
      traces: the labelled traces (``conflicts="keep"`` for the noise-tolerant learners).
      algorithm: a :data:`~rbil_jax.automata.learn.ALGORITHMS` learner, e.g. the one the
        pipeline learns with; ``options`` go to it.
      seed: the folds' and resamples' seed.
      folds: cross-validation folds (>= 2); resamples: bootstrap resamples (>= 1).
      n_words: how many disagreement words to list at most.
      until_accept: compare the reference and the resampled DFAs up to their first
        acceptance (stability, ``n_distinct_dfas``, ``disagreements``), as the pipeline judges
        a learned DFA; the default compares whole DFAs.

    Returns:
      A strict-JSON dict: ``algorithm``, ``seed``, ``n_traces``, ``states`` (the reference's),
      ``n_overruled``, ``overruled_fraction``, ``cv_accuracy`` (mean; ``None`` if every fold
      failed), ``cv_accuracy_folds``, ``stability``, ``n_distinct_dfas`` (equivalence classes
      among the resampled DFAs), ``failures`` (learner runs that gave up), ``disagreements``
      (``trace``, ``reference``, ``accepted_by``), ``time_s``.

    Raises:
      ValueError: bad arguments, or whatever the learner raises on the full traces.
    """
    _check(traces, algorithm, folds, resamples, n_words, until_accept)
    t0 = time.perf_counter()
    rng = np.random.default_rng(seed)
    reference, info = learn_dfa(traces, algorithm, return_info=True, **options)
    counts = traces.counts()
    fold_acc, failures = [], 0
    for train, held in _folds(traces, folds, rng):
        d = _learn(train, algorithm, options)
        failures += d is None
        fold_acc.append(None if d is None else _accuracy(d, held, counts))
    boots = [_learn(_resample(traces, rng), algorithm, options) for _ in range(resamples)]
    failures += sum(d is None for d in boots)
    boots = [d for d in boots if d is not None]
    symbols = traces.alphabet()
    if until_accept:
        reference, boots = stop_at_accept(reference), [stop_at_accept(d) for d in boots]
    same = [equivalent(reference, d, symbols=symbols)[0] for d in boots]
    scored = [a for a in fold_acc if a is not None]
    return {
        "algorithm": algorithm,
        "seed": int(seed),
        "until_accept": bool(until_accept),
        "n_traces": len(traces),
        "states": reference.n_states,
        "n_overruled": int(info.get("n_overruled", 0)),
        "overruled_fraction": float(info.get("n_overruled", 0) / len(traces)) if len(traces)
        else 0.0,
        "cv_accuracy": float(np.mean(scored)) if scored else None,
        "cv_accuracy_folds": fold_acc,
        "stability": float(np.mean(same)) if boots else None,
        "n_distinct_dfas": _classes(boots, symbols),
        "failures": int(failures),
        "disagreements": _disagreements(reference, boots, symbols, n_words),
        "time_s": time.perf_counter() - t0,
    }


def _classes(dfas: list[DFA], symbols: list[int]) -> int:
    """The number of equivalence classes (on ``symbols``) among ``dfas``."""
    reps: list[DFA] = []
    for d in dfas:
        if not any(equivalent(r, d, symbols=symbols)[0] for r in reps):
            reps.append(d)
    return len(reps)

"""Noise-tolerant state merging: EDSM whose merge test tolerates a bounded share of conflicts.

The prefix tree carries label *counts* (:func:`~rbil_jax.automata.passive.build_apta_counts`); a
block of merged nodes accepts iff it holds more positive than negative labels, and overrules its
rarer label, ``min(P, N)``. A merge (a blue state folded into a red one, as in
:func:`~rbil_jax.automata.passive.edsm`) pairs blocks; it is allowed iff

1. the labels it overrules are not significantly more than a ``tolerance`` share of the pairs
   of labelled blocks it folds: at most :func:`merge_allowance`, the ``1 - alpha`` quantile of
   ``Binomial(pairs, tolerance)`` (``floor(tolerance * pairs)`` with ``alpha=None``);
2. no pair of labelled blocks it folds together differs significantly in its share of positive
   labels: Alergia's Hoeffding test, ``|P1/n1 - P2/n2| <= sqrt(ln(2/alpha) / 2) *
   (1/sqrt(n1) + 1/sqrt(n2))`` (Carrasco & Oncina 1994, on acceptance frequencies): a single
   label against many is never significant, so isolated wrong labels are outvoted, while a
   repeated systematic disagreement is refused;
3. the hypothesis then overrules at most ``irreducible + floor(tolerance * total)`` labels
   (``irreducible``: the rarer label summed over the distinct traces, which every DFA overrules;
   ``total``: all labelled traces).

So the learned DFA overrules at most ``irreducible + floor(tolerance * total)`` traces: the
documented bound. With ``tolerance=0`` a merge may overrule nothing, EDSM's consistency test.
Among the allowed merges the one with the highest score is done: the folded pairs of labelled
blocks whose majority labels agree, minus those whose majority labels disagree (EDSM's evidence
on conflict-free data); a blue state with no allowed merge is promoted first, as in EDSM.
"""

from __future__ import annotations

import functools
import math
from typing import Any

import numpy as np

from rbil_jax.automata.passive import APTA, blue_fringe
from rbil_jax.automata.traces import number_in


@functools.lru_cache(maxsize=4096)
def merge_allowance(pairs: int, tolerance: float, alpha: float | None) -> int:
    """The most labels a merge that folds ``pairs`` pairs of labelled blocks may overrule: the
    largest ``d`` with ``P[Binomial(pairs, tolerance) >= d] > alpha`` (``alpha=None``:
    ``floor(tolerance * pairs)``)."""
    if tolerance <= 0.0 or pairs <= 0:
        return 0
    if alpha is None:
        return int(math.floor(tolerance * pairs + 1e-9))
    from scipy.stats import binom

    return int(binom.isf(alpha, pairs, tolerance))


class CountMerger:
    """Red-blue hypothesis over an APTA with counts, merged in place with an undo log.

    Like :class:`~rbil_jax.automata.passive._Merger` (blocks named by their smallest node,
    ``rep``), but each block holds ``(positive, negative)`` counts; ``overruled`` is the sum of
    ``min(P, N)`` over the blocks.
    """

    def __init__(self, apta: APTA) -> None:
        self.m = apta.n_symbols
        self.rows: list[list[int]] = apta.delta.tolist()
        self.kids = [[(a, c) for a, c in enumerate(r) if c >= 0] for r in self.rows]
        self.pos: list[int] = apta.counts[:, 0].tolist()
        self.neg: list[int] = apta.counts[:, 1].tolist()
        self.rep = list(range(apta.n_nodes))
        self.overruled = int(np.minimum(apta.counts[:, 0], apta.counts[:, 1]).sum())
        self.log: list[tuple] = []
        self.hoeffding = math.inf  # Alergia's sqrt(ln(2/alpha)/2); inf: no test
        self.significant = False
        self.pairs = 0

    def merge(self, r: int, b: int, edge: tuple[int, int]) -> tuple[int, int]:
        """Fold blue ``b`` (entered by ``edge = (state, symbol)``) into red ``r``; returns
        ``(score, D)``: the agreeing minus the disagreeing pairs of labelled blocks (by
        majority label) and the overruled labels the merge adds; ``pairs`` counts the folded
        pairs of labelled blocks, ``significant`` tells whether one failed the Hoeffding
        test. Undo with :meth:`undo`."""
        rows, kids, pos, neg, rep = self.rows, self.kids, self.pos, self.neg, self.rep
        pr, pa = edge
        kp = kids[pr]
        j = kp.index((pa, b))
        rows[pr][pa] = r
        kp[j] = (pa, r)
        dlog: list[tuple[list[int], int, list]] = []
        clog: list[tuple[int, int, int, int]] = []
        evidence = added = 0
        significant = False
        pairs = 0
        stack = [(r, b)]
        while stack:
            q, t = stack.pop()
            pt, nt = pos[t], neg[t]
            pq, nq = pos[q], neg[q]
            if pt or nt or rep[t] < rep[q]:
                clog.append((q, pq, nq, rep[q]))
                if (pq or nq) and (pt or nt):
                    pairs += 1
                    agree = (pq > nq) - (pq < nq)
                    evidence += agree * ((pt > nt) - (pt < nt))
                    added += min(pq + pt, nq + nt) - min(pq, nq) - min(pt, nt)
                    nq_, nt_ = pq + nq, pt + nt
                    if abs(pq / nq_ - pt / nt_) > self.hoeffding * (nq_ ** -0.5 + nt_ ** -0.5):
                        significant = True
                pos[q], neg[q] = pq + pt, nq + nt
                rep[q] = min(rep[q], rep[t])
            rq = rows[q]
            for a, c in kids[t]:
                e = rq[a]
                if e < 0:
                    kq = kids[q]
                    dlog.append((rq, a, kq))
                    rq[a] = c
                    kq.append((a, c))
                else:
                    stack.append((e, c))
        self.log.append((pr, pa, b, j, dlog, clog, self.overruled))
        self.overruled += added
        self.significant = significant
        self.pairs = pairs
        return evidence, added

    def undo(self) -> None:
        """Undo the last merge."""
        pr, pa, b, j, dlog, clog, overruled = self.log.pop()
        for row, a, kq in reversed(dlog):
            row[a] = -1
            kq.pop()
        for q, p0, n0, r0 in reversed(clog):
            self.pos[q], self.neg[q], self.rep[q] = p0, n0, r0
        self.rows[pr][pa] = b
        self.kids[pr][j] = (pa, b)
        self.overruled = overruled

    def blues(self, red: list[int], red_set: set[int]) -> dict[int, tuple[int, int]]:
        """Blue states, each with its incoming transition ``(red state, symbol)``."""
        out: dict[int, tuple[int, int]] = {}
        for r in red:
            for a, c in self.kids[r]:
                if c not in red_set:
                    out[c] = (r, a)
        return out

    def result(self, red: list[int]) -> tuple[np.ndarray, np.ndarray]:
        """``(int32[n, m] with -1 undefined, bool[n])``: red blocks accept by majority."""
        index = np.full(len(self.rows) + 1, -1, dtype=np.int32)
        index[red] = np.arange(len(red))
        sub = np.array([self.rows[r] for r in red], dtype=np.int64).reshape(len(red), self.m)
        acc = np.array([self.pos[r] > self.neg[r] for r in red], dtype=bool)
        return index[sub], acc


def check_merge_args(tolerance: Any, alpha: Any) -> None:
    """Raises ValueError unless ``tolerance`` is in ``[0, 1)`` and ``alpha`` None or in
    ``(0, 1)``."""
    if not number_in(tolerance, 0.0, 1.0, closed_low=True):
        raise ValueError(f"tolerance must be in [0, 1), got {tolerance!r}")
    if alpha is not None and not number_in(alpha, 0.0, 1.0, closed_low=False):
        raise ValueError(f"alpha must be None or in (0, 1), got {alpha!r}")


def edsm_noisy(
    apta: APTA, tolerance: float = 0.1, alpha: float = 0.05
) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
    """Blue-fringe EDSM with the noise-tolerant merge test of the module docstring.

    Args:
      apta: an APTA with counts.
      tolerance: the tolerated share of overruled labels, per merge and in all, in
        ``[0, 1)``.
      alpha: the level of the merge's two tests (the binomial allowance and Hoeffding's), in
        ``(0, 1)``; larger values refuse more merges. ``None``: no Hoeffding test and a plain
        ``floor(tolerance * pairs)`` allowance.

    Returns:
      ``(int32[n, m] with -1 undefined, bool[n], info)``; info: ``cost`` (labels the
      hypothesis overrules), ``overrule_bound`` (``irreducible + floor(tolerance * total)``),
      ``irreducible``, ``merges``, ``merge_attempts``, ``apta_nodes``.

    Raises:
      ValueError: ``tolerance`` or ``alpha`` out of range, or an APTA without counts.
    """
    if apta.counts is None:
        raise ValueError("edsm_noisy needs an APTA with counts (build_apta_counts)")
    check_merge_args(tolerance, alpha)
    mg = CountMerger(apta)
    if alpha is not None:
        mg.hoeffding = math.sqrt(0.5 * math.log(2.0 / alpha))
    irreducible = mg.overruled
    cap = irreducible + int(np.floor(tolerance * int(apta.counts.sum()) + 1e-9))
    def score(r: int, b: int, i: int) -> Any:
        evidence, added = mg.merge(r, b, i)
        allowed = (mg.overruled <= cap and not mg.significant
                   and added <= merge_allowance(mg.pairs, tolerance, alpha))
        mg.undo()
        return evidence if allowed else None

    red, attempts, merges = blue_fringe(mg, score, mg.log.clear)
    table, acc = mg.result(red)
    info = {
        "cost": int(mg.overruled),
        "overrule_bound": int(cap),
        "irreducible": int(irreducible),
        "merges": merges,
        "merge_attempts": attempts,
        "apta_nodes": apta.n_nodes,
    }
    return table, acc, info

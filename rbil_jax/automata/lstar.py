"""Angluin's L* with Rivest–Schapire counterexample processing, and oracles built from traces.

The learner talks to a *teacher* through two functions (the AALpy split):

* ``membership(word) -> bool`` for a word over the local alphabet ``[0, m)``;
* ``equivalence(transitions, accepting) -> word | None``: a counterexample for the hypothesis
  (``int32[n, m]`` table, ``bool[n]``, initial state 0), or ``None`` to accept it.

:func:`dataset_membership` and :class:`DatasetEquivalence` simulate the paper's teacher from a
labelled trace set: equivalence holds iff the hypothesis accepts every positive and rejects
every negative trace, else the shortest misclassified trace (ties: lexicographically smallest
symbols) is returned. Membership is ``"open"`` (the paper's: "no" iff the word is a negative
trace), ``"closed"`` (the original code's: "yes" iff the word is a positive trace), or
``"hybrid"`` (the label where the word is a trace, else a passive model's answer).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from rbil_jax.automata.dfa import pad_symbols, walk_padded

Word = tuple[int, ...]
Membership = Callable[[Word], bool]
Equivalence = Callable[[np.ndarray, np.ndarray], "Word | None"]


class CachedMembership:
    """A membership function with a cache; counts total and unique (uncached) queries."""

    def __init__(self, fn: Membership) -> None:
        self.fn = fn
        self.cache: dict[Word, bool] = {}
        self.total = 0

    def __call__(self, word: Word) -> bool:
        self.total += 1
        v = self.cache.get(word)
        if v is None:
            v = bool(self.fn(word))
            self.cache[word] = v
        return v

    @property
    def unique(self) -> int:
        return len(self.cache)


@dataclass
class LStarResult:
    """Final hypothesis of :func:`run_lstar`.

    Attributes:
      transitions: ``int32[n, m]`` over the local alphabet; accepting: ``bool[n]``; initial 0.
      access: access word of each state (its representative in the prefix set S).
      stats: membership queries (``membership_total``, ``membership_unique``),
        ``equivalence_queries``, ``rounds``, ``prefixes`` (|S|), ``suffixes`` (|E|).
    """

    transitions: np.ndarray
    accepting: np.ndarray
    access: list[Word]
    stats: dict[str, Any] = field(default_factory=dict)


def run_lstar(
    n_symbols: int,
    membership: Membership,
    equivalence: Equivalence,
    max_rounds: int | None = None,
    max_states: int | None = None,
) -> LStarResult:
    """Angluin's L* (observation table, closedness and consistency, Rivest–Schapire suffixes).

    Args:
      n_symbols: size ``m`` of the local alphabet ``[0, m)``.
      membership: word -> bool (cached here; pass the raw function).
      equivalence: (``int32[n, m]``, ``bool[n]``) -> counterexample word or ``None``.
      max_rounds: stop after this many equivalence queries (the last hypothesis is returned,
        ``stats["converged"]`` is then False).
      max_states: raise ``RuntimeError`` when a hypothesis grows beyond this many states.

    Raises:
      RuntimeError: the teacher's answers contradict each other (a counterexample on which
        membership agrees with the hypothesis), or ``max_states`` exceeded.
    """
    if n_symbols < 1:
        raise ValueError(f"the alphabet must have at least one symbol, got {n_symbols}")
    mq = membership if isinstance(membership, CachedMembership) else CachedMembership(membership)
    obs = ObservationTable(n_symbols, mq)
    eq_queries = 0
    converged = False
    while True:
        obs.close()
        table, acc, access = obs.hypothesis()
        if max_states is not None and len(access) > max_states:
            raise RuntimeError(f"L* hypothesis has {len(access)} states > max_states={max_states}")
        if max_rounds is not None and eq_queries >= max_rounds:
            break
        eq_queries += 1
        cex = equivalence(table, acc)
        if cex is None:
            converged = True
            break
        cex = tuple(int(a) for a in cex)
        suffix = _rivest_schapire(cex, table, access, mq)
        if suffix in obs.E:
            raise RuntimeError(
                f"counterexample {list(cex)} adds no new suffix: the teacher is inconsistent"
            )
        obs.add_suffix(suffix)
    stats = {
        "membership_total": mq.total,
        "membership_unique": mq.unique,
        "equivalence_queries": eq_queries,
        "rounds": eq_queries,
        "prefixes": len(obs.S),
        "suffixes": len(obs.E),
        "converged": converged,
    }
    return LStarResult(table, acc, access, stats)


class ObservationTable:
    """L*'s observation table: prefixes ``S`` (with their one-symbol extensions), suffixes
    ``E``, and each row's membership answers ``rows[w][j] = membership(w + E[j])``."""

    def __init__(self, n_symbols: int, membership: CachedMembership) -> None:
        self.m = n_symbols
        self.mq = membership
        self.S: list[Word] = [()]
        self.E: list[Word] = [()]
        self.rows: dict[Word, list[bool]] = {}
        self._extend(())

    def _add_row(self, w: Word) -> None:
        if w not in self.rows:
            self.rows[w] = [self.mq(w + e) for e in self.E]

    def _extend(self, s: Word) -> None:
        self._add_row(s)
        for a in range(self.m):
            self._add_row(s + (a,))

    def add_suffix(self, e: Word) -> None:
        """Add suffix ``e`` to ``E`` and its column to every row."""
        self.E.append(e)
        for w, r in self.rows.items():
            r.append(self.mq(w + e))

    def close(self) -> None:
        """Make the table closed (every extension's row is a prefix's) and consistent
        (prefixes with equal rows have equal extensions' rows)."""
        while True:
            new = self._unclosed()
            if new:
                for w in new:
                    self.S.append(w)
                    self._extend(w)
                continue
            suffix = _inconsistency(self.S, self.E, self.rows, self.m)
            if suffix is None:
                return
            self.add_suffix(suffix)

    def _unclosed(self) -> list[Word]:
        """Extensions whose rows no prefix has (one per distinct row)."""
        reps = {tuple(self.rows[s]) for s in self.S}
        new, seen = [], set()
        for s in self.S:
            for a in range(self.m):
                r = tuple(self.rows[s + (a,)])
                if r not in reps and r not in seen:
                    seen.add(r)
                    new.append(s + (a,))
        return new

    def hypothesis(self) -> tuple[np.ndarray, np.ndarray, list[Word]]:
        """``(int32[n, m] table, bool[n] accepting, access words)`` of the closed table: one
        state per distinct row of ``S`` (its first prefix is its access word), initial 0."""
        reps: dict[tuple[bool, ...], Word] = {}
        for s in self.S:
            reps.setdefault(tuple(self.rows[s]), s)
        state_of = {r: i for i, r in enumerate(reps)}
        access = list(reps.values())
        table = np.empty((len(access), self.m), dtype=np.int32)
        for q, s in enumerate(access):
            for a in range(self.m):
                table[q, a] = state_of[tuple(self.rows[s + (a,)])]
        acc = np.array([self.rows[s][0] for s in access], dtype=bool)
        return table, acc, access


def _inconsistency(
    S: list[Word], E: list[Word], rows: dict[Word, list[bool]], m: int
) -> Word | None:
    """A suffix ``a·e`` separating two prefixes of S with equal rows, or None."""
    groups: dict[tuple[bool, ...], list[Word]] = {}
    for s in S:
        groups.setdefault(tuple(rows[s]), []).append(s)
    for members in groups.values():
        if len(members) < 2:
            continue
        s1 = members[0]
        for s2 in members[1:]:
            for a in range(m):
                r1, r2 = rows[s1 + (a,)], rows[s2 + (a,)]
                if r1 != r2:
                    j = next(i for i in range(len(E)) if r1[i] != r2[i])
                    return (a,) + E[j]
    return None


def _rivest_schapire(
    cex: Word, table: np.ndarray, access: list[Word], mq: Membership
) -> Word:
    """The distinguishing suffix of a counterexample (binary search over its split points)."""
    states = [0]
    for a in cex:
        states.append(int(table[states[-1], a]))

    def alpha(i: int) -> bool:
        return mq(access[states[i]] + cex[i:])

    lo, hi = 0, len(cex)
    a_lo, a_hi = alpha(lo), alpha(hi)
    if a_lo == a_hi:
        raise RuntimeError(
            f"counterexample {list(cex)}: membership agrees with the hypothesis "
            "(the equivalence and membership oracles disagree)"
        )
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if alpha(mid) == a_lo:
            lo = mid
        else:
            hi = mid
    return cex[hi:]


# --------------------------------------------------------------------------------------------
# oracles from a labelled trace set
# --------------------------------------------------------------------------------------------


class DatasetEquivalence:
    """Equivalence from labelled words: the shortest, then lexicographically smallest, word
    the hypothesis misclassifies, or None. One batched table walk per query.

    Args:
      words: words over the local alphabet; labels: ``bool[N]``.
    """

    def __init__(self, words: Sequence[Word], labels: Sequence[bool]) -> None:
        order = sorted(range(len(words)), key=lambda i: (len(words[i]), tuple(words[i])))
        self.words = [tuple(words[i]) for i in order]
        self.labels = np.asarray(labels, dtype=bool)[order] if order else np.zeros(0, bool)
        self.syms, self.lengths = pad_symbols(self.words)
        self.queries = 0

    def misclassified(self, table: np.ndarray, accepting: np.ndarray) -> np.ndarray:
        """``bool[N]`` (in sorted word order): which words the hypothesis gets wrong."""
        q = walk_padded(table, self.syms, self.lengths)
        return np.asarray(accepting)[q] != self.labels

    def __call__(self, table: np.ndarray, accepting: np.ndarray) -> Word | None:
        self.queries += 1
        bad = self.misclassified(table, accepting)
        if not bad.any():
            return None
        return self.words[int(np.argmax(bad))]


def dataset_membership(
    words: Sequence[Word],
    labels: Sequence[bool],
    oracle: str = "open",
    model: tuple[np.ndarray, np.ndarray] | None = None,
) -> Membership:
    """Membership simulated from labelled words.

    Args:
      oracle: ``"open"`` (False iff a negative word), ``"closed"`` (True iff a positive word),
        ``"hybrid"`` (the label of a known word, else ``model``'s answer).
      model: for ``"hybrid"``: a complete table ``int[n, m]`` and ``bool[n]`` (initial 0).

    Raises:
      ValueError: unknown oracle, or ``"hybrid"`` without a model.
    """
    lab = {tuple(w): bool(y) for w, y in zip(words, labels, strict=True)}
    if oracle == "open":
        neg = {w for w, y in lab.items() if not y}
        return lambda w: w not in neg
    if oracle == "closed":
        pos = {w for w, y in lab.items() if y}
        return lambda w: w in pos
    if oracle == "hybrid":
        if model is None:
            raise ValueError("the hybrid oracle needs a passive model (table, accepting)")
        table = np.asarray(model[0]).tolist()
        acc = np.asarray(model[1]).tolist()

        def member(w: Word) -> bool:
            y = lab.get(w)
            if y is not None:
                return y
            q = 0
            for a in w:
                q = table[q][a]
            return acc[q]

        return member
    raise ValueError(f"unknown oracle {oracle!r}; valid: ['closed', 'hybrid', 'open']")

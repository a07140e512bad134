"""Labelled fluent traces: the data a bolt's DFA is learned from.

A :class:`TraceSet` holds positive and negative traces over an ordered tuple of fluents. Traces
come in as sequences of steps (a step is a set of true fluent names or an ``int`` symbol, see
:mod:`rbil_jax.automata.dfa`) and are stored as tuples of ``int`` symbols. Duplicates are kept
(``positive``/``negative`` keep the multiset; ``unique_positive``/``unique_negative`` are the
sets the learners use).

With ``drop_empty=True`` steps whose valuation is empty (symbol 0, "nothing happened") are
removed, as the paper's original code did; a DFA learned from such data self-loops on symbol 0.

A trace labelled both ways is refused by default (``conflicts="refuse"``); with
``conflicts="keep"`` both labels are kept, counted (:meth:`TraceSet.counts`: a word seen ``k``
times positive and ``j`` times negative), for the noise-tolerant learners. :func:`flip_labels`
and :func:`flip_fluents` add label and sensor noise for experiments; :func:`random_walks` draws
random words of the positives' lengths (the stand-in negatives of learning from few negatives).
"""

from __future__ import annotations

import collections
from collections.abc import Callable, Iterable, Sequence
from typing import Any

import numpy as np

from rbil_jax.automata.dfa import (
    DFA,
    MAX_FLUENTS,
    accepts_symbols,
    encode_trace,
    symbol,
    valuation,
    valuation_symbols,
)

Word = tuple[int, ...]

FORMAT = "rbil_jax.traces/1"
CONFLICTS = ("keep", "refuse")
_LEVEL = 1 + 1e-9  # TraceSet.voted's tolerance on its test's level


def _encode(trace: Any, fluents: tuple[str, ...], drop_empty: bool) -> Word:
    if type(trace) is tuple and all(type(s) is int for s in trace):  # a word: range-checked
        if trace and not (0 <= min(trace) and max(trace) < 1 << len(fluents)):
            symbol(next(s for s in trace if not 0 <= s < 1 << len(fluents)), fluents)  # raises
        return tuple(s for s in trace if s != 0) if drop_empty else trace
    if isinstance(trace, str | bytes):
        raise ValueError(f"a trace must be a sequence of steps, got the string {trace!r}")
    try:
        steps = list(trace)
    except TypeError as e:
        raise ValueError(f"a trace must be a sequence of steps, got {type(trace).__name__}") from e
    for step in steps:
        if isinstance(step, bool) or not (
            isinstance(step, int | np.integer | str) or isinstance(step, Iterable)
        ):
            raise ValueError(
                f"a step must be a set of fluent names or an int symbol, got {step!r}"
            )
    word = tuple(encode_trace(steps, fluents))
    if drop_empty:
        word = tuple(s for s in word if s != 0)
    return word


def _names(word: Sequence[int], fluents: Sequence[str]) -> list[list[str]]:
    """A symbol word as a list of sorted fluent-name lists (for messages and JSON)."""
    return [sorted(valuation(s, fluents)) for s in word]


def number_in(x: Any, lo: float, hi: float, closed_low: bool) -> bool:
    """Whether ``x`` is a real number (``int``, ``float`` or a numpy float, not ``bool``) in
    ``[lo, hi)`` (``closed_low``) or ``(lo, hi)``."""
    if isinstance(x, bool) or not isinstance(x, int | float | np.floating):
        return False
    return (lo <= x if closed_low else lo < x) and x < hi


def check_vote_args(noise: Any, alpha: Any) -> None:
    """Raise ``ValueError`` unless ``noise`` is a number in ``[0, 0.5)`` and ``alpha`` one in
    ``(0, 1)`` (:meth:`TraceSet.voted`'s)."""
    if not number_in(noise, 0.0, 0.5, closed_low=True):
        raise ValueError(f"noise must be a number in [0, 0.5), got {noise!r}")
    if not number_in(alpha, 0.0, 1.0, closed_low=False):
        raise ValueError(f"alpha must be a number in (0, 1), got {alpha!r}")


class TraceSet:
    """Positive and negative traces over ``fluents``.

    Args:
      fluents: ordered fluent names (fluent ``i`` is bit ``i`` of a symbol).
      positive, negative: iterables of traces; a trace is a sequence of steps, each a set of
        true fluent names or an ``int`` symbol in ``[0, 2**k)``.
      drop_empty: remove steps with no true fluent (symbol 0).
      conflicts: ``"refuse"`` (default): a trace labelled both positive and negative is an
        error; ``"keep"``: both labels are kept and counted (see :meth:`counts`), for the
        noise-tolerant learners (``learn_dfa(..., "maxsat" | "edsm_noisy")``).

    Attributes:
      fluents: ``tuple[str, ...]``.
      positive, negative: ``tuple[tuple[int, ...], ...]`` (duplicates kept, input order).
      drop_empty: ``bool``.
      conflicts: ``"refuse" | "keep"``.

    Raises:
      ValueError: ``fluents`` not an iterable of at most
        :data:`~rbil_jax.automata.dfa.MAX_FLUENTS` distinct names, an unknown fluent or
        out-of-range symbol, a malformed trace, a bad ``conflicts``, or (with
        ``conflicts="refuse"``) a trace that is labelled both positive and negative (named as
        fluent sets).
    """

    def __init__(
        self,
        fluents: Sequence[str],
        positive: Iterable[Any] = (),
        negative: Iterable[Any] = (),
        drop_empty: bool = False,
        conflicts: str = "refuse",
    ) -> None:
        if not isinstance(conflicts, str) or conflicts not in CONFLICTS:
            raise ValueError(f"unknown conflicts {conflicts!r}; valid: {list(CONFLICTS)}")
        if isinstance(fluents, str | bytes) or not isinstance(fluents, Iterable):
            raise ValueError(f"fluents must be a sequence of names, got "
                             f"{type(fluents).__name__} {str(fluents)[:80]!r}")
        fluents = tuple(fluents)
        if len(fluents) > MAX_FLUENTS:
            raise ValueError(f"{len(fluents)} fluents: at most {MAX_FLUENTS} are supported "
                             "(a DFA's table has 2**k columns)")
        if any(not isinstance(f, str) or not f for f in fluents):
            raise ValueError(f"fluent names must be non-empty strings, got {fluents}")
        if len(set(fluents)) != len(fluents):
            raise ValueError(f"duplicate fluent names in {fluents}")
        self.fluents = fluents
        self.drop_empty = bool(drop_empty)
        self.conflicts = conflicts
        self.positive: tuple[Word, ...] = tuple(_encode(t, fluents, drop_empty) for t in positive)
        self.negative: tuple[Word, ...] = tuple(_encode(t, fluents, drop_empty) for t in negative)
        if conflicts == "refuse":
            both = set(self.positive) & set(self.negative)
            if both:
                w = min(both, key=lambda x: (len(x), x))
                extra = f" (and {len(both) - 1} more)" if len(both) > 1 else ""
                raise ValueError(
                    f"trace {_names(w, fluents)} is labelled both positive and negative{extra}; "
                    "TraceSet(..., conflicts='keep') keeps both for the noise-tolerant learners"
                )

    # ------------------------------------------------------------------ basic views
    @property
    def n_symbols(self) -> int:
        return 1 << len(self.fluents)

    @property
    def unique_positive(self) -> list[Word]:
        """Distinct positive traces, sorted by (length, symbols)."""
        return sorted(set(self.positive), key=lambda w: (len(w), w))

    @property
    def unique_negative(self) -> list[Word]:
        """Distinct negative traces, sorted by (length, symbols)."""
        return sorted(set(self.negative), key=lambda w: (len(w), w))

    def counts(self) -> dict[Word, tuple[int, int]]:
        """``{trace: (times positive, times negative)}`` over the distinct traces."""
        pos = collections.Counter(self.positive)
        neg = collections.Counter(self.negative)
        return {w: (pos[w], neg[w]) for w in {**pos, **neg}}

    def words_and_counts(self) -> tuple[list[Word], np.ndarray]:
        """Distinct traces sorted by (length, symbols) and their counts ``int64[N, 2]``
        (times positive, times negative)."""
        c = self.counts()
        words = sorted(c, key=lambda w: (len(w), w))
        return words, np.array([c[w] for w in words], dtype=np.int64).reshape(len(words), 2)

    def conflicting(self) -> list[Word]:
        """Distinct traces labelled both positive and negative (only possible with
        ``conflicts="keep"``), sorted by (length, symbols)."""
        both = set(self.positive) & set(self.negative)
        return sorted(both, key=lambda w: (len(w), w))

    def labels(self) -> dict[Word, bool]:
        """``{trace: label}`` over the distinct traces.

        Raises:
          ValueError: a trace is labelled both ways (``conflicts="keep"``); use
            :meth:`counts` then.
        """
        both = self.conflicting()
        if both:
            c = self.counts()[both[0]]
            raise ValueError(
                f"trace {_names(both[0], self.fluents)} is labelled positive {c[0]} and "
                f"negative {c[1]} times ({len(both)} conflicting traces): it has no single "
                "label; use counts() or a noise-tolerant learner ('maxsat', 'edsm_noisy')"
            )
        d = {w: True for w in self.positive}
        d.update({w: False for w in self.negative})
        return d

    def words_and_labels(self) -> tuple[list[Word], np.ndarray]:
        """Distinct traces sorted by (length, symbols) and their labels ``bool[N]``.

        Raises:
          ValueError: a trace is labelled both ways (see :meth:`labels`).
        """
        lab = self.labels()
        words = sorted(lab, key=lambda w: (len(w), w))
        return words, np.array([lab[w] for w in words], dtype=bool)

    def alphabet(self) -> list[int]:
        """Sorted symbols that occur in the traces."""
        used: set[int] = set()
        for w in self.positive + self.negative:
            used.update(w)
        return sorted(used)

    def voted(self, noise: float = 0.0, alpha: float = 0.01) -> TraceSet:
        """The same traces, each distinct trace given one label by its votes (every
        occurrence kept), in a set that refuses conflicts.

        A trace seen ``n`` times, ``k`` of them positive, is positive when ``k > n - k`` and
        ``k`` positive labels are unlikely from a negative trace whose labels flip with
        probability ``noise``: ``P(Binomial(n, noise) >= k) <= alpha / D`` over the ``D``
        distinct traces (Bonferroni's: ``alpha`` bounds the chance that any negative trace is
        voted positive). Every other trace is negative (the closed world: evidence makes a
        positive). With ``noise=0`` the test always passes and the rule is the majority (a tie
        is negative).

        Args:
          noise: a bound on the label flip probability, in ``[0, 0.5)``.
          alpha: the family-wise level, in ``(0, 1)``.

        Raises:
          ValueError: ``noise`` or ``alpha`` outside its range.
        """
        from scipy.stats import binom

        check_vote_args(noise, alpha)
        pos: list[Word] = []
        neg: list[Word] = []
        counts = self.counts()
        # (the level's relative 1e-9: a tail equal to it passes whatever its rounding)
        level = alpha / max(len(counts), 1) * _LEVEL
        for w, (k, j) in counts.items():
            n = k + j
            yes = k > j and (noise == 0 or float(binom.sf(k - 1, n, noise)) <= level)
            (pos if yes else neg).extend([w] * n)
        return TraceSet(self.fluents, pos, neg, self.drop_empty)

    def reordered(self, fluents: Sequence[str]) -> TraceSet:
        """The same traces over the same fluents in the order ``fluents`` (each symbol's
        bits permuted).

        Raises:
          ValueError: ``fluents`` are not this set's fluents.
        """
        fluents = tuple(fluents)
        if sorted(fluents) != sorted(self.fluents):
            raise ValueError(f"cannot reorder traces over {list(self.fluents)} to "
                             f"{list(fluents)}: not the same fluents")
        if fluents == self.fluents:
            return self
        pos = [fluents.index(f) for f in self.fluents]
        remap = [sum(1 << pos[i] for i in range(len(pos)) if (s >> i) & 1)
                 for s in range(self.n_symbols)]

        def enc(words: tuple[Word, ...]) -> list[Word]:
            return [tuple(remap[s] for s in w) for w in words]

        return TraceSet(fluents, enc(self.positive), enc(self.negative), self.drop_empty,
                        self.conflicts)

    def merged(self, other: TraceSet) -> TraceSet:
        """This set's traces, then ``other``'s (in this set's fluent order), in one set that
        keeps conflicting labels if either set does.

        Raises:
          ValueError: ``other`` is not a TraceSet over the same fluents with the same
            ``drop_empty``, or (both refusing conflicts) a trace gets both labels.
        """
        if not isinstance(other, TraceSet):
            raise ValueError(f"can only merge a TraceSet, got {type(other).__name__}")
        if other.drop_empty != self.drop_empty:
            raise ValueError(f"cannot merge traces with drop_empty={self.drop_empty} and "
                             f"drop_empty={other.drop_empty}")
        other = other.reordered(self.fluents)
        keep = "keep" in (self.conflicts, other.conflicts)
        return TraceSet(self.fluents, self.positive + other.positive,
                        self.negative + other.negative, self.drop_empty,
                        "keep" if keep else "refuse")

    def __len__(self) -> int:
        return len(self.positive) + len(self.negative)

    def __eq__(self, other: object) -> bool:
        return (
            isinstance(other, TraceSet)
            and self.fluents == other.fluents
            and self.drop_empty == other.drop_empty
            and self.conflicts == other.conflicts
            and self.positive == other.positive
            and self.negative == other.negative
        )

    def __repr__(self) -> str:
        return (
            f"TraceSet(fluents={self.fluents}, positive={len(self.positive)}, "
            f"negative={len(self.negative)}, drop_empty={self.drop_empty}"
            + (", conflicts='keep')" if self.conflicts == "keep" else ")")
        )

    def summary(self) -> dict[str, Any]:
        """Counts, unique counts, length min/mean/max and the alphabet used (JSON-ready).

        With ``conflicts="keep"`` also ``conflicts``, ``n_conflicting`` (distinct traces
        labelled both ways) and ``n_minority`` (the sum over them of the rarer label's count:
        the traces every DFA overrules)."""
        all_words = self.positive + self.negative
        lengths = np.array([len(w) for w in all_words]) if all_words else np.zeros(0)
        return {
            "fluents": list(self.fluents),
            "drop_empty": self.drop_empty,
            "n_positive": len(self.positive),
            "n_negative": len(self.negative),
            "n_unique_positive": len(set(self.positive)),
            "n_unique_negative": len(set(self.negative)),
            "length_min": int(lengths.min()) if lengths.size else 0,
            "length_mean": float(lengths.mean()) if lengths.size else 0.0,
            "length_max": int(lengths.max()) if lengths.size else 0,
            "alphabet": self.alphabet(),
            "alphabet_fluents": [sorted(valuation(s, self.fluents)) for s in self.alphabet()],
            **(self._conflict_summary() if self.conflicts == "keep" else {}),
        }

    def _conflict_summary(self) -> dict[str, Any]:
        c = self.counts()
        both = self.conflicting()
        return {
            "conflicts": "keep",
            "n_conflicting": len(both),
            "n_minority": int(sum(min(c[w]) for w in both)),
        }

    # ------------------------------------------------------------------ JSON
    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict; ``"conflicts": "keep"`` is written only for such sets (files of
        refusing sets are as before)."""
        d = {
            "format": FORMAT,
            "fluents": list(self.fluents),
            "drop_empty": self.drop_empty,
            "positive": [_names(w, self.fluents) for w in self.positive],
            "negative": [_names(w, self.fluents) for w in self.negative],
        }
        if self.conflicts == "keep":
            d["conflicts"] = "keep"
        return d

    def save(self, path: str) -> None:
        """Write the traces as JSON (steps as lists of fluent names), atomically."""
        from rbil_jax.io import atomic_write_json

        atomic_write_json(path, self.to_dict(), indent=None)

    @classmethod
    def from_dict(cls, d: Any) -> TraceSet:
        """Validate and build from :meth:`to_dict` output.

        A missing ``"conflicts"`` key (files written before it existed) means ``"refuse"``.

        Raises:
          ValueError: not an object, missing keys, bad types, unknown fluents, a bad
            ``conflicts`` value, or conflicting labels in a refusing set.
        """
        if not isinstance(d, dict):
            raise ValueError(f"a trace set must be a JSON object, got {type(d).__name__}")
        missing = [k for k in ("fluents", "positive", "negative") if k not in d]
        if missing:
            raise ValueError(f"trace set JSON is missing keys: {missing}")
        if d.get("format", FORMAT) != FORMAT:
            raise ValueError(f"unknown trace set format {d['format']!r}; expected {FORMAT!r}")
        fl = d["fluents"]
        if not isinstance(fl, list) or not all(isinstance(f, str) for f in fl):
            raise ValueError("trace set JSON 'fluents' must be a list of strings")
        drop = d.get("drop_empty", False)
        if not isinstance(drop, bool):
            raise ValueError("trace set JSON 'drop_empty' must be a boolean")
        conflicts = d.get("conflicts", "refuse")
        if conflicts not in CONFLICTS:
            raise ValueError(
                f"trace set JSON 'conflicts' must be one of {list(CONFLICTS)}, got {conflicts!r}"
            )
        for key in ("positive", "negative"):
            traces = d[key]
            if not isinstance(traces, list):
                raise ValueError(f"trace set JSON {key!r} must be a list of traces")
            for i, tr in enumerate(traces):
                if not isinstance(tr, list):
                    raise ValueError(f"{key} trace {i} must be a list of steps, got {tr!r}")
                for step in tr:
                    ok = (isinstance(step, int) and not isinstance(step, bool)) or (
                        isinstance(step, list) and all(isinstance(f, str) for f in step)
                    )
                    if not ok:
                        raise ValueError(
                            f"{key} trace {i}: a step must be a list of fluent names or an "
                            f"int symbol, got {step!r}"
                        )
        return cls(fl, d["positive"], d["negative"], drop_empty=drop, conflicts=conflicts)

    @classmethod
    def load(cls, path: str) -> TraceSet:
        """Read a trace set JSON file (validated, see :meth:`from_dict`)."""
        from rbil_jax.io import read_json

        return cls.from_dict(read_json(path))

    # ------------------------------------------------------------------ construction helpers
    @classmethod
    def from_episodes(
        cls,
        episodes: Any,
        label: DFA | Callable[[list[frozenset[str]]], bool],
        fluents: Sequence[str],
        prefixes: bool = False,
        drop_empty: bool = False,
        lengths: Any = None,
        observed: Any = None,
        conflicts: str = "refuse",
    ) -> TraceSet:
        """Label episodes (and, with ``prefixes``, every prefix of each) with a labeller.

        Args:
          episodes: a sequence of episodes (each a sequence of fluent sets or int symbols), or
            a ``bool[N, T, k]`` array of fluent valuations (what a vmapped rollout gives) with
            ``lengths`` (``int[N]``, default ``T``).
          label: a :class:`DFA` over the same fluents (a trace is positive iff accepted), or a
            callable taking the trace as a list of ``frozenset`` of fluent names.
          fluents: the fluent names (bit ``i`` of a symbol is ``fluents[i]``).
          prefixes: also label every prefix (the empty prefix included).
          drop_empty: remove empty steps after labelling (labels use the full trace).
          observed: the same episodes as the learner's sensors saw them (same form and
            lengths, e.g. ``flip_fluents(episodes, p)``): the labels come from ``episodes``,
            the stored traces from ``observed``. Default: ``episodes``.
          conflicts: ``"refuse" | "keep"``, as in :class:`TraceSet` (noisy sensors can give
            one observed trace both labels).

        Raises:
          ValueError: bad shapes, a labeller DFA over other fluents, ``observed`` of other
            lengths, or conflicting labels with ``conflicts="refuse"`` (e.g. with
            ``drop_empty`` when the labeller does not ignore empty steps).
        """
        fluents = tuple(fluents)
        k = len(fluents)
        if isinstance(label, DFA) and set(label.fluents) != set(fluents):
            raise ValueError(f"labeller DFA is over fluents {label.fluents}, traces over {fluents}")
        words = _episodes_to_words(episodes, fluents, lengths)
        if isinstance(label, DFA):
            if label.fluents != fluents:  # re-index the trace symbols to the DFA's order
                perm = [label.fluents.index(f) for f in fluents]
                remap = np.array(
                    [sum(1 << perm[i] for i in range(k) if (s >> i) & 1) for s in range(1 << k)]
                )
            else:
                remap = np.arange(1 << k)
            dfa = label.numpy()
            if prefixes:
                samples, labs = [], []
                table = np.asarray(dfa.transitions)
                acc = np.asarray(dfa.accepting)
                for w in words:
                    q = int(dfa.initial)
                    samples.append(())
                    labs.append(bool(acc[q]))
                    for t, s in enumerate(w):
                        q = int(table[q, remap[s]])
                        samples.append(w[: t + 1])
                        labs.append(bool(acc[q]))
            else:
                samples = list(words)
                labs = accepts_symbols(dfa, [[int(remap[s]) for s in w] for w in words]).tolist()
        elif callable(label):
            samples = [w[:t] for w in words for t in range(len(w) + 1)] if prefixes else words
            labs = [bool(label([valuation(s, fluents) for s in w])) for w in samples]
        else:
            raise ValueError(f"label must be a DFA or a callable, got {type(label).__name__}")
        if observed is not None:
            seen = _episodes_to_words(observed, fluents, lengths)
            if [len(w) for w in seen] != [len(w) for w in words]:
                raise ValueError("observed episodes must have the same number and lengths as "
                                 "the episodes")
            samples = [o[:t] for o in seen for t in range(len(o) + 1)] if prefixes else seen
        pos = [w for w, y in zip(samples, labs, strict=True) if y]
        neg = [w for w, y in zip(samples, labs, strict=True) if not y]
        return cls(fluents, pos, neg, drop_empty=drop_empty, conflicts=conflicts)

    def split(self, test_fraction: float = 0.25, seed: int = 0) -> tuple[TraceSet, TraceSet]:
        """Deterministic train/test split of the distinct traces (a trace and its duplicates
        land on the same side). Returns ``(train, test)``.

        Raises:
          ValueError: ``test_fraction`` outside ``[0, 1]``.
        """
        if not 0.0 <= test_fraction <= 1.0:
            raise ValueError(f"test_fraction must be in [0, 1], got {test_fraction}")
        words, _ = self.words_and_counts()
        rng = np.random.default_rng(seed)
        perm = rng.permutation(len(words))
        n_test = int(round(test_fraction * len(words)))
        test_words = {words[i] for i in perm[:n_test]}

        def part(ws: tuple[Word, ...], test: bool) -> list[Word]:
            return [w for w in ws if (w in test_words) == test]

        d, c = self.drop_empty, self.conflicts
        train = TraceSet(self.fluents, part(self.positive, False), part(self.negative, False), d, c)
        test = TraceSet(self.fluents, part(self.positive, True), part(self.negative, True), d, c)
        return train, test


def _episodes_to_words(episodes: Any, fluents: tuple[str, ...], lengths: Any) -> list[Word]:
    k = len(fluents)
    if isinstance(episodes, np.ndarray) or hasattr(episodes, "__array__") and not isinstance(
        episodes, list | tuple
    ):
        arr = np.asarray(episodes)
        if arr.ndim != 3 or arr.shape[2] != k:
            raise ValueError(
                f"episode array must be bool[N, T, {k}] for fluents {fluents}, got {arr.shape}"
            )
        if arr.dtype != np.bool_ and not np.all((arr == 0) | (arr == 1)):
            raise ValueError("episode array must be boolean")
        n, t_max = arr.shape[:2]
        lens = np.full(n, t_max) if lengths is None else np.asarray(lengths).reshape(-1)
        if lens.shape != (n,) or (lens < 0).any() or (lens > t_max).any():
            raise ValueError(f"lengths must be int[{n}] in [0, {t_max}], got {lengths!r}")
        syms = valuation_symbols(arr)
        return [tuple(int(s) for s in syms[i, : int(lens[i])]) for i in range(n)]
    if lengths is not None:
        raise ValueError("lengths is only for a bool[N, T, k] episode array")
    return [_encode(ep, fluents, False) for ep in episodes]


def sample_traces(
    dfa: DFA,
    n: int,
    max_length: int = 10,
    seed: int = 0,
    min_length: int = 0,
    balanced: bool = False,
    drop_empty: bool = False,
    symbols: Sequence[int] | None = None,
    max_tries: int = 200,
    p_symbols: Sequence[float] | None = None,
) -> TraceSet:
    """``n`` random traces labelled by ``dfa``: lengths uniform in ``[min_length, max_length]``,
    steps drawn from ``symbols`` (default all ``2**k``), uniformly or with probabilities
    ``p_symbols`` (same length as the symbols).

    With ``balanced``, rejection-sample up to ``max_tries * n`` candidates to get ``n // 2``
    positives and ``n - n // 2`` negatives (fewer of the rare label if that is not enough).
    Deterministic in ``seed``.
    """
    if n < 0 or max_length < min_length or min_length < 0:
        raise ValueError(f"bad sizes n={n}, min_length={min_length}, max_length={max_length}")
    rng = np.random.default_rng(seed)
    syms = np.arange(dfa.n_symbols) if symbols is None else np.asarray(list(symbols))
    if syms.size == 0 or syms.min() < 0 or syms.max() >= dfa.n_symbols:
        raise ValueError(f"symbols must be in [0, {dfa.n_symbols}), got {symbols!r}")
    p = None
    if p_symbols is not None:
        p = np.asarray(p_symbols, dtype=float)
        if p.shape != syms.shape or (p < 0).any() or p.sum() <= 0:
            raise ValueError(f"p_symbols must be {syms.size} non-negative weights, got {p_symbols}")
        p = p / p.sum()

    def draw(m: int) -> tuple[list[Word], np.ndarray]:
        lens = rng.integers(min_length, max_length + 1, size=m)
        body = rng.choice(syms, size=(m, max_length), p=p)
        words = [tuple(int(s) for s in body[i, : lens[i]]) for i in range(m)]
        return words, accepts_symbols(dfa, words)

    if not balanced:
        words, labs = draw(n)
        pos = [w for w, y in zip(words, labs, strict=True) if y]
        neg = [w for w, y in zip(words, labs, strict=True) if not y]
    else:
        want_pos, want_neg = n // 2, n - n // 2
        pos, neg = [], []
        tries = 0
        while (len(pos) < want_pos or len(neg) < want_neg) and tries < max_tries * max(n, 1):
            words, labs = draw(max(n, 16))
            tries += len(words)
            for w, y in zip(words, labs, strict=True):
                if y and len(pos) < want_pos:
                    pos.append(w)
                elif not y and len(neg) < want_neg:
                    neg.append(w)
        # top up with whichever label is available so the total is n when possible
        while len(pos) + len(neg) < n and tries < 2 * max_tries * max(n, 1):
            words, labs = draw(max(n, 16))
            tries += len(words)
            for w, y in zip(words, labs, strict=True):
                if len(pos) + len(neg) < n:
                    (pos if y else neg).append(w)
    return TraceSet(dfa.fluents, pos, neg, drop_empty=drop_empty)


# --------------------------------------------------------------------------------------------
# noise and stand-in negatives
# --------------------------------------------------------------------------------------------


def _check_probability(name: str, p: Any) -> float:
    if isinstance(p, bool) or not isinstance(p, int | float | np.floating) or not 0 <= p <= 1:
        raise ValueError(f"{name} must be a probability in [0, 1], got {p!r}")
    return float(p)


def flip_labels(traces: TraceSet, p: float, seed: int = 0) -> TraceSet:
    """Each trace's label flipped independently with probability ``p`` (label noise).

    Occurrences are drawn in order, positives first; deterministic in ``seed``.

    Returns:
      A :class:`TraceSet` with ``conflicts="keep"`` (a duplicated trace may now carry both
      labels): the kept positives then the flipped negatives as ``positive``, the kept
      negatives then the flipped positives as ``negative``.

    Raises:
      ValueError: ``p`` outside ``[0, 1]`` or ``traces`` not a TraceSet.
    """
    p = _check_probability("p", p)
    if not isinstance(traces, TraceSet):
        raise ValueError(f"traces must be a TraceSet, got {type(traces).__name__}")
    flip = np.random.default_rng(seed).random(len(traces)) < p
    fp, fn = flip[: len(traces.positive)], flip[len(traces.positive):]
    pos = [w for w, f in zip(traces.positive, fp, strict=True) if not f]
    neg = [w for w, f in zip(traces.negative, fn, strict=True) if not f]
    pos += [w for w, f in zip(traces.negative, fn, strict=True) if f]
    neg += [w for w, f in zip(traces.positive, fp, strict=True) if f]
    return TraceSet(traces.fluents, pos, neg, traces.drop_empty, conflicts="keep")


def flip_fluents(episodes: Any, p: float, seed: int = 0, lengths: Any = None) -> np.ndarray:
    """Each fluent bit of each step flipped independently with probability ``p`` (sensor
    noise), on a ``bool[N, T, k]`` episode array; steps at or past ``lengths`` (``int[N]``)
    are left as they are. Deterministic in ``seed``. Use the result as ``observed`` in
    :meth:`TraceSet.from_episodes` to keep the labels of the true episodes.

    Returns:
      ``bool[N, T, k]``.

    Raises:
      ValueError: ``p`` outside ``[0, 1]``, not a 3-D array, or bad ``lengths``.
    """
    p = _check_probability("p", p)
    arr = np.asarray(episodes).astype(bool)
    if arr.ndim != 3:
        raise ValueError(f"episodes must be a bool[N, T, k] array, got shape {arr.shape}")
    n, t_max, _ = arr.shape
    lens = np.full(n, t_max) if lengths is None else np.asarray(lengths).reshape(-1)
    if lens.shape != (n,) or (lens < 0).any() or (lens > t_max).any():
        raise ValueError(f"lengths must be int[{n}] in [0, {t_max}], got {lengths!r}")
    flip = np.random.default_rng(seed).random(arr.shape) < p
    flip &= (np.arange(t_max)[None, :] < lens[:, None])[:, :, None]
    return arr ^ flip


def random_walks(
    traces: TraceSet, n: int, seed: int = 0, symbols: Sequence[int] | None = None
) -> list[Word]:
    """``n`` random words "of the same lengths" as the positive traces: each length drawn
    from the positives' lengths (all traces' if there are no positives), each step uniform
    over ``symbols`` (default: the symbols that occur in ``traces``). Deterministic in
    ``seed``. These are the stand-in negatives of ``learn_dfa(..., "maxsat",
    random_walks=n)``.

    Raises:
      ValueError: ``n < 0`` or a symbol outside ``[0, 2**k)``.
    """
    if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 0:
        raise ValueError(f"n must be a non-negative int, got {n!r}")
    syms = np.asarray(traces.alphabet() if symbols is None else list(symbols), dtype=np.int64)
    if syms.size and (syms.min() < 0 or syms.max() >= traces.n_symbols):
        raise ValueError(f"symbols must be in [0, {traces.n_symbols}), got {symbols!r}")
    source = traces.positive or traces.negative
    pool = np.array([len(w) for w in source] or [0], dtype=np.int64)
    width = int(pool.max())
    if width and not syms.size:
        raise ValueError("no symbols to draw the random walks from")
    rng = np.random.default_rng(seed)
    lens = rng.choice(pool, size=n)
    body = rng.choice(syms, size=(n, width)) if width else np.zeros((n, 0), np.int64)
    return [tuple(body[i, : lens[i]].tolist()) for i in range(n)]

"""Deterministic finite automata over fluent valuations, stored as transition tables.

A DFA over fluents ``(f0, ..., f{k-1})`` reads *symbols*: the symbol of a valuation is
``sum(2**i for each true fi)``, so the table has ``2**k`` columns and the empty valuation is
symbol 0. Stepping the DFA is one gather, ``transitions[q, symbol]``, which is what runs inside
every rollout; everything with Python control flow over the table (minimisation, equivalence,
products, JSON, DOT) runs on the host with numpy.

Traces on the host are sequences of steps; a step is either a set (any iterable) of true fluent
names or an ``int`` symbol.
"""

from __future__ import annotations

import collections
import itertools
import json
from collections.abc import Iterable, Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

Step = Iterable[str] | int
Trace = Sequence[Step]

#: the most fluents a DFA (and a trace set, a formula) may have: its table has ``2**k``
#: columns, so 16 fluents already give a 256 KiB ``int32`` row per state
MAX_FLUENTS = 16


# --------------------------------------------------------------------------------------------
# symbols
# --------------------------------------------------------------------------------------------


def symbol(true_fluents: Iterable[str] | int, fluents: Sequence[str]) -> int:
    """The symbol (bitmask) of a valuation: ``sum(2**fluents.index(f) for f in true_fluents)``.

    Args:
      true_fluents: the names of the fluents that hold (any iterable), or an ``int`` symbol,
        which is range-checked and returned unchanged.
      fluents: the ordered fluent names of the alphabet.

    Raises:
      ValueError: a name not in ``fluents``, or an int outside ``[0, 2**len(fluents))``.
    """
    n_symbols = 1 << len(fluents)
    if isinstance(true_fluents, int | np.integer):
        s = int(true_fluents)
        if not 0 <= s < n_symbols:
            raise ValueError(f"symbol {s} out of range [0, {n_symbols}) for fluents {fluents}")
        return s
    if isinstance(true_fluents, str):
        true_fluents = [true_fluents]
    index = {f: i for i, f in enumerate(fluents)}
    s = 0
    for f in true_fluents:
        if f not in index:
            raise ValueError(f"unknown fluent {f!r}; known fluents: {tuple(fluents)}")
        s |= 1 << index[f]
    return s


def valuation_symbols(valuations: np.ndarray) -> np.ndarray:
    """``int64[...]``: the symbols of ``bool[..., k]`` fluent valuations, ``sum(f_i << i)``
    (host numpy; :func:`rbil_jax.bolt.fluent_bits` is its jittable twin)."""
    v = np.asarray(valuations)
    return (v.astype(np.int64) << np.arange(v.shape[-1])).sum(-1)


def valuation(s: int, fluents: Sequence[str]) -> frozenset[str]:
    """The set of true fluent names of symbol ``s`` (inverse of :func:`symbol`)."""
    return frozenset(f for i, f in enumerate(fluents) if (int(s) >> i) & 1)


def encode_trace(trace: Trace, fluents: Sequence[str]) -> list[int]:
    """A trace (steps as fluent-name sets or int symbols) as a list of int symbols."""
    return [symbol(step, fluents) for step in trace]


# --------------------------------------------------------------------------------------------
# the DFA pytree
# --------------------------------------------------------------------------------------------


@struct.dataclass
class DFA:
    """A complete DFA over the valuations of ``fluents``.

    Attributes:
      transitions: ``int32[Q, 2**k]``, ``transitions[q, s]`` is the successor of state ``q``
        on symbol ``s``.
      accepting: ``bool[Q]``.
      initial: ``int32[]``, the initial state.
      fluents: static ``tuple[str, ...]`` of length ``k``; fluent ``i`` is bit ``i`` of a symbol.

    The arrays may be numpy (host) or jax arrays; ``step``/``run`` are jittable and vmappable
    (a DFA passed through ``jit`` has traced tables, its ``fluents`` stay static).
    """

    transitions: Any
    accepting: Any
    initial: Any
    fluents: tuple[str, ...] = struct.field(pytree_node=False)

    # ---------------------------------------------------------------- construction (host)
    @classmethod
    def create(
        cls,
        transitions: Any,
        accepting: Any,
        initial: int = 0,
        fluents: Sequence[str] = (),
    ) -> DFA:
        """Build and validate a DFA on the host (numpy tables).

        Raises:
          ValueError: wrong shapes or dtypes, a target or the initial state out of range,
            duplicate or empty fluent names, more than :data:`MAX_FLUENTS` fluents.
        """
        fluents = tuple(fluents)
        if len(fluents) > MAX_FLUENTS:
            raise ValueError(f"{len(fluents)} fluents: at most {MAX_FLUENTS} are supported "
                             "(the table has 2**k columns)")
        if any(not isinstance(f, str) or not f for f in fluents):
            raise ValueError(f"fluent names must be non-empty strings, got {fluents}")
        if len(set(fluents)) != len(fluents):
            dup = sorted({f for f in fluents if fluents.count(f) > 1})
            raise ValueError(f"duplicate fluent names: {dup}")
        t = np.asarray(transitions)
        if t.ndim != 2:
            raise ValueError(f"transitions must be 2-D [Q, 2**k], got shape {t.shape}")
        if t.size and not np.issubdtype(t.dtype, np.integer):
            raise ValueError(f"transitions must be integers, got dtype {t.dtype}")
        n_states, n_symbols = t.shape
        if n_states < 1:
            raise ValueError("a DFA needs at least one state")
        if n_symbols != 1 << len(fluents):
            raise ValueError(
                f"transitions has {n_symbols} columns but {len(fluents)} fluents need "
                f"{1 << len(fluents)}"
            )
        if t.min() < 0 or t.max() >= n_states:
            bad = np.argwhere((t < 0) | (t >= n_states))[0]
            raise ValueError(
                f"transition target {int(t[tuple(bad)])} at [state {bad[0]}, symbol {bad[1]}] "
                f"out of range [0, {n_states})"
            )
        a = np.asarray(accepting)
        if a.shape != (n_states,):
            raise ValueError(f"accepting must have shape ({n_states},), got {a.shape}")
        if a.dtype != np.bool_:
            if not np.all((a == 0) | (a == 1)):
                raise ValueError("accepting must be boolean")
        init = int(initial)
        if not 0 <= init < n_states:
            raise ValueError(f"initial state {init} out of range [0, {n_states})")
        return cls(
            transitions=t.astype(np.int32),
            accepting=a.astype(bool),
            initial=np.int32(init),
            fluents=fluents,
        )

    # ---------------------------------------------------------------- properties
    @property
    def n_states(self) -> int:
        return int(np.shape(self.transitions)[0])

    @property
    def n_symbols(self) -> int:
        return int(np.shape(self.transitions)[1])

    def numpy(self) -> DFA:
        """The same DFA with numpy tables (host copy)."""
        return DFA(
            transitions=np.asarray(self.transitions, dtype=np.int32),
            accepting=np.asarray(self.accepting, dtype=bool),
            initial=np.int32(np.asarray(self.initial)),
            fluents=self.fluents,
        )

    def jax(self) -> DFA:
        """The same DFA with jax device tables."""
        return DFA(
            transitions=jnp.asarray(self.transitions, dtype=jnp.int32),
            accepting=jnp.asarray(self.accepting, dtype=bool),
            initial=jnp.asarray(self.initial, dtype=jnp.int32),
            fluents=self.fluents,
        )

    # ---------------------------------------------------------------- device (jittable)
    def step(self, q: jax.Array, s: jax.Array) -> jax.Array:
        """``int32[...]`` successor states: ``transitions[q, s]`` (one gather; broadcasts)."""
        return jnp.asarray(self.transitions)[q, s]

    def is_accepting(self, q: jax.Array) -> jax.Array:
        """``bool[...]``: whether each state in ``q`` is accepting."""
        return jnp.asarray(self.accepting)[q]

    def run(self, symbols: jax.Array, length: jax.Array | None = None) -> jax.Array:
        """Final state after reading ``symbols`` (``int32[T]``) from the initial state.

        With ``length`` (``int32[]``), only the first ``length`` symbols are read (padding
        after them is ignored), so ragged traces can be batched with ``vmap``.
        Returns ``int32[]``.
        """
        return self.trajectory(symbols, length)[-1] if symbols.shape[0] else jnp.asarray(
            self.initial, jnp.int32
        )

    def trajectory(self, symbols: jax.Array, length: jax.Array | None = None) -> jax.Array:
        """States after each symbol, ``int32[T]`` (entry ``t`` is the state after ``t+1``
        symbols; with ``length``, entries past it repeat the state at ``length``)."""
        symbols = jnp.asarray(symbols, jnp.int32)
        table = jnp.asarray(self.transitions)
        steps = jnp.arange(symbols.shape[0])
        limit = symbols.shape[0] if length is None else length

        def body(q, ts):
            t, s = ts
            q_next = jnp.where(t < limit, table[q, s], q)
            return q_next, q_next

        _, qs = jax.lax.scan(body, jnp.asarray(self.initial, jnp.int32), (steps, symbols))
        return qs

    # ---------------------------------------------------------------- host helpers
    def run_host(self, trace: Trace) -> int:
        """Final state (host ``int``) after reading a trace of fluent sets or symbols."""
        t = np.asarray(self.transitions)
        q = int(np.asarray(self.initial))
        for s in encode_trace(trace, self.fluents):
            q = int(t[q, s])
        return q

    def accepts(self, trace: Trace) -> bool:
        """Whether the DFA accepts a trace (a sequence of fluent-name sets or int symbols)."""
        return bool(np.asarray(self.accepting)[self.run_host(trace)])

    def accepts_batch(self, traces: Sequence[Trace]) -> np.ndarray:
        """``bool[N]``: acceptance of many traces, one vectorised table walk over padded
        symbol arrays (host numpy)."""
        enc = [encode_trace(tr, self.fluents) for tr in traces]
        return accepts_symbols(self, enc)

    # ---------------------------------------------------------------- serialisation
    def to_dict(self) -> dict:
        d = self.numpy()
        return {
            "format": "rbil_jax.dfa/1",
            "fluents": list(d.fluents),
            "initial": int(d.initial),
            "accepting": [bool(x) for x in d.accepting],
            "transitions": d.transitions.tolist(),
        }

    def to_json(self, path: str | None = None, indent: int | None = None) -> str:
        """JSON text of the DFA; with ``path``, also written atomically to that file."""
        text = json.dumps(self.to_dict(), indent=indent)
        if path is not None:
            from rbil_jax.io import atomic_write_text

            atomic_write_text(path, text)
        return text

    @classmethod
    def from_dict(cls, d: Any) -> DFA:
        if not isinstance(d, dict):
            raise ValueError(f"a DFA must be a JSON object, got {type(d).__name__}")
        missing = [k for k in ("fluents", "initial", "accepting", "transitions") if k not in d]
        if missing:
            raise ValueError(f"DFA JSON is missing keys: {missing}")
        fluents = d["fluents"]
        if not isinstance(fluents, list) or not all(isinstance(f, str) for f in fluents):
            raise ValueError("DFA JSON 'fluents' must be a list of strings")
        tr = d["transitions"]
        if not isinstance(tr, list) or not tr or not all(isinstance(r, list) for r in tr):
            raise ValueError("DFA JSON 'transitions' must be a non-empty list of lists")
        widths = {len(r) for r in tr}
        if len(widths) != 1:
            raise ValueError(f"DFA JSON 'transitions' rows have different lengths: {widths}")
        if not all(isinstance(x, int) and not isinstance(x, bool) for r in tr for x in r):
            raise ValueError("DFA JSON 'transitions' entries must be integers")
        acc = d["accepting"]
        if not isinstance(acc, list) or not all(isinstance(x, bool) for x in acc):
            raise ValueError("DFA JSON 'accepting' must be a list of booleans")
        init = d["initial"]
        if not isinstance(init, int) or isinstance(init, bool):
            raise ValueError("DFA JSON 'initial' must be an integer")
        big = [x for r in tr for x in r if not -(2 ** 31) <= x < 2 ** 31]
        if big or not -(2 ** 31) <= init < 2 ** 31:
            raise ValueError(f"DFA JSON state {(big or [init])[0]} out of range")
        return cls.create(np.array(tr, dtype=np.int64), np.array(acc, dtype=bool), init, fluents)

    @classmethod
    def from_json(cls, text_or_path: str) -> DFA:
        """Parse a DFA from JSON text or from a file path; validated.

        Raises:
          ValueError: an unreadable, oversized, binary or non-strict JSON file
            (:func:`rbil_jax.io.read_json`), missing keys, bad shapes/dtypes/targets, duplicate
            or too many fluents.
        """
        from rbil_jax.io import parse_json, read_json

        if not isinstance(text_or_path, str):
            raise ValueError(f"a DFA's JSON text or path must be a string, got "
                             f"{type(text_or_path).__name__}")
        if text_or_path.lstrip().startswith("{"):
            try:
                d = parse_json(text_or_path, "the text")
            except ValueError as e:
                raise ValueError(f"invalid DFA JSON: {e}") from None
            return cls.from_dict(d)
        try:
            return cls.from_dict(read_json(text_or_path))
        except ValueError as e:
            raise ValueError(f"DFA file {text_or_path!r}: {e}") from None

    def to_dot(self, name: str = "dfa") -> str:
        """Graphviz DOT text; edge labels are minimised fluent formulas (``red & !blue``).

        Self-loops on the empty valuation alone (symbol 0, "nothing happened") are folded:
        not drawn, and the graph's note says so. Other self-loops are drawn.
        """
        return _to_dot(self.numpy(), name)

    def __repr__(self) -> str:  # concise; the default prints the whole table
        return (
            f"DFA(n_states={self.n_states}, fluents={self.fluents}, "
            f"accepting={np.flatnonzero(np.asarray(self.accepting)).tolist()}, "
            f"initial={int(np.asarray(self.initial))})"
        )


# --------------------------------------------------------------------------------------------
# batched host acceptance
# --------------------------------------------------------------------------------------------


def pad_symbols(traces: Sequence[Sequence[int]]) -> tuple[np.ndarray, np.ndarray]:
    """``(int32[N, T], int32[N])``: symbol traces padded with 0 to the longest, and their
    lengths, without a Python loop over the traces' symbols. The one padder: every batched
    walk over traces (here, in L*'s dataset oracle and in the learners) pads with it."""
    n = len(traces)
    lengths = np.fromiter(map(len, traces), dtype=np.int32, count=n)
    width = int(lengths.max()) if n else 0
    out = np.zeros((n, width), dtype=np.int32)
    total = int(lengths.sum(dtype=np.int64))
    if total:
        flat = np.fromiter(itertools.chain.from_iterable(traces), dtype=np.int32, count=total)
        rows = np.repeat(np.arange(n), lengths)
        starts = np.cumsum(lengths, dtype=np.int64) - lengths
        cols = np.arange(total) - np.repeat(starts, lengths)
        out[rows, cols] = flat
    return out, lengths


def walk_padded(
    table: np.ndarray, syms: np.ndarray, lengths: np.ndarray, initial: int = 0
) -> np.ndarray:
    """``int32[N]``: final states of padded traces on a transition table (host numpy).

    The one padded walk: one vectorised gather per time step, entries of ``syms`` past each
    trace's length are ignored.

    Args:
      table: ``int[Q, M]`` transition table (complete on the symbols that occur).
      syms: ``int[N, T]`` padded symbols (e.g. from :func:`pad_symbols`).
      lengths: ``int[N]`` trace lengths, at most ``T``.
      initial: the initial state.
    """
    table = np.asarray(table)
    q = np.full(np.shape(syms)[0], int(initial), dtype=np.int32)
    for t in range(np.shape(syms)[1]):
        q = np.where(t < lengths, table[q, syms[:, t]], q)
    return q


def final_states(dfa: DFA, traces: Sequence[Sequence[int]]) -> np.ndarray:
    """``int32[N]``: final states of many symbol traces, a vectorised table walk (host)."""
    syms, lengths = pad_symbols(traces)
    return walk_padded(dfa.transitions, syms, lengths, int(np.asarray(dfa.initial)))


def accepts_padded(dfa: DFA, syms: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """``bool[N]``: acceptance of padded symbol traces (``int[N, T]``, ``int[N]``), host."""
    q = walk_padded(dfa.transitions, syms, lengths, int(np.asarray(dfa.initial)))
    return np.asarray(dfa.accepting)[q]


def accepts_symbols(dfa: DFA, traces: Sequence[Sequence[int]]) -> np.ndarray:
    """``bool[N]``: acceptance of many symbol traces (host, vectorised)."""
    return accepts_padded(dfa, *pad_symbols(traces))


# --------------------------------------------------------------------------------------------
# host algorithms
# --------------------------------------------------------------------------------------------


def reachable(dfa: DFA) -> np.ndarray:
    """``bool[Q]``: states reachable from the initial state."""
    t = np.asarray(dfa.transitions)
    seen = np.zeros(t.shape[0], bool)
    stack = [int(np.asarray(dfa.initial))]
    seen[stack[0]] = True
    while stack:
        q = stack.pop()
        for r in np.unique(t[q]):
            if not seen[r]:
                seen[r] = True
                stack.append(int(r))
    return seen


def canonical(dfa: DFA) -> DFA:
    """Drop unreachable states and renumber the rest in BFS order from the initial state
    (symbols in increasing order), so equal minimal DFAs have equal tables."""
    t = np.asarray(dfa.transitions)
    init = int(np.asarray(dfa.initial))
    order = {init: 0}
    queue = collections.deque([init])
    while queue:
        q = queue.popleft()
        for r in t[q]:
            r = int(r)
            if r not in order:
                order[r] = len(order)
                queue.append(r)
    old = np.array(sorted(order, key=order.get))
    remap = np.full(t.shape[0], -1, dtype=np.int64)
    remap[old] = np.arange(len(old))
    return DFA.create(remap[t[old]], np.asarray(dfa.accepting)[old], 0, dfa.fluents)


def minimize(dfa: DFA) -> DFA:
    """The minimal complete DFA of the same language (Hopcroft's partition refinement),
    unreachable states removed, states in canonical BFS order, initial state 0."""
    d = canonical(dfa)
    t = np.asarray(d.transitions)
    acc = np.asarray(d.accepting)
    n, m = t.shape
    # inverse transitions: inv[s][r] = list of q with t[q, s] == r
    inv = [[[] for _ in range(n)] for _ in range(m)]
    for q in range(n):
        for s in range(m):
            inv[s][t[q, s]].append(q)
    block_of = np.zeros(n, dtype=np.int64)
    blocks: list[set[int]] = []
    f = set(np.flatnonzero(acc).tolist())
    nf = set(range(n)) - f
    for b in (f, nf):
        if b:
            for q in b:
                block_of[q] = len(blocks)
            blocks.append(set(b))
    work = collections.deque()
    if len(blocks) == 2:
        work.append(0 if len(blocks[0]) <= len(blocks[1]) else 1)
    in_work = set(work)
    while work:
        a = work.popleft()
        in_work.discard(a)
        splitter = list(blocks[a])
        for s in range(m):
            pre = set()
            for r in splitter:
                pre.update(inv[s][r])
            if not pre:
                continue
            touched = collections.defaultdict(set)
            for q in pre:
                touched[block_of[q]].add(q)
            for b, inter in touched.items():
                if len(inter) == len(blocks[b]):
                    continue
                rest = blocks[b] - inter
                blocks[b] = rest
                new = len(blocks)
                blocks.append(inter)
                for q in inter:
                    block_of[q] = new
                if b in in_work:
                    work.append(new)
                    in_work.add(new)
                else:
                    small = new if len(inter) <= len(rest) else b
                    work.append(small)
                    in_work.add(small)
    reps = [min(b) for b in blocks]
    new_t = block_of[t[reps]]
    new_acc = acc[reps]
    return canonical(DFA.create(new_t, new_acc, int(block_of[0]), d.fluents))


def _align(a: DFA, b: DFA) -> DFA:
    """``b`` re-indexed to ``a``'s fluent order (same fluent set required)."""
    if a.fluents == b.fluents:
        return b
    if set(a.fluents) != set(b.fluents) or len(a.fluents) != len(b.fluents):
        raise ValueError(f"DFAs over different fluents: {a.fluents} vs {b.fluents}")
    perm = [b.fluents.index(f) for f in a.fluents]  # bit i of a -> bit perm[i] of b
    cols = np.zeros(1 << len(a.fluents), dtype=np.int64)
    for s in range(len(cols)):
        cols[s] = sum(1 << perm[i] for i in range(len(perm)) if (s >> i) & 1)
    return DFA.create(np.asarray(b.transitions)[:, cols], b.accepting, int(b.initial), a.fluents)


def product(a: DFA, b: DFA, op: str = "and") -> DFA:
    """Reachable product DFA; acceptance combined with ``op`` in ``and | or | xor | diff``
    (``diff`` = in ``a`` and not in ``b``). ``b`` may list the same fluents in another order."""
    ops = {
        "and": np.logical_and,
        "or": np.logical_or,
        "xor": np.logical_xor,
        "diff": lambda x, y: np.logical_and(x, np.logical_not(y)),
    }
    if op not in ops:
        raise ValueError(f"unknown product op {op!r}; valid: {sorted(ops)}")
    b = _align(a, b)
    ta, tb = np.asarray(a.transitions), np.asarray(b.transitions)
    m = ta.shape[1]
    start = (int(a.initial), int(b.initial))
    index = {start: 0}
    pairs = [start]
    rows = []
    i = 0
    while i < len(pairs):
        p, q = pairs[i]
        row = []
        for s in range(m):
            nxt = (int(ta[p, s]), int(tb[q, s]))
            if nxt not in index:
                index[nxt] = len(pairs)
                pairs.append(nxt)
            row.append(index[nxt])
        rows.append(row)
        i += 1
    pa = np.array([p for p, _ in pairs])
    pb = np.array([q for _, q in pairs])
    acc = ops[op](np.asarray(a.accepting)[pa], np.asarray(b.accepting)[pb])
    return DFA.create(np.array(rows), acc, 0, a.fluents)


def intersection(a: DFA, b: DFA) -> DFA:
    """Minimal DFA of ``L(a) ∩ L(b)``."""
    return minimize(product(a, b, "and"))


def union(a: DFA, b: DFA) -> DFA:
    """Minimal DFA of ``L(a) ∪ L(b)``."""
    return minimize(product(a, b, "or"))


def complement(a: DFA) -> DFA:
    """DFA of the complement language (same table, acceptance flipped)."""
    a = a.numpy()
    return DFA.create(a.transitions, ~np.asarray(a.accepting), int(a.initial), a.fluents)


def equivalent(
    a: DFA, b: DFA, symbols: Iterable[int] | None = None
) -> tuple[bool, list[frozenset[str]] | None]:
    """Language equivalence by BFS over the product.

    With ``symbols`` (symbols of ``a``'s fluent order), only words over those symbols are
    compared: e.g. the valuations an environment can actually produce.

    Returns ``(True, None)`` or ``(False, trace)`` where ``trace`` is a shortest word on which
    they differ, as a list of fluent-name sets (ties broken by the smallest symbols first).
    """
    b = _align(a, b)
    alphabet = range(np.shape(a.transitions)[1]) if symbols is None else sorted(set(symbols))
    ta, tb = np.asarray(a.transitions), np.asarray(b.transitions)
    fa, fb = np.asarray(a.accepting), np.asarray(b.accepting)
    start = (int(a.initial), int(b.initial))
    parent: dict[tuple[int, int], tuple[tuple[int, int], int] | None] = {start: None}
    queue = collections.deque([start])
    while queue:
        p, q = queue.popleft()
        if fa[p] != fb[q]:
            word = []
            node = (p, q)
            while parent[node] is not None:
                node, s = parent[node]
                word.append(s)
            return False, [valuation(s, a.fluents) for s in reversed(word)]
        for s in alphabet:
            nxt = (int(ta[p, s]), int(tb[q, s]))
            if nxt not in parent:
                parent[nxt] = ((p, q), s)
                queue.append(nxt)
    return True, None


def distance_to_accept(dfa: DFA, symbols: Sequence[int] | None = None) -> np.ndarray:
    """``int32[Q]``: the fewest symbols from each state to an accepting state (0 on accepting
    states); ``-1`` marks sinks, states from which no accepting state can be reached.

    ``symbols``: only these symbols (columns of ``dfa.transitions``) are read, e.g. the
    symbols an environment can emit (one fluent at a time); default all."""
    t = np.asarray(dfa.transitions)
    if symbols is not None:
        t = t[:, np.asarray(list(symbols), np.int64)]
    return table_distance_to_accept(t, np.asarray(dfa.accepting))


def table_distance_to_accept(transitions: np.ndarray, accepting: np.ndarray) -> np.ndarray:
    """:func:`distance_to_accept` of a bare table: ``transitions`` int[Q, m] (every entry a
    state), ``accepting`` bool[Q]; returns ``int32[Q]``, ``-1`` for sinks."""
    t = np.asarray(transitions)
    n = t.shape[0]
    preds = [set() for _ in range(n)]
    for q in range(n):
        for r in t[q]:
            preds[int(r)].add(q)
    dist = np.full(n, -1, dtype=np.int32)
    queue = collections.deque(np.flatnonzero(np.asarray(accepting)).tolist())
    for q in queue:
        dist[q] = 0
    while queue:
        r = queue.popleft()
        for q in preds[r]:
            if dist[q] < 0:
                dist[q] = dist[r] + 1
                queue.append(q)
    return dist


def is_sink(dfa: DFA) -> np.ndarray:
    """``bool[Q]``: rejecting sinks, i.e. states from which no accepting state is reachable."""
    return distance_to_accept(dfa) < 0


def ignore_failures(dfa: DFA) -> DFA:
    """The same table, except that a step from a live state into a rejecting sink stays in
    that state: a run "carries on as if the failing step had not happened".

    Same states, acceptance and initial state as ``dfa`` (so a bolt's one-hot of it has the
    same size); the sinks stay in the table, unreachable from the initial state unless it is
    itself a sink. Used to collect traces where an agent that made a wrong step still goes
    on to do the task (:class:`rbil_jax.pipeline.ImitationConfig` ``trace_stop="recover"``).
    """
    a = dfa.numpy()
    t = np.asarray(a.transitions)
    sink = is_sink(a)
    stay = np.broadcast_to(np.arange(t.shape[0])[:, None], t.shape)
    t = np.where(sink[t] & ~sink[:, None], stay, t)
    return DFA.create(t, np.asarray(a.accepting), int(a.initial), a.fluents)


def stop_at_accept(dfa: DFA) -> DFA:
    """The same table with every accepting state made absorbing: the language of words
    judged at their first acceptance, which is all a bolt that ends the episode there
    (``terminate_on="accept"``) can tell apart. Two DFAs whose ``stop_at_accept`` are
    equivalent pay a learner on exactly the same episodes."""
    a = dfa.numpy()
    t = np.array(a.transitions)
    acc = np.asarray(a.accepting, bool)
    t[acc] = np.flatnonzero(acc)[:, None]
    return DFA.create(t, acc, int(a.initial), a.fluents)


def random_dfa(
    rng: np.random.Generator, n_states: int, fluents: Sequence[str], p_accept: float = 0.5
) -> DFA:
    """A random complete DFA (uniform targets), at least one accepting state; not minimised."""
    t = rng.integers(0, n_states, size=(n_states, 1 << len(fluents)))
    acc = rng.random(n_states) < p_accept
    if not acc.any():
        acc[rng.integers(n_states)] = True
    return DFA.create(t, acc, 0, fluents)


# --------------------------------------------------------------------------------------------
# DOT rendering
# --------------------------------------------------------------------------------------------


def _prime_implicants(minterms: set[int], k: int) -> list[tuple[int, int]]:
    """Quine–McCluskey prime implicants of ``minterms`` over ``k`` bits as (value, care-mask)."""
    full = (1 << k) - 1
    current = {(m, full) for m in minterms}
    primes = set()
    while current:
        merged = set()
        used = set()
        items = sorted(current)
        by_mask = collections.defaultdict(list)
        for v, mask in items:
            by_mask[mask].append(v)
        for mask, vals in by_mask.items():
            vs = set(vals)
            for v in vals:
                for i in range(k):
                    bit = 1 << i
                    if mask & bit and not v & bit and (v | bit) in vs:
                        merged.add((v, mask & ~bit))
                        used.add((v, mask))
                        used.add((v | bit, mask))
        primes |= current - used
        current = merged
    return sorted(primes)


def formula_of_symbols(symbols: Iterable[int], fluents: Sequence[str]) -> str:
    """A short DNF (``a & !b | c``) true exactly on the given symbols; ``true``/``false`` for
    all/none. Prime implicants by Quine–McCluskey, cover chosen greedily."""
    k = len(fluents)
    ms = set(int(s) for s in symbols)
    if not ms:
        return "false"
    if len(ms) == 1 << k:
        return "true"
    primes = _prime_implicants(ms, k)
    uncovered = set(ms)
    chosen = []

    def covers(p, m):
        v, mask = p
        return (m & mask) == (v & mask)

    while uncovered:
        best = max(
            primes,
            key=lambda p: (sum(covers(p, m) for m in uncovered), -bin(p[1]).count("1")),
        )
        chosen.append(best)
        uncovered = {m for m in uncovered if not covers(best, m)}
    terms = []
    for v, mask in chosen:
        lits = [(f if (v >> i) & 1 else f"!{f}") for i, f in enumerate(fluents) if (mask >> i) & 1]
        terms.append(" & ".join(lits) if lits else "true")
    return " | ".join(terms)


def _to_dot(dfa: DFA, name: str) -> str:
    t = dfa.transitions
    acc = dfa.accepting
    lines = [f"digraph {json.dumps(name)} {{", "  rankdir=LR;", '  node [shape=circle];']
    lines.append('  __start [shape=point, label=""];')
    folded = False
    for q in range(t.shape[0]):
        shape = "doublecircle" if acc[q] else "circle"
        lines.append(f'  {q} [shape={shape}, label="{q}"];')
    lines.append(f"  __start -> {int(dfa.initial)};")
    for q in range(t.shape[0]):
        by_target = collections.defaultdict(list)
        for s, r in enumerate(t[q]):
            by_target[int(r)].append(s)
        for r, syms in sorted(by_target.items()):
            if r == q and syms == [0]:
                folded = True
                continue
            label = formula_of_symbols(syms, dfa.fluents)
            lines.append(f"  {q} -> {r} [label={json.dumps(label)}];")
    if folded:
        lines.append('  labelloc="b"; label="self-loops on the empty valuation not drawn";')
    lines.append("}")
    return "\n".join(lines) + "\n"

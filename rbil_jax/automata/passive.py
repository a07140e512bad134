"""Passive DFA learners: RPNI, EDSM (state merging on the prefix tree) and exact SAT identification.

All learners work on *local* alphabets: words are tuples of ints in ``[0, m)`` (the caller maps
data symbols to local indices, see :mod:`rbil_jax.automata.learn`). Each returns a partial DFA
``(transitions int32[n, m] with -1 for undefined, accepting bool[n], info dict)`` with initial
state 0 that is consistent with every labelled word.

* ``rpni``: Oncina & García (1992) in the red-blue framework: the shortlex-smallest blue state is
  merged into the first red state it is compatible with, else promoted.
* ``edsm``: evidence-driven state merging (Lang, Pearlmutter & Price 1998): the red-blue pair
  whose merge matches the most labels is merged; a blue state that merges with no red state
  is promoted first.
* ``sat``: Heule & Verwer (2010): colour the APTA with ``n`` colours, for increasing ``n`` from
  the size of a clique of pairwise incompatible APTA states (which get fixed colours: symmetry
  breaking); the first satisfiable ``n`` is the minimum size of a complete DFA over the local
  alphabet consistent with the data.

A merge folds the blue state's subtree (a tree: nothing has been merged into it yet) into the
red state, in place, with an undo log; a failed or trial merge is undone, never copied.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from rbil_jax.automata.dfa import pad_symbols, table_distance_to_accept

Word = tuple[int, ...]


# --------------------------------------------------------------------------------------------
# prefix tree acceptor
# --------------------------------------------------------------------------------------------


@dataclass
class APTA:
    """Augmented prefix tree acceptor; nodes are numbered in shortlex order of their words.

    Attributes:
      delta: ``int32[N, m]`` child on each symbol, ``-1`` for none.
      label: ``int8[N]``: 1 accepted, 0 rejected, -1 unlabelled (or, with counts, a tie).
      parent: ``int32[N]`` parent node (``-1`` for the root); parent_sym: ``int32[N]`` symbol.
      counts: ``int64[N, 2]`` or ``None``: how often each node's word is labelled positive
        and negative (:func:`build_apta_counts`; ``label`` is then the majority).
    """

    delta: np.ndarray
    label: np.ndarray
    parent: np.ndarray
    parent_sym: np.ndarray
    counts: np.ndarray | None = None

    @property
    def n_nodes(self) -> int:
        return int(self.delta.shape[0])

    @property
    def n_symbols(self) -> int:
        return int(self.delta.shape[1])


def build_apta(words: Sequence[Word], labels: Sequence[bool], n_symbols: int) -> APTA:
    """The APTA of labelled words over ``[0, n_symbols)``, nodes in shortlex order (BFS,
    symbols ascending). Duplicate words (with the same label) are allowed; the input order
    does not matter. See :func:`build_apta_padded` for the algorithm.

    Raises:
      ValueError: a word labelled both ways, or a symbol out of range.
    """
    syms, lengths = pad_symbols(words)
    return build_apta_padded(syms, lengths, np.asarray(labels, dtype=bool), n_symbols)


def _prefix_tree(
    syms: np.ndarray, lengths: np.ndarray, m: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(parent int64[V], parent_sym int64[V], end int64[N])``: the prefix tree of padded
    words in shortlex node order, and the node of each whole word (see
    :func:`build_apta_padded`)."""
    syms = np.asarray(syms, dtype=np.int64)
    lengths = np.asarray(lengths, dtype=np.int64)
    n_words = lengths.size
    width = int(lengths.max()) if n_words else 0
    if width:
        valid = np.arange(width)[None, :] < lengths[:, None]
        bad = valid & ((syms[:, :width] < 0) | (syms[:, :width] >= m))
        if bad.any():
            i, j = np.argwhere(bad)[0]
            raise ValueError(f"symbol {int(syms[i, j])} out of range [0, {m})")
    node = np.zeros(n_words, dtype=np.int64)  # node of each word's prefix of length d
    parents = [np.full(1, -1, dtype=np.int64)]
    psyms = [np.full(1, -1, dtype=np.int64)]
    n_nodes = 1
    end = np.zeros(n_words, dtype=np.int64)  # node of each whole word
    active = np.arange(n_words)
    for d in range(width):
        active = active[lengths[active] > d]
        if not active.size:
            break
        keys, inv = np.unique(node[active] * m + syms[active, d], return_inverse=True)
        parents.append(keys // m)
        psyms.append(keys % m)
        node[active] = n_nodes + inv.reshape(-1)
        n_nodes += keys.size
        done = active[lengths[active] == d + 1]
        end[done] = node[done]
    return np.concatenate(parents), np.concatenate(psyms), end


def build_apta_counts(
    syms: np.ndarray, lengths: np.ndarray, counts: np.ndarray, n_symbols: int
) -> APTA:
    """The APTA of padded words whose labels may conflict: node ``v`` counts how often its
    word is labelled positive and negative (``counts`` of the words that end there, summed);
    ``label`` is the majority label (-1 for a tie or no label). Same node order as
    :func:`build_apta_padded`.

    Args:
      syms, lengths: padded words ``int[N, L]``, ``int[N]`` (a word may repeat).
      counts: ``int[N, 2]``: each word's (times positive, times negative), non-negative.

    Raises:
      ValueError: counts of the wrong shape or negative, a symbol out of range.
    """
    n_words = np.size(lengths)
    c = np.asarray(counts)
    if c.shape != (n_words, 2) or (c.size and not np.issubdtype(c.dtype, np.integer)):
        raise ValueError(f"counts must be int[{n_words}, 2], got {c.dtype}{list(c.shape)}")
    if (c < 0).any():
        raise ValueError("counts must be non-negative")
    parent, psym, end = _prefix_tree(syms, lengths, int(n_symbols))
    n_nodes = parent.size
    node_counts = np.zeros((n_nodes, 2), np.int64)
    np.add.at(node_counts, end, c.astype(np.int64))
    p, q = node_counts[:, 0], node_counts[:, 1]
    label = np.where(p > q, 1, np.where(q > p, 0, -1)).astype(np.int8)
    delta = np.full((n_nodes, int(n_symbols)), -1, dtype=np.int32)
    kids = np.arange(1, n_nodes)
    delta[parent[kids], psym[kids]] = kids
    return APTA(delta, label, parent.astype(np.int32), psym.astype(np.int32), node_counts)


def build_apta_padded(
    syms: np.ndarray, lengths: np.ndarray, labels: np.ndarray, n_symbols: int
) -> APTA:
    """The APTA of padded words ``syms`` (``int[N, L]``, entries past ``lengths[i]`` ignored)
    with ``labels`` (``bool[N]``), built level by level with numpy: at depth ``d`` the nodes
    are the distinct keys ``parent * m + symbol`` of the words longer than ``d``; as the
    parents are already numbered in shortlex order, sorting the keys (``np.unique``) numbers
    the new level in shortlex order too.

    Raises:
      ValueError: a word labelled both ways, or a symbol out of range.
    """
    m = int(n_symbols)
    labels = np.asarray(labels, dtype=bool)
    if labels.shape != (np.size(lengths),):
        raise ValueError(f"{labels.size} labels for {np.size(lengths)} words")
    parent, psym, end = _prefix_tree(syms, lengths, m)
    n_nodes = parent.size
    label = np.full(n_nodes, -1, dtype=np.int8)
    label[end[labels]] = 1
    neg = end[~labels]
    clash = neg[label[neg] == 1]
    if clash.size:
        v = int(clash[0])
        w = []
        while v > 0:
            w.append(int(psym[v]))
            v = int(parent[v])
        raise ValueError(f"word {w[::-1]} is labelled both positive and negative")
    label[neg] = 0
    delta = np.full((n_nodes, m), -1, dtype=np.int32)
    kids = np.arange(1, n_nodes)
    delta[parent[kids], psym[kids]] = kids
    return APTA(delta, label, parent.astype(np.int32), psym.astype(np.int32))


# --------------------------------------------------------------------------------------------
# in-place merging with an undo log
# --------------------------------------------------------------------------------------------


class _Merger:
    """The hypothesis under construction: the APTA's table as a list of row lists and its
    labels as a list (fast scalar access in Python), modified in place by merges.

    The hypothesis is the quotient of the APTA by a partition; each block is stored at one of
    its nodes, and ``rep[v]`` is the smallest APTA node (shortlex-first word) of the block
    stored at ``v``: the block's name, independent of the order in which a fold visits pairs.

    A blue state is the root of a tree (nothing has been merged into it) with exactly one live
    incoming edge, from a red state; a merge redirects that edge to the red state and folds
    the tree in. The fold only writes entries that were ``-1`` (a transition or a label of a
    red-side state) and lowers ``rep`` entries, so the undo log is the written positions plus
    the redirected edge.
    """

    def __init__(self, apta: APTA) -> None:
        self.m = apta.n_symbols
        self.rows: list[list[int]] = apta.delta.tolist()
        # the defined transitions of each node, (symbol, target): sparse rows to iterate over
        self.kids: list[list[tuple[int, int]]] = [
            [(a, c) for a, c in enumerate(row) if c >= 0] for row in self.rows
        ]
        self.label: list[int] = apta.label.tolist()
        self.rep: list[int] = list(range(apta.n_nodes))
        self.dlog: list[tuple[list[int], int, list[tuple[int, int]]]] = []
        self.llog: list[int] = []
        self.rlog: list[tuple[int, int]] = []
        self.edge: tuple[int, int, int, int] | None = None

    def merge(self, r: int, b: int, edge: tuple[int, int]) -> int:
        """Merge blue ``b``, entered by the transition ``edge = (state, symbol)``, into red
        ``r`` and fold; the evidence score (labels that agree), or ``-1`` (and nothing
        changed) when the merge is inconsistent."""
        rows, kids, lab, rep = self.rows, self.kids, self.label, self.rep
        dlog, llog, rlog = self.dlog, self.llog, self.rlog
        self.commit()
        pr, pa = edge
        kp = kids[pr]
        j = kp.index((pa, b))
        self.edge = (pr, pa, b, j)
        rows[pr][pa] = r
        kp[j] = (pa, r)
        stack = [(r, b)]
        pop, push = stack.pop, stack.append
        score = 0
        while stack:
            q, t = pop()
            lt = lab[t]
            if lt >= 0:
                lq = lab[q]
                if lq < 0:
                    llog.append(q)
                    lab[q] = lt
                elif lq != lt:
                    self.undo()
                    return -1
                else:
                    score += 1
            rt = rep[t]
            if rt < rep[q]:
                rlog.append((q, rep[q]))
                rep[q] = rt
            rq = rows[q]
            for a, c in kids[t]:
                e = rq[a]
                if e < 0:
                    kq = kids[q]
                    dlog.append((rq, a, kq))
                    rq[a] = c
                    kq.append((a, c))
                else:
                    push((e, c))
        return score

    def undo(self) -> None:
        """Undo the last merge (not possible after :meth:`commit`)."""
        for row, a, kq in reversed(self.dlog):
            row[a] = -1
            kq.pop()
        lab, rep = self.label, self.rep
        for q in self.llog:
            lab[q] = -1
        for q, old in reversed(self.rlog):
            rep[q] = old
        if self.edge is not None:
            pr, pa, b, j = self.edge
            self.rows[pr][pa] = b
            self.kids[pr][j] = (pa, b)
        self.commit()

    def commit(self) -> None:
        self.dlog.clear()
        self.llog.clear()
        self.rlog.clear()
        self.edge = None

    def blues(self, red: list[int], red_set: set[int]) -> dict[int, tuple[int, int]]:
        """The blue states (the nodes storing them), each with its incoming transition
        ``(red state, symbol)``; order them by ``rep``."""
        kids = self.kids
        out: dict[int, tuple[int, int]] = {}
        for r in red:
            for a, c in kids[r]:
                if c not in red_set:
                    out[c] = (r, a)
        return out

    def result(self, red: list[int]) -> tuple[np.ndarray, np.ndarray]:
        index = np.full(len(self.label) + 1, -1, dtype=np.int32)
        index[red] = np.arange(len(red))
        sub = np.array([self.rows[r] for r in red], dtype=np.int64).reshape(len(red), self.m)
        table = index[sub]  # -1 (undefined) picks the extra -1 entry
        acc = np.asarray(self.label, dtype=np.int8)[red] == 1
        return table, acc


def _dead(mg: _Merger, b: int, red_set: set[int], sink: int) -> bool:
    """Whether no positive label is reachable from blue ``b`` in ``mg``'s hypothesis without
    passing a red state other than ``sink`` (folds may have written labels and transitions
    into a blue block, so the APTA's own subtree does not tell)."""
    stack, seen = [b], {b}
    while stack:
        v = stack.pop()
        if mg.label[v] == 1:
            return False
        for _, c in mg.kids[v]:
            if c == sink or c in seen:
                continue
            if c in red_set:
                return False
            seen.add(c)
            stack.append(c)
    return True


def _add_sink(mg: _Merger) -> int:
    """Append a rejecting state that loops on every symbol to ``mg``; its node."""
    s = len(mg.label)
    mg.rows.append([s] * mg.m)
    mg.kids.append([(a, s) for a in range(mg.m)])
    mg.label.append(0)
    mg.rep.append(s)
    return s


def rpni(apta: APTA, sinks: bool = False) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
    """RPNI (red-blue). Returns ``(int32[n, m] with -1 undefined, bool[n], info)``.

    With ``sinks``, a blue state from which the hypothesis reaches no positive label (but
    through the sink) is merged into a rejecting sink state (the last row, looping on every
    symbol) before any red state is tried: a prefix that no trace continues to acceptance
    fails for good, instead of being folded into whatever state it is consistent with (e.g.
    "the wrong half first" into the initial state, when no trace shows the wrong half and
    then the task). The result is still consistent with every trace.
    """
    mg = _Merger(apta)
    lab, rep = mg.label, mg.rep
    red, red_set = [0], {0}
    sink = -1
    if sinks:
        sink = _add_sink(mg)
        red_set.add(sink)  # a state, never blue; tried for no merge but the dead blues'
    attempts = 0
    while True:
        blue = mg.blues(red, red_set)
        if not blue:
            break
        b = min(blue, key=rep.__getitem__)  # the blue block with the shortlex-first word
        i = blue[b]
        if sinks and _dead(mg, b, red_set, sink):
            attempts += 1
            if mg.merge(sink, b, i) < 0:  # no positive label reachable: cannot happen
                raise AssertionError("a block without positives conflicts with the sink")
            mg.commit()
            continue
        lb = lab[b]
        for r in red:
            attempts += 1
            if lb >= 0 and lab[r] >= 0 and lab[r] != lb:  # fails at once: skip the set-up
                continue
            if mg.merge(r, b, i) >= 0:
                mg.commit()
                break
        else:
            red.append(b)
            red_set.add(b)
    if sinks and any(c == sink for r in red for _, c in mg.kids[r]):
        red.append(sink)
    table, acc = mg.result(red)
    return table, acc, {"merge_attempts": attempts, "apta_nodes": apta.n_nodes}


def blue_fringe(
    mg: Any, score: Callable[[int, int, int], float | None], commit: Callable[[], None]
) -> tuple[list[int], int, int]:
    """The blue-fringe loop of EDSM over a merger ``mg`` (``blues``, ``merge``, ``rep``).

    Blue blocks in shortlex order of their words; for each, every red block is tried with
    ``score(red, blue, symbol)`` (tries the merge, leaves the merger as it was, returns the
    merge's score or ``None`` when the merge is not allowed). A blue block no red one may take
    is promoted to red; when every blue block has a merge, the best-scoring one is done and
    ``commit()`` keeps it.

    Returns:
      ``(red blocks, merge attempts, merges)``.
    """
    red, red_set = [0], {0}
    attempts = merges = 0
    while True:
        blue = mg.blues(red, red_set)
        if not blue:
            return red, attempts, merges
        best: tuple[float, int, int, int] | None = None
        promote = None
        for b, i in sorted(blue.items(), key=lambda bi: mg.rep[bi[0]]):
            ok = False
            for r in red:
                attempts += 1
                s = score(r, b, i)
                if s is not None:
                    ok = True
                    if best is None or s > best[0]:
                        best = (s, r, b, i)
            if not ok:
                promote = b
                break
        if promote is not None:
            red.append(promote)
            red_set.add(promote)
            continue
        assert best is not None
        mg.merge(best[1], best[2], best[3])
        commit()
        merges += 1


def edsm(apta: APTA) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
    """Blue-fringe EDSM. Returns ``(int32[n, m] with -1 undefined, bool[n], info)``."""
    mg = _Merger(apta)

    def score(r: int, b: int, i: int) -> float | None:
        s = mg.merge(r, b, i)  # a failed merge rolls itself back
        if s < 0:
            return None
        mg.undo()
        return s

    red, attempts, _ = blue_fringe(mg, score, mg.commit)
    table, acc = mg.result(red)
    return table, acc, {"merge_attempts": attempts, "apta_nodes": apta.n_nodes}


# --------------------------------------------------------------------------------------------
# sinks after a learner: ties go to a rejecting sink
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SinkTies:
    """What :func:`sink_ties` returns: ``table`` int32[n + 1, m] (row ``n`` the appended
    rejecting sink, looping on every symbol), ``accepting`` bool[n + 1], ``redirected`` (the
    transitions some trace takes that were sent to the sink, ``(state, symbol)`` in the order
    decided), ``untaken`` (how many transitions no trace takes were sent there) and the label
    weight the DFA overrules before and after (``cost_before``, ``cost``: never higher)."""

    table: np.ndarray
    accepting: np.ndarray
    redirected: list[tuple[int, int]]
    untaken: int
    cost_before: int
    cost: int


def _levels(apta: APTA) -> list[tuple[int, int]]:
    """The node ranges ``[a, b)`` of the APTA's depths 0, 1, ... (shortlex order numbers the
    nodes level by level, and the parents are non-decreasing in node order)."""
    out = [(0, 1)]
    while True:
        lo, hi = out[-1]
        a, b = (int(i) for i in np.searchsorted(apta.parent, [lo, hi], side="left"))
        if a >= b:
            return out
        out.append((a, b))


def _node_states(apta: APTA, table: np.ndarray, levels: list[tuple[int, int]]) -> np.ndarray:
    """``int64[N]``: the state of ``table`` each APTA node's word reaches from state 0."""
    st = np.zeros(apta.n_nodes, np.int64)
    for a, b in levels[1:]:
        st[a:b] = table[st[apta.parent[a:b]], apta.parent_sym[a:b]]
    return st


def _label_weights(apta: APTA) -> tuple[np.ndarray, np.ndarray]:
    """``(pos, neg)`` int64[N]: each node's positive and negative label weight."""
    if apta.counts is not None:
        return apta.counts[:, 0], apta.counts[:, 1]
    return (apta.label == 1).astype(np.int64), (apta.label == 0).astype(np.int64)


def sink_ties(apta: APTA, table: np.ndarray, accepting: np.ndarray) -> SinkTies:
    """Send to a rejecting sink every transition after which the traces are (best explained
    as) all negative: such a prefix fails for good, instead of going wherever the learner
    happened to put it.

    A learner's DFA is one of many that fit the data equally well. Where its transition
    ``q -a->`` carries only traces that end up negative (or positives it overrules anyway),
    leading to a sink fits them as well and says "nothing after this succeeds", as RPNI's
    ``sinks`` option does while merging. A transition no trace takes carries no evidence at
    all and goes to the sink too (a merging learner leaves it undefined, which ``learn_dfa``
    completes with the sink by default). The others are tried one at a time, in the shortlex
    order of the first APTA node that takes each (the node states recomputed after each
    change): one is redirected when the positive weight of the APTA subtrees entered through
    it is at most the weight the DFA overrules there; after a redirection every transition is
    tried again, so the result is a fixpoint (no transition some trace takes into a state that
    can still accept could go to the sink without overruling more). Those already into a
    state that cannot accept are left alone.

    Args:
      apta: the learner's APTA (with ``counts``: weighted labels; else its labels).
      table: ``int[n, m]``, the learner's table (``-1`` entries: to the sink); it must take
        every APTA edge to a state (the learners' tables do).
      accepting: ``bool[n]``.

    Returns:
      A :class:`SinkTies`. Its table gets right every label the input table got right (with
      exact labels: every trace).
    """
    n, m = np.shape(table)
    t = np.vstack([np.where(np.asarray(table) < 0, n, table), np.full((1, m), n)]).astype(np.int64)
    acc = np.append(np.asarray(accepting, bool), False)
    pos, neg = _label_weights(apta)
    levels = _levels(apta)
    kids = np.arange(1, apta.n_nodes)
    sym = apta.parent_sym[kids].astype(np.int64)
    taken = np.zeros((n + 1, m), bool)
    taken[_node_states(apta, t, levels)[apta.parent[kids]], sym] = True
    untaken = int((~taken[:n] & (t[:n] != n)).sum())
    t[~taken] = n
    tried = ~taken
    before, redirected = None, []
    while True:
        st = _node_states(apta, t, levels)
        over = np.where(acc[st], neg, pos)
        before = int(over.sum()) if before is None else before
        src = st[apta.parent[kids]]
        dead = table_distance_to_accept(t, acc) < 0
        open_ = ~tried[src, sym] & ~dead[t[src, sym]]
        if not open_.any():
            return SinkTies(t.astype(np.int32), acc, redirected, untaken, before,
                            int(over.sum()))
        q, a = int(src[np.argmax(open_)]), int(sym[np.argmax(open_)])
        tried[q, a] = True
        below = np.zeros(apta.n_nodes, bool)
        below[kids] = (src == q) & (sym == a)
        for lo, hi in levels[1:]:
            below[lo:hi] |= below[apta.parent[lo:hi]]
        if pos[below].sum() <= over[below].sum():
            t[q, a] = n
            redirected.append((q, a))
            tried = ~taken  # fewer traces now pass the others: each is tried again


# --------------------------------------------------------------------------------------------
# exact identification by SAT (Heule & Verwer 2010)
# --------------------------------------------------------------------------------------------


def conflict_clique(apta: APTA, max_candidates: int = 4000) -> list[int]:
    """A clique of pairwise incompatible APTA nodes, greedily in shortlex order, starting from
    the root and then from the first labelled node of the other label (best of the two)."""
    delta, label = apta.delta, apta.label
    cand = list(range(min(apta.n_nodes, max_candidates)))
    dl, ll = delta.tolist(), label.tolist()
    best: list[int] = []
    starts = [0] + [v for v in cand if ll[v] >= 0][:2]
    for s in dict.fromkeys(starts):
        clique = [s]
        for v in cand:
            if v != s and all(_incompatible_l(dl, ll, v, u) for u in clique):
                clique.append(v)
        if len(clique) > len(best):
            best = clique
    return best


def _incompatible_l(delta: list[list[int]], label: list[int], v: int, w: int) -> bool:
    stack = [(v, w)]
    while stack:
        p, q = stack.pop()
        lp, lq = label[p], label[q]
        if lp >= 0 and lq >= 0 and lp != lq:
            return True
        for cp, cq in zip(delta[p], delta[q], strict=True):
            if cp >= 0 and cq >= 0:
                stack.append((cp, cq))
    return False


def sat_variables(
    n_nodes: int, n: int, m: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The DIMACS variables of the colouring encoding: ``x int64[N, n]`` (node ``v`` has
    colour ``i``), ``z int64[n]`` (colour ``i`` accepts), ``y int64[m, n, n]`` (``i -a-> j``);
    numbered ``1 .. N*n + n + m*n*n`` in that order."""
    x = np.arange(n_nodes * n).reshape(n_nodes, n) + 1
    z = n_nodes * n + 1 + np.arange(n)
    y = (n_nodes * n + n + 1 + np.arange(m * n * n)).reshape(m, n, n)
    return x, z, y


def transition_clauses(apta: APTA, n: int, x: np.ndarray, y: np.ndarray) -> list[list[int]]:
    """The clauses that tie the colours to a complete deterministic transition table: a
    parent of colour ``i`` and its ``a``-child of colour ``j`` force ``y[a, i, j]`` (and
    back), at most and at least one target per ``(a, i)``."""
    m = apta.n_symbols
    out: list[list[int]] = []
    kids = np.flatnonzero(apta.parent >= 0)
    if kids.size:
        p = apta.parent[kids]
        a = apta.parent_sym[kids]
        # x[p, i] & x[c, j] -> y[a, i, j]
        lit_p = np.broadcast_to(-x[p][:, :, None], (kids.size, n, n))
        lit_c = np.broadcast_to(-x[kids][:, None, :], (kids.size, n, n))
        lit_y = y[a]
        out += np.stack([lit_p, lit_c, lit_y], -1).reshape(-1, 3).tolist()
        # redundant: y[a, i, j] & x[p, i] -> x[c, j]
        lit_cj = np.broadcast_to(x[kids][:, None, :], (kids.size, n, n))
        out += np.stack([-lit_y, lit_p, lit_cj], -1).reshape(-1, 3).tolist()
    if n > 1:
        i, j = np.triu_indices(n, 1)
        # at most one target per (a, i)
        amo = np.stack([-y[:, :, i], -y[:, :, j]], -1).reshape(-1, 2)
        out += amo.tolist()
    out += y.reshape(m * n, n).tolist()  # at least one target per (a, i): complete DFA
    return out


def _sat_clauses(apta: APTA, n: int, clique: list[int]) -> list[list[int]]:
    """CNF for "the APTA can be coloured with n colours" (lists of DIMACS literals)."""
    x, z, _y = sat_variables(apta.n_nodes, n, apta.n_symbols)
    out: list[list[int]] = []
    out += x.tolist()  # every node has a colour
    acc = np.flatnonzero(apta.label == 1)
    rej = np.flatnonzero(apta.label == 0)
    if acc.size:
        out += np.stack([-x[acc], np.broadcast_to(z, (acc.size, n))], -1).reshape(-1, 2).tolist()
    if rej.size:
        out += np.stack([-x[rej], np.broadcast_to(-z, (rej.size, n))], -1).reshape(-1, 2).tolist()
    out += transition_clauses(apta, n, x, _y)
    out += [[int(x[v, k])] for k, v in enumerate(clique[:n])]  # symmetry breaking
    return out


def decode_colouring(
    model: list[int], n_nodes: int, n: int, m: int
) -> tuple[np.ndarray, np.ndarray]:
    """``(int32[n, m], bool[n])``: the transition table and acceptance of a model of the
    colouring encoding, states renumbered so that the root's colour is state 0."""
    pos = np.zeros(n_nodes * n + n + m * n * n + 1, dtype=bool)
    lits = np.asarray(model)
    lits = lits[(lits > 0) & (lits < pos.size)]
    pos[lits] = True
    xv = pos[1 : n_nodes * n + 1].reshape(n_nodes, n)
    zv = pos[n_nodes * n + 1 : n_nodes * n + n + 1]
    yv = pos[n_nodes * n + n + 1 :].reshape(m, n, n)
    table = np.argmax(yv, axis=2).T.astype(np.int32)  # [n, m]
    init = int(np.argmax(xv[0]))
    order = [init] + [i for i in range(n) if i != init]
    remap = np.empty(n, dtype=np.int32)
    remap[order] = np.arange(n)
    return remap[table[order]], zv[order]


def sat_identify(
    apta: APTA,
    solver: str = "cadical153",
    max_states: int | None = None,
    clique: bool = True,
) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
    """Minimum-state complete DFA over the local alphabet consistent with the APTA.

    Returns ``(int32[n, m], bool[n], info)`` with info ``clique_size``, ``sat_calls``,
    ``sat_states``, ``solve_time_s``, ``encode_time_s``.

    Raises:
      ValueError: unknown ``solver``.
      RuntimeError: no consistent DFA with at most ``max_states`` states.
    """
    from pysat.solvers import Solver, SolverNames

    valid = sorted(
        n for names in vars(SolverNames).values() if isinstance(names, tuple | list) for n in names
    )
    if solver not in valid:
        raise ValueError(f"unknown SAT solver {solver!r}; valid: {valid}")
    N, m = apta.n_nodes, apta.n_symbols
    cq = conflict_clique(apta) if clique else []
    n = max(1, len(cq))
    calls = 0
    t_enc = t_solve = 0.0
    limit = max_states if max_states is not None else N
    while n <= limit:
        t0 = time.perf_counter()
        clauses = _sat_clauses(apta, n, cq)
        t1 = time.perf_counter()
        with Solver(name=solver, bootstrap_with=clauses) as s:
            calls += 1
            sat = s.solve()
            model = s.get_model() if sat else None
        t2 = time.perf_counter()
        t_enc += t1 - t0
        t_solve += t2 - t1
        if sat:
            table, acc = decode_colouring(model, N, n, m)
            info = {
                "clique_size": len(cq),
                "sat_calls": calls,
                "sat_states": n,
                "encode_time_s": t_enc,
                "solve_time_s": t_solve,
                "apta_nodes": N,
            }
            return table, acc, info
        n += 1
    raise RuntimeError(f"no DFA with at most {limit} states is consistent with the traces")

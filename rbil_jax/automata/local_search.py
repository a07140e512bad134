"""Local search for a DFA that fits noisy labels: MaxSAT's heuristic incumbent.

A DFA of ``n`` states over the APTA's ``m`` symbols is its transition table alone: each state
accepts by the majority of the labels its words carry (a tie or no label rejects), so it
overrules the rarer label, and its cost is the sum of those over the states, as in
:mod:`.maxsat`. The search moves one transition at a time.

The overruled count is flat almost everywhere (every state rejecting is a wide plateau), so the
descent follows a smoother objective, the labels' log-loss under the states' label frequencies,
``sum_q (P + N) H(P / (P + N))`` in nats, and keeps the table of lowest cost it meets:

* steepest descent: all ``n * m * (n - 1)`` one-transition neighbours are evaluated in one batch
  (the APTA's nodes are run through every neighbour's table level by level, then the labels
  are counted per state with one ``bincount``), and the best strictly better one is taken
  until none is;
* iterated: from ``starts`` random tables, each followed by ``kicks`` perturbations (``kick``
  random transitions redrawn, then descent) accepted when their objective is no worse.

:func:`mdl_local_search` runs it for ``n = 1, 2, ...`` and keeps the size of least
:func:`~rbil_jax.automata.maxsat.description_length`, stopping once ``patience`` sizes in a
row have not shortened it. Nothing here is optimal:
:func:`~rbil_jax.automata.maxsat.maxsat_identify` starts from this DFA's description length
and falls back on it when its time limit runs out.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from rbil_jax.automata.passive import APTA

#: positive and negative labels share one float64 sum as ``P * _SHIFT + N`` (exact while the
#: labels number fewer than ``_SHIFT``: ``P * _SHIFT + N < 2 ** 52``)
_SHIFT = float(2 ** 26)
#: the most (table, node) states one batch of :meth:`LabelTree.counts` holds
_BATCH = 1 << 22


@dataclass(frozen=True)
class Fit:
    """A table and how well it fits the labels.

    Attributes:
      table: ``int32[n, m]``, complete.
      accepting: ``bool[n]``: states with more positive than negative labels.
      cost: labels overruled (the rarer label summed over the states).
      loss: the descent's objective (log-loss, nats).
    """

    table: np.ndarray
    accepting: np.ndarray
    cost: int
    loss: float


class LabelTree:
    """The APTA as levels of nodes, to run many tables over it at once.

    Args:
      apta: an APTA with counts (:func:`~rbil_jax.automata.passive.build_apta_counts`).
    """

    def __init__(self, apta: APTA) -> None:
        if apta.counts is None:
            raise ValueError("local search needs an APTA with counts (build_apta_counts)")
        depth = np.zeros(apta.n_nodes, np.int64)
        for v in range(1, apta.n_nodes):  # children come after their parents
            depth[v] = depth[apta.parent[v]] + 1
        self.levels = [np.flatnonzero(depth == d) for d in range(1, int(depth.max(initial=0)) + 1)]
        self.parents = [apta.parent[lv].astype(np.int32) for lv in self.levels]
        self.symbols = [apta.parent_sym[lv].astype(np.int32) for lv in self.levels]
        if apta.counts.sum() >= _SHIFT:
            raise ValueError(f"local search counts fewer than {int(_SHIFT)} labels")
        self.pos = apta.counts[:, 0].astype(np.float64)
        self.neg = apta.counts[:, 1].astype(np.float64)
        self.n_nodes, self.m = apta.n_nodes, apta.n_symbols
        self._tiled: dict[int, np.ndarray] = {}

    def _weights(self, k: int) -> np.ndarray:
        """Each node's ``positive * _SHIFT + negative`` labels, repeated for ``k`` tables
        (node-major)."""
        if k not in self._tiled:
            if len(self._tiled) >= 8:  # a descent's batch sizes vary: keep a few
                self._tiled.clear()
            self._tiled[k] = np.repeat(self.pos * _SHIFT + self.neg, k)
        return self._tiled[k]

    def states(self, tables: np.ndarray) -> np.ndarray:
        """``int32[N, K]``: the state each node's word reaches in each of ``tables``
        ``int[K, n, m]`` (node-major: each level is contiguous)."""
        k, n, m = tables.shape
        flat = tables.reshape(-1).astype(np.int32)
        offset = (n * m) * np.arange(k, dtype=np.int32)
        state = np.zeros((self.n_nodes, k), np.int32)
        for nodes, parents, symbols in zip(self.levels, self.parents, self.symbols, strict=True):
            state[nodes] = flat[state[parents] * m + (symbols[:, None] + offset)]
        return state

    def used(self, table: np.ndarray) -> np.ndarray:
        """``bool[n, m]``: the transitions of ``table`` that some node's word takes."""
        n, m = table.shape
        state = self.states(table[None])[:, 0]
        out = np.zeros(n * m, bool)
        for parents, symbols in zip(self.parents, self.symbols, strict=True):
            out[state[parents] * m + symbols] = True
        return out.reshape(n, m)

    def counts(self, tables: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Labels per state of each table.

        Args:
          tables: ``int[K, n, m]``.

        Returns:
          ``(P, N)``, each ``float64[K, n]``: the positive and negative labels of the words
          that end in each state.
        """
        k, n, _ = tables.shape
        slot = (self.states(tables) + n * np.arange(k, dtype=np.int32)).ravel()
        both = np.bincount(slot, self._weights(k), k * n).reshape(k, n)  # one pass for both
        pos = np.floor(both / _SHIFT)
        return pos, both - pos * _SHIFT


def _xlogx(x: np.ndarray) -> np.ndarray:
    return x * np.log(np.maximum(x, 1.0))


def _loss_and_cost(pos: np.ndarray, neg: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    loss = (_xlogx(pos + neg) - _xlogx(pos) - _xlogx(neg)).sum(-1)
    return loss, np.minimum(pos, neg).sum(-1).astype(np.int64)


def _scores(tree: LabelTree, tables: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(loss float64[K], cost int64[K])`` of each of ``tables`` ``int[K, n, m]``, in
    batches of at most :data:`_BATCH` node states."""
    step = max(1, _BATCH // tree.n_nodes)
    parts = [_loss_and_cost(*tree.counts(tables[i:i + step]))
             for i in range(0, len(tables), step)]
    return np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts])


def _fit(tree: LabelTree, table: np.ndarray) -> Fit:
    pos, neg = tree.counts(table[None])
    loss, cost = _loss_and_cost(pos, neg)
    return Fit(table.astype(np.int32), pos[0] > neg[0], int(cost[0]), float(loss[0]))


def _neighbours(table: np.ndarray, used: np.ndarray) -> np.ndarray:
    """``int[K, n, m]``: every table one ``used`` transition away (``K <= n * m * (n - 1)``;
    a transition no word takes changes nothing)."""
    n, m = table.shape
    q, a, t = np.meshgrid(np.arange(n), np.arange(m), np.arange(n), indexing="ij")
    keep = (t != table[q, a]) & used[q, a]
    q, a, t = q[keep], a[keep], t[keep]
    out = np.repeat(table[None], len(q), axis=0)
    out[np.arange(len(q)), q, a] = t
    return out


class _Best:
    """The lowest-cost :class:`Fit` met so far (ties: the first)."""

    def __init__(self, fit: Fit) -> None:
        self.fit = fit

    def offer(self, fit: Fit) -> None:
        if fit.cost < self.fit.cost:
            self.fit = fit


def _descend(tree: LabelTree, table: np.ndarray, loss: float, best: _Best
             ) -> tuple[np.ndarray, float]:
    """Steepest descent on the loss from ``table``, offering ``best`` the lowest-cost table met
    on the way. Returns the local optimum and its loss."""
    while table.shape[0] > 1:
        cands = _neighbours(table, tree.used(table))
        if not len(cands):
            break
        losses, costs = _scores(tree, cands)
        c = int(np.argmin(costs))
        if costs[c] < best.fit.cost:
            best.offer(_fit(tree, cands[c]))
        i = int(np.argmin(losses))
        if losses[i] >= loss - 1e-9 * max(1.0, abs(loss)):
            break
        table, loss = cands[i], float(losses[i])
    return table, loss


def search_size(tree: LabelTree, n: int, rng: np.random.Generator, starts: int = 12,
                kicks: int = 10, kick: int = 3, deadline: float | None = None) -> Fit:
    """The lowest-cost ``n``-state table that iterated descent finds.

    Args:
      tree: the labelled APTA (:class:`LabelTree`).
      n: states, ``>= 1``.
      rng: the random tables' and kicks' generator.
      starts: random starting tables.
      kicks: perturbations of each start's optimum.
      kick: transitions redrawn per perturbation.
      deadline: ``time.monotonic()`` after which no further start begins (``None``: none).

    Returns:
      the :class:`Fit` of least cost (ties: the first found).
    """
    m = tree.m
    best = _Best(_fit(tree, np.zeros((n, m), np.int64)))
    for _ in range(starts if n > 1 else 0):
        if deadline is not None and time.monotonic() > deadline:
            break
        table = rng.integers(0, n, (n, m))
        fit = _fit(tree, table)
        best.offer(fit)
        table, loss = _descend(tree, table, fit.loss, best)
        for _ in range(kicks):
            trial = table.copy()
            trial[rng.integers(0, n, kick), rng.integers(0, m, kick)] = rng.integers(0, n, kick)
            trial_fit = _fit(tree, trial)
            best.offer(trial_fit)
            trial, trial_loss = _descend(tree, trial, trial_fit.loss, best)
            if trial_loss <= loss:
                table, loss = trial, trial_loss
    return best.fit


def mdl_local_search(apta: APTA, seed: int = 0, patience: int = 2,
                     max_states: int | None = None, total: int | None = None,
                     deadline: float | None = None, **search: int) -> Fit:
    """The size of least description length by :func:`search_size`, ``n = 1, 2, ...``.

    Args:
      apta: an APTA with counts.
      seed: the search's seed (the same seed gives the same DFA).
      patience: sizes in a row that do not shorten the description before it stops.
      max_states: the largest size tried (default: the APTA's node count).
      total: the labelled traces the description counts (default: all the APTA's counts).
      deadline: ``time.monotonic()`` after which no further size or start begins (``None``:
        none; with one, the result depends on the machine's speed).
      **search: ``starts``, ``kicks``, ``kick`` of :func:`search_size`.

    Returns:
      the :class:`Fit` of the shortest description.

    Raises:
      ValueError: ``patience`` or ``max_states`` not a positive int, or an APTA without counts.
    """
    from rbil_jax.automata.maxsat import description_length

    limit = apta.n_nodes if max_states is None else max_states
    for name, v in (("patience", patience), ("max_states", limit)):
        if isinstance(v, bool) or not isinstance(v, int) or v < 1:
            raise ValueError(f"{name} must be a positive int, got {v!r}")
    tree = LabelTree(apta)
    total = int(apta.counts.sum()) if total is None else int(total)
    rng = np.random.default_rng(seed)
    best, bits, stale, n = None, math.inf, 0, 1
    while n <= limit and stale < patience:
        if n > 1 and deadline is not None and time.monotonic() > deadline:
            break
        fit = search_size(tree, n, rng, deadline=deadline, **search)
        b = description_length(n, tree.m, fit.cost, total)
        best, bits, stale = (fit, b, 0) if b < bits else (best, bits, stale + 1)
        if fit.cost == 0:
            break
        n += 1
    assert best is not None
    return best

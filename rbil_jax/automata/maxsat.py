"""Noise-tolerant exact DFA identification by MaxSAT: the fewest overruled traces.

The Heule & Verwer colouring encoding of :mod:`.passive` (``x[v, i]``: APTA node ``v`` has
colour ``i``; ``z[i]``: colour ``i`` accepts; ``y[a, i, j]``: ``i -a-> j``), with the labels
made *soft*: an auxiliary ``acc[v]`` equals the acceptance of node ``v``'s colour, and each
labelled node adds the soft clause ``acc[v]`` with weight "times positive" and ``-acc[v]`` with
weight "times negative" (:func:`~rbil_jax.automata.passive.build_apta_counts`). A MaxSAT
optimum for ``n`` colours is an ``n``-state DFA that overrules the fewest traces, ``cost(n)``,
found by python-sat's RC2 (core-guided: its cost only grows, so a run can stop as soon as it
exceeds a budget).

Symmetry breaking, sound under noise (:func:`robust_clique`): two nodes whose identification
overrules more than a budget ``B`` of traces (a lower bound from folding their subtrees) get
different colours in every DFA of cost at most ``B``. A greedy clique of such nodes is coloured
``0, 1, ...`` (as the SAT learner does with its clique of incompatible nodes, which is this
clique for ``B = 0``), and bounds the size from below. The nodes of the ordinary conflict
clique after it must take colours in order of first appearance (``colour <= 1 + the largest
colour before``), which every DFA can be relabelled to satisfy. Each ``cost(n)`` is therefore
exact whenever it is at most ``B``; above ``B`` the run stops and only ``cost(n) > B`` is known.

A word labelled both ways pays its rarer count as a constant (every DFA overrules it) and keeps
the difference as one soft literal; under a budget, a literal heavier than what the budget
leaves is hard. A time limit interrupts RC2 (only its interruptible calls: a run can overshoot
by one core); the search then returns the best DFA found so far, flagged in its info.

The size (:func:`maxsat_identify`) is the smallest ``n`` with ``cost(n) <= B`` for a noise
bound, else the ``n`` of minimum description length (:func:`description_length`). The MDL
search starts from a heuristic incumbent (``learn_dfa`` passes the shortest description among
:mod:`.noisy`'s and :mod:`.local_search`'s DFAs): its description length bounds every size's
budget, and the time limit falls back on it.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from rbil_jax.automata.passive import (
    APTA,
    conflict_clique,
    decode_colouring,
    sat_variables,
    transition_clauses,
)

#: the SAT solvers RC2 may run on (pysat names that support interrupts and cores)
RC2_SOLVERS = ("g3", "g4", "mc", "mgh")


# --------------------------------------------------------------------------------------------
# lower bounds: what an identification of two nodes costs at least
# --------------------------------------------------------------------------------------------


def irreducible_cost(apta: APTA) -> int:
    """Traces every DFA overrules: the rarer label's count summed over the nodes."""
    return int(np.minimum(apta.counts[:, 0], apta.counts[:, 1]).sum())


def subtree_weights(apta: APTA) -> np.ndarray:
    """``int64[N]``: the labelled occurrences in each node's subtree."""
    w = apta.counts.sum(1).astype(np.int64)
    parent = apta.parent.tolist()
    for v in range(apta.n_nodes - 1, 0, -1):  # children come after their parents
        w[parent[v]] += w[v]
    return w


def merge_lower_bound(apta: APTA, u: int, v: int, delta: list | None = None) -> int:
    """Traces overruled, beyond :func:`irreducible_cost`, by any DFA in which ``u`` and ``v``
    reach the same state.

    The same state for ``u`` and ``v`` means the same state for ``u·w`` and ``v·w`` for every
    suffix ``w``: the classes of that relation (pairs, or chains when one node is an ancestor
    of the other) each end in one state, so each overrules at least its rarer label. Returns
    the sum over the classes of ``min(P, N) - sum of the members' min(p, n)``.
    """
    rows = apta.delta.tolist() if delta is None else delta
    counts = apta.counts
    parent: dict[int, int] = {}

    def find(a: int) -> int:
        parent.setdefault(a, a)
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    stack = [(u, v)]
    while stack:
        a, b = stack.pop()
        ra, rb = find(a), find(b)
        if ra != rb:
            parent[rb] = ra
        for ca, cb in zip(rows[a], rows[b], strict=True):
            if ca >= 0 and cb >= 0:
                stack.append((ca, cb))
    sums: dict[int, list[int]] = {}
    for a in parent:
        r = find(a)
        p, q = int(counts[a, 0]), int(counts[a, 1])
        s = sums.setdefault(r, [0, 0, 0])
        s[0] += p
        s[1] += q
        s[2] += min(p, q)
    return sum(min(p, q) - m for p, q, m in sums.values())


def robust_clique(apta: APTA, budget: int, max_candidates: int = 400) -> list[int]:
    """Nodes that pairwise cannot share a state in a DFA overruling at most ``budget`` traces
    (greedily, in shortlex order from the root; candidates are the first ``max_candidates``
    nodes whose subtree holds enough labels to exceed the budget)."""
    irr = irreducible_cost(apta)
    need = budget - irr  # a pair is robust iff its extra cost exceeds this
    if need < 0:
        return [0]
    weight = subtree_weights(apta)
    cand = np.flatnonzero(weight > need)[:max_candidates].tolist()
    delta = apta.delta.tolist()
    best: list[int] = []
    labelled = [c for c in cand if apta.label[c] >= 0]
    for start in dict.fromkeys(cand[:1] + labelled[:2]):
        clique = [start]
        for c in cand:
            if c != start and all(
                merge_lower_bound(apta, min(c, d), max(c, d), delta) > need for d in clique
            ):
                clique.append(c)
        if len(clique) > len(best):
            best = clique
    return sorted(best)


# --------------------------------------------------------------------------------------------
# the formula for n colours
# --------------------------------------------------------------------------------------------


@dataclass
class Formula:
    """Hard and soft clauses for ``n`` colours (DIMACS literals; soft as ``(literal,
    weight)``), the labelled nodes and their ``acc`` variables."""

    hard: list[list[int]]
    soft: list[tuple[int, int]]
    labelled: np.ndarray
    acc: np.ndarray
    n_vars: int


def order_clauses(x: np.ndarray, fixed: list[int], ordered: list[int], n: int) -> list[list[int]]:
    """Symmetry breaking: ``fixed`` nodes take colours ``0, 1, ...``; each node of ``ordered``
    (after them) a colour at most one above the largest colour of the nodes before it."""
    out = [[int(x[v, k])] for k, v in enumerate(fixed[:n])]
    seq = list(fixed[:n])
    for v in ordered:
        if v in seq:
            continue
        p = len(seq)
        for i in range(p + 1, n):  # colour i needs an earlier node of colour >= i - 1
            out.append([-int(x[v, i])] + [int(x[u, j]) for u in seq for j in range(i - 1, n)])
        seq.append(v)
        if len(seq) >= n:
            break
    return out


def maxsat_formula(apta: APTA, n: int, fixed: list[int], ordered: list[int]) -> Formula:
    """The weighted formula "an ``n``-state DFA overruling the fewest traces"."""
    N, m = apta.n_nodes, apta.n_symbols
    x, z, y = sat_variables(N, n, m)
    base = N * n + n + m * n * n
    counts = apta.counts
    labelled = np.flatnonzero(counts.sum(1) > 0)
    acc = base + 1 + np.arange(labelled.size)
    hard: list[list[int]] = x.tolist()  # every node has a colour
    hard += transition_clauses(apta, n, x, y)
    for want, sign in ((0, 1), (1, -1)):  # positives need "rejecting -> not acc", and back
        sel = counts[labelled, want] > 0
        v, a = labelled[sel], acc[sel]
        lits = np.stack([
            -x[v],
            np.broadcast_to(sign * z, (v.size, n)),
            np.broadcast_to(-sign * a[:, None], (v.size, n)),
        ], -1)
        hard += lits.reshape(-1, 3).tolist()
    hard += order_clauses(x, fixed, ordered, n)
    soft = [(int(a), int(counts[v, 0])) for v, a in zip(labelled, acc, strict=True)
            if counts[v, 0] > 0]
    soft += [(-int(a), int(counts[v, 1])) for v, a in zip(labelled, acc, strict=True)
             if counts[v, 1] > 0]
    return Formula(hard, soft, labelled, acc, int(base + labelled.size))


# --------------------------------------------------------------------------------------------
# one size: RC2 with a budget and a deadline
# --------------------------------------------------------------------------------------------


@dataclass
class SizeResult:
    """The outcome for one size ``n``.

    Attributes:
      status: ``"optimal"`` (``cost`` is ``cost(n)``), ``"over_budget"`` (``cost(n) >
        cost``, the lower bound reached) or ``"timeout"`` (``cost(n) >= cost``).
      table, accepting: the optimum's DFA over the local alphabet (``"optimal"`` only).
    """

    n: int
    status: str
    cost: int
    table: np.ndarray | None = None
    accepting: np.ndarray | None = None
    time_s: float = 0.0
    cores: int = 0


def _soft_terms(
    f: Formula, budget: int | None, hard_above: int | None = None
) -> tuple[list[list[int]], list[tuple[int, int]], int]:
    """Net soft units (a node labelled both ways pays its rarer count as a constant and keeps
    the difference as one soft literal), the units that are hard (a literal whose weight
    exceeds what the budget leaves, or is at least ``hard_above``), and the constant."""
    net: dict[int, int] = {}
    for lit, w in f.soft:
        net[abs(lit)] = net.get(abs(lit), 0) + (w if lit > 0 else -w)
    const = (sum(w for _, w in f.soft) - sum(abs(v) for v in net.values())) // 2
    hard, soft = [], []
    for a, v in net.items():
        if v == 0:
            continue
        lit = a if v > 0 else -a
        if (budget is not None and abs(v) > budget - const) or (
                hard_above is not None and abs(v) >= hard_above):
            hard.append([lit])
        else:
            soft.append((lit, abs(v)))
    return hard, soft, const


def _one_state(apta: APTA, budget: int | None, hard_above: int | None) -> SizeResult:
    """One state: accept everything (overrules the negatives) or nothing (the positives)."""
    c = apta.counts
    heavy = np.zeros(c.shape, bool) if hard_above is None else c >= hard_above
    options = [(int(c[:, 1].sum()), True, heavy[:, 1].any()),
               (int(c[:, 0].sum()), False, heavy[:, 0].any())]
    options = [(cost, acc) for cost, acc, bad in options if not bad]
    if not options or (budget is not None and min(options)[0] > budget):
        return SizeResult(1, "over_budget", int(budget or 0) + 1)
    cost, acc = min(options, key=lambda o: (o[0], not o[1]))
    return SizeResult(1, "optimal", cost, np.zeros((1, apta.n_symbols), np.int32),
                      np.array([acc]))


def solve_size(
    apta: APTA,
    n: int,
    budget: int | None,
    deadline: float | None = None,
    solver: str = "g3",
    clique: bool = True,
    hard_above: int | None = None,
) -> SizeResult:
    """``cost(n)`` and an optimal ``n``-colouring, or proof that ``cost(n)`` exceeds
    ``budget`` (``None``: no budget), or ``"timeout"`` at ``deadline`` (``time.monotonic``).

    With a budget, the robust clique for it is coloured ``0, 1, ...`` and a soft label heavier
    than the budget becomes hard (both sound for "cost at most budget"). Labels of weight at
    least ``hard_above`` are always hard (``"over_budget"`` then also means infeasible)."""
    from pysat.examples.rc2 import RC2
    from pysat.formula import WCNF

    t0 = time.perf_counter()
    if n == 1:
        return _one_state(apta, budget, hard_above)
    fixed = robust_clique(apta, budget) if (clique and budget is not None) else [0]
    over = SizeResult(n, "over_budget", int(budget if budget is not None else 0) + 1)
    if len(fixed) > n:
        return over
    f = maxsat_formula(apta, n, fixed, conflict_clique(apta) if clique else [])
    units, soft, const = _soft_terms(f, budget, hard_above)
    if budget is not None and const > budget:
        return over
    wcnf = WCNF()
    wcnf.extend(f.hard + units)
    for lit, w in soft:
        wcnf.append([lit], weight=w)
    stop = None if budget is None else budget - const
    flags = {"timer": False, "over": False, "cores": 0}

    class Bounded(RC2):
        def process_core(self) -> None:
            if flags["timer"]:  # the interrupted call's core is not a valid core
                return
            super().process_core()
            flags["cores"] += 1
            if stop is not None and self.cost > stop:
                flags["over"] = True
                self.interrupted = True

    with Bounded(wcnf, solver=solver) as rc2:
        timer = None
        if deadline is not None:
            wait = deadline - time.monotonic()
            if wait <= 0:
                return SizeResult(n, "timeout", const, time_s=time.perf_counter() - t0)

            def fire() -> None:
                flags["timer"] = True
                rc2.interrupt()

            timer = threading.Timer(wait, fire)
            timer.start()
        try:
            model = rc2.compute(expect_interrupt=True)
        finally:
            if timer is not None:
                timer.cancel()
        dt = time.perf_counter() - t0
        cost = const + int(rc2.cost)
        if model is None:
            if flags["timer"] and not flags["over"]:
                return SizeResult(n, "timeout", cost, time_s=dt, cores=flags["cores"])
            # over the budget, or the hardened labels cannot all hold: cost(n) > budget
            cost = max(cost, (budget if budget is not None else cost - 1) + 1)
            return SizeResult(n, "over_budget", cost, time_s=dt, cores=flags["cores"])
        table, accepting = decode_colouring(model, apta.n_nodes, n, apta.n_symbols)
        return SizeResult(n, "optimal", cost, table, accepting, dt, flags["cores"])


# --------------------------------------------------------------------------------------------
# the size criterion and the search over n
# --------------------------------------------------------------------------------------------


def description_length(n: int, m: int, cost: int, total: int) -> float:
    """Bits to send the traces' labels with an ``n``-state DFA over ``m`` symbols: the DFA
    (``n * m * log2 n`` for the table plus ``n`` acceptance bits; 1 bit for one state) and
    which ``cost`` of the ``total`` labelled traces it overrules (``log2 C(total, cost)``, held
    at its maximum past ``total / 2`` so that overruling more never costs fewer bits)."""
    model = n * m * math.log2(n) + n if n > 1 else 1.0
    cost = min(max(int(cost), 0), int(total) // 2)
    data = math.lgamma(total + 1) - math.lgamma(cost + 1) - math.lgamma(total - cost + 1)
    return model + data / math.log(2)


def _mdl_budget(n: int, m: int, total: int, best: float) -> int:
    """The largest cost with which ``n`` states still need at most ``best`` bits (-1: none)."""
    if description_length(n, m, total, total) <= best:
        return total
    lo, hi = -1, total // 2  # description_length grows with the cost up to total / 2
    while lo < hi:
        mid = (lo + hi + 1) // 2
        if description_length(n, m, mid, total) <= best:
            lo = mid
        else:
            hi = mid - 1
    return lo


#: a heuristic DFA to start from and to fall back on, given the search's deadline
#: (``time.monotonic()`` or ``None``): ``(table, accepting, cost)``
Incumbent = Callable[[float | None], tuple[np.ndarray, np.ndarray, int]]


def _states_of(table: np.ndarray) -> int:
    """States of a local table once completed (one sink for its undefined entries)."""
    return int(table.shape[0]) + int(bool((table < 0).any()))


def maxsat_identify(
    apta: APTA,
    noise: float | None = None,
    max_states: int | None = None,
    time_limit: float | None = None,
    solver: str = "g3",
    clique: bool = True,
    total: int | None = None,
    incumbent: Incumbent | None = None,
    hard_above: int | None = None,
) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
    """The smallest DFA that overrules the fewest traces, its size by a stated criterion.

    * ``noise=eps``: the smallest ``n`` whose optimum overrules at most ``floor(eps * total)``
      traces, and that optimum.
    * ``noise=None``: the ``n`` of minimum :func:`description_length` (ties: the smaller);
      ``n`` grows until a size overrules nothing or its DFA needs more bits than the best so
      far even if it overruled only the :func:`irreducible_cost` (which every DFA overrules;
      the description length grows with ``n`` and with the cost), so no larger size can win.

    Each size is one RC2 run (:func:`solve_size`) with the budget of its criterion, so sizes
    that cannot qualify stop early.

    Args:
      apta: an APTA with counts (:func:`~rbil_jax.automata.passive.build_apta_counts`).
      noise: the noise bound in ``[0, 1)``, or ``None`` for MDL.
      max_states: the largest size tried (default: the APTA's node count).
      time_limit: seconds for the search (``None``: none). When it runs out, the best DFA
        found so far is returned: a finished size's optimum or ``incumbent``'s DFA
        (``info["timed_out"]``, ``info["optimal"]`` false, ``info["fallback"]``).
      solver: RC2's SAT solver, one of :data:`RC2_SOLVERS`.
      clique: symmetry breaking with the robust and conflict cliques.
      total: the labelled traces the criterion counts (default: all the APTA's counts).
      incumbent: a heuristic DFA; MDL starts from its description length, and the time limit
        falls back on it.
      hard_above: labels of at least this weight are hard, never overruled (and not counted
        by the criterion): the traces of learning from few negatives.

    Returns:
      ``(int32[n, m], bool[n], info)``: the table (``-1`` entries only for a fallback's
      undefined transitions) and ``info`` with ``criterion``, ``budget``, ``maxsat_states``,
      ``cost``, ``optimal``, ``timed_out``, ``fallback``, ``sizes`` (each size tried: ``n``,
      ``status``, ``cost``, ``time_s``, ``cores``) and, for MDL, ``description_length_bits``.

    Raises:
      ValueError: a bad ``noise``, ``max_states``, ``time_limit`` or ``solver``.
      RuntimeError: with ``noise``, no DFA of at most ``max_states`` states meets the bound.
    """
    _check_search_args(noise, max_states, time_limit, solver)
    m = apta.n_symbols
    total = int(apta.counts.sum()) if total is None else int(total)
    limit = apta.n_nodes if max_states is None else int(max_states)
    deadline = None if time_limit is None else time.monotonic() + float(time_limit)
    info: dict[str, Any] = {"criterion": "mdl" if noise is None else "noise", "sizes": [],
                            "timed_out": False, "fallback": None}
    if noise is None:
        best, bits = _mdl_search(apta, m, total, limit, deadline, (solver, clique, hard_above),
                                 incumbent, info)
        info["description_length_bits"] = bits
    else:
        best = _noise_search(apta, noise, total, limit, deadline, (solver, clique, hard_above),
                             info)
    if best is None:  # timed out with no finished size: the heuristic's DFA
        if incumbent is None:
            raise RuntimeError("the time limit ran out before any size was solved")
        table, acc, cost = incumbent(deadline)
        info["fallback"] = "incumbent"
        best = SizeResult(_states_of(table), "fallback", int(cost), table, acc)
    elif best.status == "fallback":
        info["fallback"] = "incumbent"
    info.update(maxsat_states=best.n, cost=best.cost, optimal=best.status == "optimal"
                and not (info["timed_out"] and noise is None))
    return best.table, best.accepting, info


def _check_search_args(noise: Any, max_states: Any, time_limit: Any, solver: Any) -> None:
    if noise is not None and (isinstance(noise, bool) or not isinstance(noise, int | float)
                              or not 0.0 <= noise < 1.0):
        raise ValueError(f"noise must be None or in [0, 1), got {noise!r}")
    if max_states is not None and (isinstance(max_states, bool) or not isinstance(max_states, int)
                                   or max_states < 1):
        raise ValueError(f"max_states must be None or a positive int, got {max_states!r}")
    if time_limit is not None and (isinstance(time_limit, bool)
                                   or not isinstance(time_limit, int | float) or time_limit <= 0):
        raise ValueError(f"time_limit must be None or a positive number, got {time_limit!r}")
    if solver not in RC2_SOLVERS:
        raise ValueError(f"unknown RC2 solver {solver!r}; valid: {list(RC2_SOLVERS)}")


def _record(info: dict[str, Any], res: SizeResult) -> None:
    info["sizes"].append({"n": res.n, "status": res.status, "cost": res.cost,
                          "time_s": res.time_s, "cores": res.cores})
    if res.status == "timeout":
        info["timed_out"] = True


def _noise_search(
    apta: APTA, noise: float, total: int, limit: int, deadline: float | None, how: tuple,
    info: dict[str, Any],
) -> SizeResult | None:
    budget = int(math.floor(noise * total + 1e-9))
    info["budget"] = budget
    if irreducible_cost(apta) > budget:
        raise RuntimeError(
            f"every DFA overrules {irreducible_cost(apta)} traces (labelled both ways), more "
            f"than the noise bound allows ({budget} of {total})"
        )
    n = len(robust_clique(apta, budget)) if how[1] else 1
    info["lower_bound_states"] = n
    while n <= limit:
        res = solve_size(apta, n, budget, deadline, *how)
        _record(info, res)
        if res.status == "optimal":
            return res
        if res.status == "timeout":
            return None
        n += 1
    raise RuntimeError(
        f"no DFA with at most {limit} states overrules at most {budget} of {total} traces"
    )


def _mdl_search(
    apta: APTA, m: int, total: int, limit: int, deadline: float | None, how: tuple,
    incumbent: Incumbent | None, info: dict[str, Any],
) -> tuple[SizeResult | None, float]:
    best: SizeResult | None = None
    best_bits = math.inf
    if incumbent is not None:
        table, acc, cost = incumbent(deadline)
        best = SizeResult(_states_of(table), "fallback", int(cost), table, acc)
        best_bits = description_length(best.n, m, best.cost, total)
    floor = irreducible_cost(apta)  # every DFA overrules at least these traces
    n = 1
    while n <= limit:
        if description_length(n, m, floor, total) > best_bits:
            break  # even overruling only the irreducible traces, n states need more bits
        budget = _mdl_budget(n, m, total, best_bits) if math.isfinite(best_bits) else None
        if budget is not None and budget < 0:
            n += 1
            continue
        res = solve_size(apta, n, budget, deadline, *how)
        _record(info, res)
        if res.status == "timeout":
            break
        if res.status == "optimal":
            bits = description_length(n, m, res.cost, total)
            if bits < best_bits or (bits <= best_bits and best is not None
                                    and best.status == "fallback"):
                best, best_bits = res, bits
            if res.cost == 0:
                break
        n += 1
    return best, best_bits

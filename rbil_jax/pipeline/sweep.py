"""Sweeps: a grid of (task, seed) cells of one game, each an :func:`~rbil_jax.pipeline.run.imitate`
run in its own folder ``<out>/<task>/seed<k>/``, gathered into one table (``sweep.json``,
``sweep.md``).

- Resumable: a cell whose ``report.json`` is written under the same config digest is read, not
  rerun; an unfinished cell resumes stage by stage (``imitate``'s own resume).
- Across processes and hosts through JAX's multi-process runtime (``jax.distributed``): cell
  ``i`` goes to process ``i % jax.process_count()``; the processes wait for each other at a
  barrier of the runtime's coordination service (gloo's collectives give up after 30 s, and
  cells take longer), the rows are gathered with
  ``jax.experimental.multihost_utils.process_allgather`` and process 0 writes the table. Each
  process trains on its own devices (``jax.local_devices()``).
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import statistics
import time
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import numpy as np

from rbil_jax.io import atomic_write_json, atomic_write_text, read_json, strict
from rbil_jax.pipeline.config import ImitationConfig
from rbil_jax.pipeline.games import get_game
from rbil_jax.pipeline.run import imitate

#: the sweep's own axes, not settable through ``config``
AXES = ("game", "task", "seed", "formula", "logic")
#: the learner's bolt: the DFA each cell learns (the paper's pipeline), or the true DFA
#: (expert, traces and DFA learning skipped: the learner stage alone)
BOLTS = ("learned", "true")
MAX_SEED = 2**31 - 1
#: how long a process waits for the others to finish their cells (the runtime's heartbeat
#: stops every process sooner when one dies)
BARRIER_TIMEOUT_S = 7 * 24 * 3600
_CALLS = itertools.count()  # one barrier name per sweep call: every process calls sweep alike


@dataclasses.dataclass(frozen=True)
class Cell:
    """One (task, seed) of a sweep and its full :class:`ImitationConfig`."""

    task: str
    seed: int
    config: ImitationConfig

    @property
    def name(self) -> str:
        """``<task>/seed<k>``: the cell's folder under the sweep's."""
        return f"{self.task}/seed{self.seed}"


@dataclasses.dataclass(frozen=True)
class Plan:
    """A checked sweep, not yet run (:func:`prepare`; :func:`run_plan` runs it).

    Attributes:
      game, tasks, seeds, config: the sweep's axes and the config applied to every cell.
      cells: every cell, task by task and seed by seed.
      out_dir: the sweep's folder.
      bolt: one of :data:`BOLTS`.
      artifacts: also write each cell's pictures (``imitate(artifacts=...)``).
      batch_seeds: at most this many of a task's cells train a stage together, their seeds
        vmapped (:mod:`rbil_jax.pipeline.batched`); 1: each cell on its own.
    """

    game: str
    tasks: list[str]
    seeds: list[int]
    config: dict
    cells: list[Cell]
    out_dir: Path
    bolt: str = "learned"
    artifacts: bool = False
    batch_seeds: int = 1


@dataclasses.dataclass(frozen=True)
class SweepResult:
    """What :func:`sweep` returns.

    Attributes:
      data: what ``sweep.json`` holds: ``game``, ``tasks``, ``seeds``, ``config``, ``bolt``,
        ``batch_seeds``, ``processes``, ``cells`` (one row per cell, task then seed order),
        ``per_task``, ``batches`` (the stages trained with seeds vmapped: ``task``, ``role``,
        ``seeds``, ``wall_s``, ``devices``; a batched cell's ``wall_s`` leaves its batches
        out), ``wall_s``, ``process_wall_s``.
      out_dir: the sweep's folder.
      ran: the cells this process ran or resumed in this call.
      skipped: the cells this process found finished and read.
    """

    data: dict
    out_dir: Path
    ran: list[Cell]
    skipped: list[Cell]

    @property
    def rows(self) -> list[dict]:
        return self.data["cells"]

    def cell_dir(self, task: str, seed: int) -> Path:
        return self.out_dir / task / f"seed{seed}"


# --------------------------------------------------------------------------------------------
# the grid
# --------------------------------------------------------------------------------------------


def parse_seeds(seeds: str | int | Iterable[int]) -> list[int]:
    """Seeds from ``"0-7"``, ``"0,2,5-6"``, one int, or an iterable of ints (``range(8)``).

    Raises:
      ValueError: an empty list, a range that runs backwards (``"7-0"``), a non-number
        (``"a-b"``), a negative or too large seed (over 2**31 - 1), a seed given twice.
    """
    if isinstance(seeds, bool):
        raise ValueError(f"seeds must be ints or a text like '0-7', got {seeds!r}")
    if isinstance(seeds, int):
        out = [seeds]
    elif isinstance(seeds, str):
        out = [s for part in seeds.split(",") for s in _seed_part(part.strip(), seeds)]
    else:
        try:
            out = list(seeds)
        except TypeError as e:
            raise ValueError(f"seeds must be ints or a text like '0-7', got {seeds!r}") from e
        if not all(isinstance(s, int) and not isinstance(s, bool) for s in out):
            raise ValueError(f"seeds must be ints, got {out!r}")
    if not out:
        raise ValueError(f"no seeds in {seeds!r}; give e.g. '0-7' or '0,3'")
    bad = [s for s in out if not 0 <= s <= MAX_SEED]
    if bad:
        raise ValueError(f"seeds must be in [0, {MAX_SEED}], got {bad}")
    twice = sorted({s for s in out if out.count(s) > 1})
    if twice:
        raise ValueError(f"seeds given twice: {twice}")
    return out


def _seed_part(part: str, whole: str) -> list[int]:
    lo, dash, hi = part.partition("-")
    if not lo.strip().isdigit() or (dash and not hi.strip().isdigit()):
        raise ValueError(f"bad seeds {whole!r}: {part!r} is not a seed or a range like '0-7'")
    if not dash:
        return [int(lo)]
    a, b = int(lo), int(hi)
    if b < a:
        raise ValueError(f"bad seeds {whole!r}: the range {part!r} runs backwards")
    return list(range(a, b + 1))


def resolve_tasks(game: str, tasks: str | Iterable[str] | None) -> list[str]:
    """The task names of a sweep: ``None`` the game's default, ``"all"`` every task of the
    game (its order), ``"a,b"`` or a list of names.

    Raises:
      ValueError: an unknown game or task (the valid ones named), none, or one given twice.
    """
    g = get_game(game)
    if tasks is None:
        return [g.task(None).name]
    if isinstance(tasks, str):
        names = list(g.tasks) if tasks.strip() == "all" else [
            t.strip() for t in tasks.split(",") if t.strip()]
    else:
        names = list(tasks)
    if not names:
        raise ValueError(f"no tasks in {tasks!r}; valid: {sorted(g.tasks)} or 'all'")
    for t in names:
        if not isinstance(t, str):
            raise ValueError(f"task names must be strings, got {t!r}")
        g.task(t)
    twice = sorted({t for t in names if names.count(t) > 1})
    if twice:
        raise ValueError(f"tasks given twice: {twice}")
    return names


def plan_cells(game: str, tasks: str | Iterable[str] | None, seeds: str | int | Iterable[int],
               config: dict | None = None) -> list[Cell]:
    """The sweep's cells, task by task and seed by seed, each config validated.

    Raises:
      ValueError: a bad game, task or seed (:func:`resolve_tasks`, :func:`parse_seeds`),
        ``config`` not a dict, one that sets a sweep axis (:data:`AXES`) or an unknown field,
        or a bad value (:class:`ImitationConfig`).
    """
    config = {} if config is None else config
    if not isinstance(config, dict):
        raise ValueError(f"config must be a dict of ImitationConfig fields, got "
                         f"{type(config).__name__}")
    fields = {f.name for f in dataclasses.fields(ImitationConfig)}
    axes = sorted(set(config) & set(AXES))
    if axes:
        raise ValueError(f"config sets {axes}: a sweep's game, tasks and seeds are its own "
                         "arguments")
    unknown = sorted(set(config) - fields)
    if unknown:
        raise ValueError(f"unknown config field(s) {unknown}; valid: {sorted(fields - set(AXES))}")
    names, seed_list = resolve_tasks(game, tasks), parse_seeds(seeds)
    try:
        return [Cell(t, s, ImitationConfig(game=game, task=t, seed=s, **config))
                for t in names for s in seed_list]
    except TypeError as e:  # a value of the wrong type deep in the config
        raise ValueError(f"bad config {config!r}: {e}") from e


def cell_state(cell: Cell, folder: Path) -> str:
    """``"finished"`` (``report.json`` written under this config's digest), ``"partial"`` (a
    run of this config, unfinished) or ``"new"``.

    Raises:
      ValueError: the folder holds a run of another configuration, or an unreadable one.
    """
    path = folder / "config.json"
    if not path.exists():
        return "new"
    saved = read_json(path)
    digest = saved.get("digest") if isinstance(saved, dict) else None
    if digest != cell.config.digest():
        raise ValueError(f"{folder} holds a run of another configuration (digest {digest!r}, "
                         f"this sweep's {cell.config.digest()!r}); use the same options or "
                         "another out folder")
    return "finished" if (folder / "report.json").exists() else "partial"


def prepare(game: str, tasks: str | Iterable[str] | None = None,
            seeds: str | int | Iterable[int] = range(8), *, out_dir: str | Path,
            config: dict | None = None, resume: bool = True, bolt: str = "learned",
            artifacts: bool = False, batch_seeds: int = 1) -> Plan:
    """Check a sweep (see :func:`sweep` for the arguments) and return its :class:`Plan`;
    nothing is written.

    Raises:
      ValueError: a bad game, task, seed or config (:func:`plan_cells`), an unknown bolt, a
        ``batch_seeds`` that is not an int >= 1, a cell folder holding a run of another
        configuration, or with ``resume=False`` a folder that already holds cells.
    """
    if out_dir is None:
        raise ValueError("a sweep needs out_dir (its cells' folders and the table go there)")
    if bolt not in BOLTS:
        raise ValueError(f"unknown bolt {bolt!r}; valid: {list(BOLTS)}")
    if isinstance(batch_seeds, bool) or not isinstance(batch_seeds, int) or batch_seeds < 1:
        raise ValueError(f"batch_seeds must be an int >= 1, got {batch_seeds!r}")
    cells = plan_cells(game, tasks, seeds, config)
    out = Path(out_dir)
    held = [c.name for c in cells if cell_state(c, out / c.name) != "new"]
    if not resume and held:
        raise ValueError(f"{out} already holds sweep cells ({', '.join(held[:3])}"
                         f"{', ...' if len(held) > 3 else ''}); resume them or choose another "
                         "out folder")
    return Plan(game, list(dict.fromkeys(c.task for c in cells)),
                list(dict.fromkeys(c.seed for c in cells)), dict(config or {}), cells, out,
                bolt, bool(artifacts), batch_seeds)


# --------------------------------------------------------------------------------------------
# running
# --------------------------------------------------------------------------------------------


def sweep(game: str, tasks: str | Iterable[str] | None = None,
          seeds: str | int | Iterable[int] = range(8), *, out_dir: str | Path,
          config: dict | None = None, resume: bool = True, bolt: str = "learned",
          artifacts: bool = False, batch_seeds: int = 1,
          progress: Callable[[str], None] | None = None,
          coordinator_address: str | None = None, num_processes: int | None = None,
          process_id: int | None = None) -> SweepResult:
    """Run every (task, seed) cell of ``game`` through :func:`imitate` and gather one table.

    Args:
      game: a registered game.
      tasks: ``None`` (the game's default task), ``"all"``, ``"a,b"`` or a list of names.
      seeds: ``"0-7"``, ``"0,3,5-6"``, an int or an iterable of ints (:func:`parse_seeds`).
      out_dir: the sweep's folder: ``<out_dir>/<task>/seed<k>/`` per cell (``imitate``'s
        artifacts), ``sweep.json`` and ``sweep.md``. With several processes, the same path
        on each (a shared folder, or each host's own: a process only reads its own cells).
      config: :class:`ImitationConfig` fields applied to every cell (not game, task, seed).
      resume: read the cells already finished and resume the unfinished ones (``False``:
        refuse a folder that holds any cell).
      bolt: the learner's bolt, ``"learned"`` (the pipeline) or ``"true"`` (the true DFA; the
        expert, traces and DFA learning are skipped).
      artifacts: also write each cell's DFA picture, curves and GIF.
      batch_seeds: up to this many of a process's cells of one task train each stage in one
        program, their seeds vmapped and sharded over the process's devices (the expert
        always; the learner where their bolts' DFAs are equal: with ``bolt="true"``, or
        learned DFAs that came out the same): :mod:`rbil_jax.pipeline.batched`. Memory grows
        with it; a batched seed's figures differ from its unbatched run's at the level of
        float rounding. 1 (the default): each cell alone.
      progress: receives progress lines (e.g. ``print``).
      coordinator_address, num_processes, process_id: if given, passed to
        ``jax.distributed.initialize`` (unless the runtime is started already), which must
        come before any JAX computation of the process (a game registered by an imported
        module computes: start the runtime before importing it). Cell ``i``
        goes to process ``i % jax.process_count()``; every process returns the whole table,
        process 0 writes it.

    Returns:
      :class:`SweepResult`.

    Raises:
      ValueError: see :func:`prepare` and :func:`check_runtime`; nothing is written then.
    """
    runtime = (coordinator_address, num_processes, process_id)
    if any(v is not None for v in runtime):  # before anything starts JAX's backend
        check_runtime(*runtime)
        start_runtime(*runtime)
    return run_plan(prepare(game, tasks, seeds, out_dir=out_dir, config=config, resume=resume,
                            bolt=bolt, artifacts=artifacts, batch_seeds=batch_seeds), progress)


def check_runtime(address: str | None, n: int | None, i: int | None) -> None:
    """Check ``jax.distributed.initialize``'s coordinator address, process count and id.

    Raises:
      ValueError: one missing, an address without a port, a count < 1, an id out of range.
    """
    if address is None or n is None or i is None:
        raise ValueError("give coordinator_address, num_processes and process_id together "
                         f"(got {address!r}, {n!r}, {i!r})")
    if not isinstance(address, str) or ":" not in address:
        raise ValueError(f"coordinator_address must be 'host:port', got {address!r}")
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ValueError(f"num_processes must be an int >= 1, got {n!r}")
    if isinstance(i, bool) or not isinstance(i, int) or not 0 <= i < n:
        raise ValueError(f"process_id must be an int in [0, {n}), got {i!r}")


def start_runtime(address: str, n: int, i: int) -> None:
    """``jax.distributed.initialize(address, n, i)`` unless the runtime is started already."""
    import jax

    if not jax.distributed.is_initialized():
        jax.distributed.initialize(address, n, i)


def run_plan(p: Plan, progress: Callable[[str], None] | None = None) -> SweepResult:
    """Run a :class:`Plan`: this process's share of its cells, then the gathered table."""
    import jax

    say = progress or (lambda s: None)
    index, count = jax.process_index(), jax.process_count()
    mine = [i for i in range(len(p.cells)) if i % count == index]
    t0 = time.perf_counter()
    say(f"[sweep] {p.game}: {len(p.cells)} cells ({len(p.tasks)} task(s) x {len(p.seeds)} "
        f"seed(s)); process {index} of {count} runs {len(mine)}")
    batches = run_batches(p, [p.cells[i] for i in mine], say) if p.batch_seeds > 1 else []
    rows, ran, skipped = [], [], []
    for i in mine:
        cell = p.cells[i]
        folder = p.out_dir / cell.name
        state = cell_state(cell, folder)
        if state == "finished":
            skipped.append(cell)
            say(f"[sweep] {cell.name}: finished, read from {folder / 'report.json'}")
            report = read_json(folder / "report.json")
        else:
            ran.append(cell)
            report = _run_cell(p, cell, state == "partial", say)
        rows.append([i, cell_row(cell, report)])
    wall_s, call = time.perf_counter() - t0, next(_CALLS)
    barrier(f"rbil_jax.sweep/{call}/cells done")
    parts = gather({"rows": rows, "wall_s": wall_s, "batches": batches})
    data = table_data(p, parts)
    if index == 0:
        p.out_dir.mkdir(parents=True, exist_ok=True)
        atomic_write_json(p.out_dir / "sweep.json", data)
        atomic_write_text(p.out_dir / "sweep.md", markdown(data))
        say(f"[sweep] wrote {p.out_dir / 'sweep.json'} and sweep.md")
    barrier(f"rbil_jax.sweep/{call}/table written")  # every process returns after the write
    return SweepResult(data, p.out_dir, ran, skipped)


def _run_cell(p: Plan, cell: Cell, resume: bool, say: Callable[[str], None]) -> dict:
    """One cell through :func:`imitate`; ``resume``: continue the run in its folder (a new
    cell starts fresh, so a stale checkpoint is never picked up)."""
    from rbil_jax.pipeline import stages

    given = stages.true_task(cell.config)[1] if p.bolt == "true" else None
    say(f"[sweep] {cell.name}: {'resuming' if resume else 'running'}")
    report = imitate(cell.config, out_dir=p.out_dir / cell.name, resume=resume,
                     learned_dfa=given, progress=lambda s: say(f"[{cell.name}] {s}"),
                     artifacts=p.artifacts)
    return report.data


def run_batches(p: Plan, cells: list[Cell], say: Callable[[str], None]) -> list[dict]:
    """Train the stages that ``cells`` (this process's) can share, up to ``p.batch_seeds``
    cells per program (:func:`rbil_jax.pipeline.batched.train_cells`): first the experts of
    each task's unfinished cells (with the learned bolt), then each cell's DFA
    (:func:`~rbil_jax.pipeline.run.learn_bolt`), then the learners of the cells whose bolts'
    DFAs are equal. Each cell's :func:`imitate` then resumes with those stages trained.

    Returns:
      one entry per batch: ``task``, ``role``, ``seeds``, ``wall_s``, ``devices``.
    """
    from rbil_jax.pipeline import stages
    from rbil_jax.pipeline.run import RunDir, learn_bolt

    states = {c.name: cell_state(c, p.out_dir / c.name) for c in cells}
    todo = [c for c in cells if states[c.name] != "finished"]
    for c in todo:  # each cell's folder as its run opens it (config written, stale files gone)
        RunDir(p.out_dir / c.name, c.config, states[c.name] == "partial")
    true = {c.name: stages.true_task(c.config)[1] for c in todo}
    done: list[dict] = []
    if p.bolt == "learned":
        experts = [c for c in todo if not (p.out_dir / c.name / "expert.json").exists()]
        done += _train_batches(p, "expert", [(c, true[c.name]) for c in experts], say)
        bolts = {c.name: learn_bolt(c.config, out_dir=p.out_dir / c.name, resume=True,
                                    progress=lambda s, c=c: say(f"[{c.name}] {s}"))
                 for c in todo}
    else:
        bolts = true
    learners = [(c, bolts[c.name]) for c in todo if c.config.learner != "continuous"]
    return done + _train_batches(p, "learner", learners, say)


def _train_batches(p: Plan, role: str, pairs: list[tuple[Cell, Any]],
                   say: Callable[[str], None]) -> list[dict]:
    """Train ``role`` for the ``(cell, bolt DFA)`` pairs, a batch per task and DFA of at most
    ``p.batch_seeds`` cells (:func:`_batches`); batches of one cell are left to its run."""
    import jax

    from rbil_jax.pipeline import batched

    groups: dict[tuple[str, str], list[tuple[Cell, Any]]] = {}
    for c, dfa in pairs:
        groups.setdefault((c.task, dfa.to_json()), []).append((c, dfa))
    out = []
    for (task, _), members in groups.items():
        for b in _batches(p, role, [c for c, _ in members], members[0][1]):
            say(f"[sweep] {task}: the {role} of seeds {b.seeds} in one vmapped program")
            wall = batched.train_cells(b, lambda s, t=task: say(f"[{t} {role}s] {s}"))
            out.append({"task": task, "role": role, "seeds": b.seeds, "wall_s": wall,
                        "devices": len(jax.local_devices())})
    return out


def _batches(p: Plan, role: str, members: list[Cell], dfa: Any) -> list[Any]:
    """``members`` (one task's) in runs of ``p.batch_seeds``, as
    :class:`rbil_jax.pipeline.batched.Batch` es of two or more cells. A run whose batch
    checkpoint exists (a killed sweep's) is kept whole; of the others, a cell that holds a
    checkpoint of its own (a killed run of its own) is left to its run."""
    from rbil_jax.pipeline import batched

    def batch(cells: list[Cell]) -> batched.Batch:
        configs = [c.config for c in cells]
        return batched.Batch(role, configs, [p.out_dir / c.name for c in cells], dfa,
                             batched.batch_file(p.out_dir / cells[0].task, role, configs, dfa))

    def runs(cells: list[Cell]) -> list[batched.Batch]:
        return [batch(cells[k:k + p.batch_seeds]) for k in range(0, len(cells), p.batch_seeds)]

    kept = [b for b in runs(members) if b.checkpoint.exists()]
    held = {f for b in kept for f in b.folders}
    rest = [c for c in members if p.out_dir / c.name not in held
            and not (p.out_dir / c.name / "checkpoints" / f"{role}.msgpack").exists()]
    return [b for b in kept + (runs(rest) if rest else []) if len(b.folders) > 1]


def barrier(name: str, timeout_s: float = BARRIER_TIMEOUT_S) -> None:
    """Wait until every process of JAX's multi-process runtime reaches the barrier ``name``
    (the runtime's coordination service, as ``multihost_utils`` and orbax reach it); nothing
    with one process."""
    import jax

    if jax.process_count() == 1:
        return
    from jax._src import distributed

    distributed.global_state.client.wait_at_barrier(name, int(timeout_s * 1000))


def gather(mine: Any) -> list[Any]:
    """Every process's ``mine`` (anything JSON can hold), in process order, on every process:
    its JSON bytes through ``multihost_utils.process_allgather`` (padded to the longest).
    Every process must be ready (:func:`barrier`): gloo waits 30 s at most."""
    import jax

    text = json.dumps(strict(mine), allow_nan=False)
    if jax.process_count() == 1:
        return [json.loads(text)]
    from jax.experimental import multihost_utils

    raw = np.frombuffer(text.encode(), np.uint8)
    sizes = np.asarray(multihost_utils.process_allgather(np.array([raw.size], np.int32)))
    sizes = sizes.reshape(-1)
    buf = np.zeros(int(sizes.max()), np.uint8)
    buf[:raw.size] = raw
    every = np.asarray(multihost_utils.process_allgather(buf))
    return [json.loads(bytes(every[k, :n])) for k, n in enumerate(sizes)]


# --------------------------------------------------------------------------------------------
# the table
# --------------------------------------------------------------------------------------------


def cell_row(cell: Cell, report: dict) -> dict[str, Any]:
    """A cell's row of the table from its ``report.json`` data: success of the learner judged
    by the true DFA (sampled actions, as trained; greedy; judged by its own learned DFA) and of
    the expert, the learned DFA, env steps used and why training stopped, wall time (the
    report's total)."""
    ex, lr, dfa = (report.get(k) or {} for k in ("expert", "learner", "dfa"))
    return strict({
        "task": cell.task, "seed": cell.seed, "dir": cell.name,
        "learner_success": lr.get("success_rate"),
        "learner_success_greedy": lr.get("success_rate_greedy"),
        "learner_success_learned_dfa": lr.get("success_rate_learned_dfa"),
        "expert_success": ex.get("success_rate"),
        "dfa_source": dfa.get("source"), "dfa_states": dfa.get("n_states"),
        "dfa_equivalent_until_accept": dfa.get("equivalent_until_accept"),
        "expert_env_steps": ex.get("env_steps"), "expert_stop": ex.get("stop_reason"),
        "learner_env_steps": lr.get("env_steps"), "learner_stop": lr.get("stop_reason"),
        "wall_s": (report.get("timings_s") or {}).get("total"),
    })


def per_task(rows: list[dict]) -> dict[str, dict[str, Any]]:
    """Per task (in the rows' order): the number of cells, the median and min of the learner's
    and the expert's success (true DFA), the median env steps used, the summed wall time
    (``None`` where no cell has the figure)."""
    out: dict[str, dict[str, Any]] = {}
    for task in dict.fromkeys(r["task"] for r in rows):
        mine = [r for r in rows if r["task"] == task]
        entry: dict[str, Any] = {"cells": len(mine)}
        for who in ("learner", "expert"):
            vals = _values(mine, f"{who}_success")
            entry[f"{who}_success_median"] = statistics.median(vals) if vals else None
            entry[f"{who}_success_min"] = min(vals) if vals else None
            steps = _values(mine, f"{who}_env_steps")
            entry[f"{who}_env_steps_median"] = statistics.median(steps) if steps else None
        walls = _values(mine, "wall_s")
        entry["wall_s"] = sum(walls) if walls else None
        out[task] = entry
    return out


def _values(rows: list[dict], key: str) -> list[float]:
    return [r[key] for r in rows if r.get(key) is not None]


def table_data(p: Plan, parts: list[dict]) -> dict[str, Any]:
    """``sweep.json``'s content from every process's ``{"rows": [[cell index, row]],
    "wall_s", "batches"}``; ``wall_s`` is the slowest process's."""
    rows = dict((i, row) for part in parts for i, row in part["rows"])
    missing = [p.cells[i].name for i in range(len(p.cells)) if i not in rows]
    if missing:
        raise RuntimeError(f"no row gathered for cells {missing}")
    cells = [rows[i] for i in range(len(p.cells))]
    return strict({
        "game": p.game, "tasks": p.tasks, "seeds": p.seeds, "config": p.config,
        "bolt": p.bolt, "batch_seeds": p.batch_seeds, "processes": len(parts), "cells": cells,
        "per_task": per_task(cells),
        "batches": [b for part in parts for b in part.get("batches", [])],
        "wall_s": max(part["wall_s"] for part in parts),
        "process_wall_s": [part["wall_s"] for part in parts],
    })


def markdown(data: dict) -> str:
    """``sweep.md``: the per-task summary, then one row per cell."""
    summary = [[t, e["cells"], _f(e["learner_success_median"]), _f(e["learner_success_min"]),
                _f(e["expert_success_median"]), _f(e["expert_success_min"]),
                _n(e["expert_env_steps_median"]), _n(e["learner_env_steps_median"]),
                _f(e["wall_s"], 0)] for t, e in data["per_task"].items()]
    cells = [[r["task"], r["seed"], _f(r["learner_success"]), _f(r["learner_success_greedy"]),
              _f(r["expert_success"]), _eq(r), _n(r["expert_env_steps"]),
              _n(r["learner_env_steps"]), _f(r["wall_s"], 0)] for r in data["cells"]]
    bolt = ("its learned DFA" if data["bolt"] == "learned"
            else "the true DFA (expert, traces and DFA learning skipped)")
    return "\n".join([
        f"# Sweep: {data['game']}, {len(data['tasks'])} task(s) x {len(data['seeds'])} seed(s)",
        "",
        f"Seeds {_seed_text(data['seeds'])}; config {json.dumps(data['config'], sort_keys=True)}; "
        f"the learner's bolt: {bolt}; {data['processes']} process(es); wall "
        f"{data['wall_s']:.0f} s (the slowest process). Success is judged by the true DFA on "
        "the config's evaluation episodes (sampled actions, as trained); `-` where a figure is "
        "undefined (null in sweep.json)." + _batches_text(data.get("batches") or []),
        "", "## Per task", "",
        _table(["task", "cells", "learner success median", "learner min",
                "expert success median", "expert min", "expert env steps (median)",
                "learner env steps (median)", "wall s (cells)"], summary),
        "", "## Per cell", "",
        _table(["task", "seed", "learner success", "greedy", "expert success",
                "DFA ≡ true until accept (states)", "expert env steps", "learner env steps",
                "wall s"], cells),
        "",
    ])


def _batches_text(batches: list[dict]) -> str:
    """The markdown's note of the stages trained with seeds vmapped ("" if none)."""
    if not batches:
        return ""
    done = "; ".join(f"{b['task']} {b['role']}s of seeds {_seed_text(b['seeds'])} "
                     f"({b['wall_s']:.0f} s, {b['devices']} device(s))" for b in batches)
    return (f" Trained with seeds vmapped in one program: {done}. A batched cell's wall time "
            "leaves its batches out.")


def _table(header: list[str], rows: list[list[Any]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(x) for x in row) + " |" for row in rows]
    return "\n".join(lines)


def _f(x: float | None, digits: int = 3) -> str:
    return "-" if x is None else f"{x:.{digits}f}"


def _n(x: float | None) -> str:
    return "-" if x is None else f"{int(x):,}"


def _eq(row: dict) -> str:
    if row["dfa_source"] != "learned":
        return f"{row['dfa_source'] or '-'} DFA"
    return f"{row['dfa_equivalent_until_accept']} ({row['dfa_states']})"


def _seed_text(seeds: list[int]) -> str:
    if len(seeds) > 2 and seeds == list(range(seeds[0], seeds[-1] + 1)):
        return f"{seeds[0]}-{seeds[-1]}"
    return ", ".join(map(str, seeds))

"""Sweeps: a grid of (task, seed) cells of one game, each an :func:`~rbil_jax.pipeline.run.imitate`
run in its own folder ``<out>/<task>/seed<k>/``, gathered into one table (``sweep.json``,
``sweep.md``).

- Resumable: a cell whose ``report.json`` is written under the same config digest is read, not
  rerun; an unfinished cell resumes stage by stage (``imitate``'s own resume).
- Across processes and hosts, through JAX's multi-process runtime (``jax.distributed``):
  process ``i`` of ``n`` runs the cells ``cells[i::n]``, posts its rows to the runtime's
  key-value store and waits at the runtime's barrier; every process then holds the whole table,
  and process 0 writes it.
- Seeds vmapped (``vmap=True``): the stage whose bolt all seeds of a task share (the expert's,
  on the true DFA; with ``bolt="true"`` the learner's) is trained for those seeds in one
  ``jax.vmap`` (:func:`rbil_jax.pipeline.seeds.train_chunked_seeds`), the seed axis sharded
  over the process's devices; each seed's run goes to its cell's checkpoint, which the cell's
  ``imitate`` then resumes from. A vmapped seed's numbers are not bit-identical to a lone run
  of that seed (float reassociation). Off by default.

See docs/sweep.md.
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import shutil
import statistics
import time
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

from rbil_jax.io import atomic_write_json, atomic_write_text, read_json, strict
from rbil_jax.pipeline.config import ImitationConfig
from rbil_jax.pipeline.games import get_game
from rbil_jax.pipeline.run import imitate

#: the sweep's own axes, not settable through ``config``
AXES = ("game", "task", "seed", "formula", "logic")
#: the learner's bolt: the DFA each cell learns (the paper's pipeline), or the true DFA
#: (expert, traces and DFA learning skipped: the learner stage alone)
BOLTS = ("learned", "true")
#: the stage keys of :func:`imitate` (``jax.random.split(PRNGKey(seed), 6)[i]``) and its
#: checkpoint names: what a vmapped stage writes for the cell's ``imitate`` to resume from
STAGE_KEY = {"expert": 0, "learner": 4}
MAX_SEED = 2**31 - 1
#: how long a process waits at the runtime's barrier for the others to finish their cells
BARRIER_TIMEOUT_S = 7 * 24 * 3600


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


@dataclasses.dataclass
class SweepResult:
    """What :func:`sweep` returns: ``data`` is what ``sweep.json`` holds.

    Attributes:
      data: ``game``, ``tasks``, ``seeds``, ``config``, ``bolt``, ``vmap``, ``processes``,
        ``cells`` (one row per cell, in task then seed order), ``per_task``, ``wall_s``.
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
        out = list(seeds)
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
        g.task(t)
    twice = sorted({t for t in names if names.count(t) > 1})
    if twice:
        raise ValueError(f"tasks given twice: {twice}")
    return names


def plan(game: str, tasks: str | Iterable[str] | None, seeds: str | int | Iterable[int],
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


# --------------------------------------------------------------------------------------------
# the table
# --------------------------------------------------------------------------------------------


def cell_row(cell: Cell, report: dict) -> dict[str, Any]:
    """A cell's row of the table from its ``report.json`` data: success of the learner judged
    by the true DFA (sampled actions, as trained; greedy; judged by its own learned DFA) and of
    the expert, the learned DFA, env steps used and why training stopped, wall time (the sum
    of the report's stage times)."""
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
        f"the learner's bolt: {bolt}; seeds vmapped: {data['vmap']}; "
        f"{data['processes']} process(es); wall {data['wall_s']:.0f} s. Success is judged by "
        "the true DFA on the config's evaluation episodes (sampled actions, as trained); "
        "`-` where a figure is undefined (null in sweep.json).",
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
    if seeds == list(range(seeds[0], seeds[-1] + 1)) and len(seeds) > 2:
        return f"{seeds[0]}-{seeds[-1]}"
    return ", ".join(map(str, seeds))


# --------------------------------------------------------------------------------------------
# planning: every check before anything is written
# --------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Plan:
    """A checked sweep, not yet run (:func:`prepare`; :func:`run_plan` runs it).

    Attributes:
      cells: every cell, task by task and seed by seed; states: each cell's
        :func:`cell_state` by name, when planned.
      runtime: ``(coordinator_address, num_processes, process_id)`` to start JAX's
        multi-process runtime with, or ``None`` (single process, or already started).
    """

    game: str
    tasks: list[str]
    seeds: list[int]
    config: dict
    cells: list[Cell]
    out_dir: Path
    states: dict[str, str]
    bolt: str = "learned"
    vmap: bool = False
    max_batch: int = 8
    artifacts: bool = False
    runtime: tuple[str, int, int] | None = None
    barrier_timeout_s: float = BARRIER_TIMEOUT_S


def prepare(game: str, tasks: str | Iterable[str] | None = None,
            seeds: str | int | Iterable[int] = range(8), *, out_dir: str | Path,
            config: dict | None = None, resume: bool = True, bolt: str = "learned",
            vmap: bool = False, max_batch: int = 8, artifacts: bool = False,
            coordinator_address: str | None = None, num_processes: int | None = None,
            process_id: int | None = None,
            barrier_timeout_s: float = BARRIER_TIMEOUT_S) -> Plan:
    """Check a sweep (see :func:`sweep` for the arguments) and return its :class:`Plan`;
    nothing is written and JAX is not started.

    Raises:
      ValueError: a bad game, task, seed or config (:func:`plan`), a bad choice or count, a
        cell folder holding a run of another configuration, with ``resume=False`` a folder that
        already holds cells, or an incomplete or inconsistent multi-process triple.
    """
    if out_dir is None:
        raise ValueError("a sweep needs out_dir (its cells' folders and the table go there)")
    if bolt not in BOLTS:
        raise ValueError(f"unknown bolt {bolt!r}; valid: {list(BOLTS)}")
    if isinstance(max_batch, bool) or not isinstance(max_batch, int) or max_batch < 1:
        raise ValueError(f"max_batch must be an int >= 1, got {max_batch!r}")
    if not barrier_timeout_s > 0:
        raise ValueError(f"barrier_timeout_s must be > 0, got {barrier_timeout_s!r}")
    runtime = _check_runtime(coordinator_address, num_processes, process_id)
    cells = plan(game, tasks, seeds, config)
    out = Path(out_dir)
    states = {c.name: cell_state(c, out / c.name) for c in cells}
    held = [n for n, s in states.items() if s != "new"]
    if not resume and held:
        raise ValueError(f"{out} already holds sweep cells ({', '.join(held[:3])}"
                         f"{', ...' if len(held) > 3 else ''}); resume them or choose another "
                         "out folder")
    return Plan(game, list(dict.fromkeys(c.task for c in cells)),
                list(dict.fromkeys(c.seed for c in cells)), dict(config or {}), cells, out,
                states, bolt, bool(vmap), max_batch, bool(artifacts), runtime,
                float(barrier_timeout_s))


def _check_runtime(address: str | None, n: int | None, i: int | None
                   ) -> tuple[str, int, int] | None:
    given = (address, n, i)
    if all(v is None for v in given):
        return None
    if any(v is None for v in given):
        raise ValueError("give coordinator_address, num_processes and process_id together "
                         f"(got {address!r}, {n!r}, {i!r})")
    if not isinstance(address, str) or ":" not in address:
        raise ValueError(f"coordinator_address must be 'host:port', got {address!r}")
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ValueError(f"num_processes must be an int >= 1, got {n!r}")
    if isinstance(i, bool) or not isinstance(i, int) or not 0 <= i < n:
        raise ValueError(f"process_id must be an int in [0, {n}), got {i!r}")
    return address, n, i


# --------------------------------------------------------------------------------------------
# running
# --------------------------------------------------------------------------------------------

_CALLS = itertools.count()  # one tag per sweep call: every process calls sweep alike


def sweep(game: str, tasks: str | Iterable[str] | None = None,
          seeds: str | int | Iterable[int] = range(8), *, out_dir: str | Path,
          config: dict | None = None, resume: bool = True, bolt: str = "learned",
          vmap: bool = False, max_batch: int = 8, artifacts: bool = False,
          progress: Callable[[str], None] | None = None,
          coordinator_address: str | None = None, num_processes: int | None = None,
          process_id: int | None = None,
          barrier_timeout_s: float = BARRIER_TIMEOUT_S) -> SweepResult:
    """Run every (task, seed) cell of ``game`` through :func:`imitate` and gather one table.

    Args:
      game: a registered game.
      tasks: ``None`` (the game's default task), ``"all"``, ``"a,b"`` or a list of names.
      seeds: ``"0-7"``, ``"0,3,5-6"``, an int or an iterable of ints (:func:`parse_seeds`).
      out_dir: the sweep's folder: ``<out_dir>/<task>/seed<k>/`` per cell (``imitate``'s
        artifacts), ``sweep.json`` and ``sweep.md``.
      config: :class:`ImitationConfig` fields applied to every cell (not game, task, seed).
      resume: read the cells already finished and resume the unfinished ones (``False``:
        refuse a folder that holds any cell).
      bolt: the learner's bolt, ``"learned"`` (the pipeline) or ``"true"`` (the true DFA; the
        expert, traces and DFA learning are skipped).
      vmap: train the stage whose bolt every seed of a task shares (the expert's, or with
        ``bolt="true"`` the learner's) for up to ``max_batch`` seeds in one ``jax.vmap``,
        sharded over this process's devices. Not bit-identical to lone runs.
      artifacts: also write each cell's DFA picture, curves and GIF.
      progress: receives progress lines (e.g. ``print``).
      coordinator_address, num_processes, process_id: start JAX's multi-process runtime
        (``jax.distributed.initialize``) before anything else; or start it yourself. Process
        ``i`` of ``n`` runs ``cells[i::n]``; all wait for each other (at most
        ``barrier_timeout_s``); every process returns the whole table, process 0 writes it.

    Returns:
      :class:`SweepResult`.

    Raises:
      ValueError: see :func:`prepare`; nothing is written then.
    """
    return run_plan(prepare(game, tasks, seeds, out_dir=out_dir, config=config, resume=resume,
                            bolt=bolt, vmap=vmap, max_batch=max_batch, artifacts=artifacts,
                            coordinator_address=coordinator_address,
                            num_processes=num_processes, process_id=process_id,
                            barrier_timeout_s=barrier_timeout_s), progress)


def run_plan(p: Plan, progress: Callable[[str], None] | None = None) -> SweepResult:
    """Run a :class:`Plan`: this process's share of its cells, then the gathered table."""
    import jax

    say = progress or (lambda s: None)
    if p.runtime is not None and not jax.distributed.is_initialized():
        jax.distributed.initialize(*p.runtime)
    index, count = jax.process_index(), jax.process_count()
    mine = p.cells[index::count]
    t0 = time.perf_counter()
    say(f"[sweep] {p.game}: {len(p.cells)} cells ({len(p.tasks)} task(s) x {len(p.seeds)} "
        f"seed(s)); process {index} of {count} runs {len(mine)}")
    p.out_dir.mkdir(parents=True, exist_ok=True)
    vmap_s = _vmap_stages(p, mine, say) if p.vmap else {}
    rows, ran, skipped = {}, [], []
    for cell in mine:
        folder = p.out_dir / cell.name
        if cell_state(cell, folder) == "finished":
            skipped.append(cell)
            say(f"[sweep] {cell.name}: finished, read from {folder / 'report.json'}")
            report = read_json(folder / "report.json")
        else:
            ran.append(cell)
            report = _run_cell(p, cell, say)
        rows[p.cells.index(cell)] = cell_row(cell, report)
    mine_out = {"rows": sorted(rows.items()), "wall_s": time.perf_counter() - t0,
                "vmap_s": vmap_s}
    tag = f"rbil_sweep/{next(_CALLS)}"
    parts = _gather(mine_out, index, count, p.barrier_timeout_s, tag)
    data = _data(p, parts)
    if index == 0:
        atomic_write_json(p.out_dir / "sweep.json", data)
        atomic_write_text(p.out_dir / "sweep.md", markdown(data))
        say(f"[sweep] wrote {p.out_dir / 'sweep.json'} and sweep.md")
    _barrier(f"{tag}/written", count, p.barrier_timeout_s)
    return SweepResult(data, p.out_dir, ran, skipped)


def _run_cell(p: Plan, cell: Cell, say: Callable[[str], None]) -> dict:
    """One cell through :func:`imitate` (resumed stage by stage from its folder)."""
    from rbil_jax.pipeline import stages

    folder = p.out_dir / cell.name
    _clear_if_new(cell, folder)
    given = stages.true_task(cell.config)[1] if p.bolt == "true" else None
    say(f"[sweep] {cell.name}: running")
    report = imitate(cell.config, out_dir=folder, resume=True, learned_dfa=given,
                     progress=lambda s: say(f"[{cell.name}] {s}"), artifacts=p.artifacts)
    return report.data


def _clear_if_new(cell: Cell, folder: Path) -> bool:
    """Whether the cell is new; if so its stale checkpoints (a run without ``config.json``)
    are removed: a fresh run never picks one up."""
    if cell_state(cell, folder) != "new":
        return False
    shutil.rmtree(folder / "checkpoints", ignore_errors=True)
    return True


def _data(p: Plan, parts: list[dict]) -> dict[str, Any]:
    """``sweep.json``'s content from every process's rows."""
    rows = dict(r for part in parts for r in (tuple(x) for x in part["rows"]))
    cells = [rows[i] for i in sorted(rows)]
    vmap_s: dict[str, float] = {}
    for part in parts:
        for task, s in part["vmap_s"].items():
            vmap_s[task] = vmap_s.get(task, 0.0) + s
    return strict({
        "game": p.game, "tasks": p.tasks, "seeds": p.seeds, "config": p.config,
        "bolt": p.bolt, "vmap": p.vmap, "processes": len(parts),
        "cells": cells, "per_task": per_task(cells),
        "wall_s": max(part["wall_s"] for part in parts),
        "process_wall_s": [part["wall_s"] for part in parts], "vmap_stage_s": vmap_s,
    })


def _vmap_stages(p: Plan, mine: list[Cell], say: Callable[[str], None]) -> dict[str, float]:
    """The vmapped stage of each task's unfinished cells (in batches of ``p.max_batch``):
    the expert's (cells whose expert is not written yet) or, with the true DFA as bolt, the
    learner's (grid learners). Returns the seconds spent per task."""
    role = "learner" if p.bolt == "true" else "expert"
    groups: dict[str, list[Cell]] = {}
    for cell in mine:
        folder = p.out_dir / cell.name
        if cell_state(cell, folder) == "finished":
            continue
        if role == "learner" and cell.config.learner != "grid":
            continue
        if role == "expert" and all((folder / n).exists() for n in ("expert.json",
                                                                     "traces.json")):
            continue
        groups.setdefault(cell.task, []).append(cell)
    seconds = {}
    for task, group in groups.items():
        t0 = time.perf_counter()
        for i in range(0, len(group), p.max_batch):
            batch = group[i:i + p.max_batch]
            if len(batch) > 1:
                _vmap_stage(p, role, batch, say)
        seconds[task] = time.perf_counter() - t0
    return seconds


def _vmap_stage(p: Plan, role: str, batch: list[Cell], say: Callable[[str], None]) -> None:
    """Train ``role`` for the seeds of ``batch`` (one task) in one vmap, as
    :func:`rbil_jax.pipeline.stages.train_bolted` would for each, into each cell's checkpoint
    (its ``config.json`` written first, as ``imitate`` writes it)."""
    import jax

    from rbil_jax.learners.ppo import make_train
    from rbil_jax.pipeline import stages
    from rbil_jax.pipeline.config import ppo_config
    from rbil_jax.pipeline.seeds import train_chunked_seeds

    cfg = batch[0].config
    _, true_dfa = stages.true_task(cfg)
    game = get_game(cfg.game)
    env, params = game.make_env(role, cfg.env_kwargs)
    pcfg = ppo_config(game.env_name(role), cfg.expert_ppo if role == "expert" else
                      cfg.learner_ppo, cfg.quick)
    trainer = make_train(pcfg, stages.bolted(env, true_dfa, cfg, pcfg.gamma), params,
                         devices=jax.local_devices()[:1])
    keys = [jax.random.split(jax.random.PRNGKey(c.config.seed), 6)[STAGE_KEY[role]]
            for c in batch]
    ckpts = []
    for c in batch:
        folder = p.out_dir / c.name
        if _clear_if_new(c, folder):
            atomic_write_json(folder / "config.json", {"config": c.config.to_dict(),
                                                       "digest": c.config.digest()})
        ckpts.append(folder / "checkpoints" / f"{role}.msgpack")
    say(f"[sweep] {cfg.task_name}: the {role}s of seeds {[c.seed for c in batch]} in one vmap")
    train_chunked_seeds(trainer, pcfg.num_updates, keys, ckpts, cfg.chunk_updates, cfg.budget,
                        progress=say, label=f"{cfg.task_name} {role}")


# --------------------------------------------------------------------------------------------
# JAX's multi-process runtime: its key-value store and barrier
# --------------------------------------------------------------------------------------------


def _client():
    """The runtime's coordination-service client (``jax.distributed``'s; orbax reads it the
    same way)."""
    from jax._src import distributed

    if distributed.global_state.client is None:
        raise RuntimeError("JAX's multi-process runtime is not started")
    return distributed.global_state.client


def _gather(mine: dict, index: int, count: int, timeout_s: float, tag: str) -> list[dict]:
    """Every process's ``mine`` (JSON), in process order: each posts its own to the
    runtime's key-value store and waits at its barrier, then reads the others'."""
    if count == 1:
        return [json.loads(json.dumps(strict(mine), allow_nan=False))]
    client, ms = _client(), int(timeout_s * 1000)
    client.key_value_set(f"{tag}/{index}", json.dumps(strict(mine), allow_nan=False))
    client.wait_at_barrier(f"{tag}/done", ms)
    return [json.loads(client.blocking_key_value_get(f"{tag}/{i}", ms)) for i in range(count)]


def _barrier(name: str, count: int, timeout_s: float) -> None:
    if count > 1:
        _client().wait_at_barrier(name, int(timeout_s * 1000))


# --------------------------------------------------------------------------------------------
# the command line: rbil sweep
# --------------------------------------------------------------------------------------------


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add ``rbil sweep`` to the ``rbil`` command's subparsers."""
    p = subparsers.add_parser(
        "sweep", help="a grid of (task, seed) pipeline runs of one game, resumable, split over "
        "processes; one table (sweep.json, sweep.md)")
    p.add_argument("game", help="a registered game (or one that --import registers)")
    p.add_argument("--tasks", help="comma-separated task names, or 'all' (default: the game's "
                   "default task)")
    p.add_argument("--seeds", default="0-7", help="a range '0-7' or a list '0,3,5-6' "
                   "(default 0-7)")
    p.add_argument("--out", help="the sweep's folder (default runs/<game>-sweep-<time>; "
                   "required with several processes)")
    p.add_argument("--quick", action="store_true", help="tiny budgets (smoke runs)")
    p.add_argument("--episodes", type=int, help="expert episodes for traces")
    p.add_argument("--config", help="a JSON object of ImitationConfig fields for every cell, "
                   "e.g. '{\"algorithm\": \"edsm\", \"n_episodes\": 500}'")
    p.add_argument("--bolt", choices=BOLTS, default="learned",
                   help="the learner's bolt: the DFA each cell learns (default) or the true DFA "
                   "(the learner stage alone)")
    p.add_argument("--vmap", action="store_true",
                   help="train the stage whose bolt the seeds of a task share in one jax.vmap "
                   "(not bit-identical to lone runs; see docs/sweep.md)")
    p.add_argument("--max-batch", dest="max_batch", type=int, default=8,
                   help="seeds per vmap (default 8)")
    p.add_argument("--artifacts", action="store_true",
                   help="also write each cell's DFA picture, curves and GIF")
    p.add_argument("--fresh", action="store_true",
                   help="refuse a folder that already holds cells (default: resume them)")
    p.add_argument("--import", dest="imports", action="append", metavar="MODULE",
                   help="import MODULE first (a module that registers games); repeatable")
    p.add_argument("--coordinator", metavar="HOST:PORT",
                   help="JAX's coordinator (process 0's address), with --num-processes and "
                   "--process-id: jax.distributed.initialize")
    p.add_argument("--num-processes", dest="num_processes", type=int)
    p.add_argument("--process-id", dest="process_id", type=int)
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.set_defaults(func=cmd_sweep)
    return p


def cmd_sweep(args: argparse.Namespace) -> int:
    """``rbil sweep``: every input checked first (a bad one: ``UsageError``, exit code 2,
    nothing written), then the sweep."""
    import datetime

    from rbil_jax.cli import UsageError, _import_modules

    _import_modules(args.imports)
    try:
        config = _cli_config(args)
        if args.out is None and args.coordinator is not None:
            raise ValueError("a multi-process sweep needs --out (the same folder name on "
                             "every process)")
        out = Path(args.out) if args.out else Path("runs") / (
            f"{args.game}-sweep-{datetime.datetime.now().strftime('%Y%m%d-%H%M%S')}")
        p = prepare(args.game, args.tasks, args.seeds, out_dir=out, config=config,
                    resume=not args.fresh, bolt=args.bolt, vmap=args.vmap,
                    max_batch=args.max_batch, artifacts=args.artifacts,
                    coordinator_address=args.coordinator, num_processes=args.num_processes,
                    process_id=args.process_id)
    except ValueError as e:
        raise UsageError(str(e)) from e
    result = run_plan(p, None if args.quiet else print)
    if not args.quiet:
        print(markdown(result.data))
    print(f"wrote {out}/sweep.json")
    return 0


def _cli_config(args: argparse.Namespace) -> dict:
    """The cells' config: ``--config``'s JSON object, then ``--quick`` and ``--episodes``."""
    config: dict = {}
    if args.config is not None:
        try:
            config = json.loads(args.config)
        except json.JSONDecodeError as e:
            raise ValueError(f"--config is not valid JSON: {e}") from e
        if not isinstance(config, dict):
            raise ValueError(f"--config must be a JSON object, got {type(config).__name__}")
    if args.quick:
        config["quick"] = True
    if args.episodes is not None:
        config["n_episodes"] = args.episodes
    return config

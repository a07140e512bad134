"""A sweep's seeds one by one or vmapped: ``rbil sweep GAME --seeds ...`` with ``--batch-seeds 1``
(each cell alone) and ``--batch-seeds N`` (a task's cells train each stage in one program,
their seeds vmapped: ``rbil_jax.pipeline.batched``), taking turns, each sweep the real command
in a fresh process with a fresh compile cache, timed by the wall clock from start to exit.

Per sweep: the wall seconds and each cell's success by the true DFA (expert and learner); the
batched cells' runs are not the one-by-one cells' (a vmapped matmul rounds differently, and
training goes down another path from there), so both columns are shown. The speed-up is the
median of the per-round ratios.

    python -m benchmarks.sweep_batch            # sapientino's default run, seeds 0-3, 2 rounds
    python -m benchmarks.sweep_batch --quick    # seeds 0-1, quick budgets, true bolt, q_crm
    python -m benchmarks.sweep_batch --smoke    # the same, XLA's cheapest code (plumbing)
"""

from __future__ import annotations

import json
import statistics
import tempfile
from pathlib import Path
from typing import Any

from benchmarks.common import md_table, quick_smoke_main, timed_cli

NAME = "sweep_batch"
GAME = "sapientino"
#: ``--quick``: the learner's algorithm (its programs compile fastest; quick sizes the harness)
QUICK = {"learner_algo": "q_crm"}


def command(seeds: str, batch: int, out: Path, small: bool) -> list[str]:
    """The ``rbil sweep`` command line of one sweep."""
    return ["rbil", "sweep", GAME, "--seeds", seeds, "--batch-seeds", str(batch), "--out",
            str(out), "-q", *(["--quick", "--bolt", "true", "--config", json.dumps(QUICK)]
                              if small else [])]


def timed_sweep(seeds: str, batch: int, out: Path, cache: Path, small: bool) -> dict[str, Any]:
    """One sweep in a fresh process with its compile cache in ``cache``: wall seconds and its
    cells' success figures."""
    wall = timed_cli(command(seeds, batch, out, small)[1:], cache)
    data = json.loads((out / "sweep.json").read_text())
    return {"seconds": wall, "batches": data["batches"],
            "cells": [{k: c[k] for k in ("seed", "expert_success", "learner_success",
                                         "learner_env_steps")} for c in data["cells"]]}


def run(quick: bool, smoke: bool = False) -> dict[str, Any]:
    small = quick or smoke
    seeds, batch, n_rounds = ("0-1", 2, 1) if small else ("0-3", 4, 2)
    rounds = []
    for i in range(n_rounds):
        row: dict[str, Any] = {"round": i}
        order = (1, batch) if i % 2 == 0 else (batch, 1)  # taking turns
        for b in order:
            with tempfile.TemporaryDirectory() as tmp:
                kind = "one_by_one" if b == 1 else "batched"
                row[kind] = timed_sweep(seeds, b, Path(tmp) / "sweep", Path(tmp) / "cache",
                                        small)
                print(f"round {i} {kind}: {row[kind]['seconds']:.1f} s", flush=True)
        row["ratio"] = row["one_by_one"]["seconds"] / row["batched"]["seconds"]
        rounds.append(row)
    return {"quick": quick, "smoke": smoke, "game": GAME, "seeds": seeds, "batch_seeds": batch,
            "command": " ".join(command(seeds, batch, Path("DIR"), small)), "rounds": rounds,
            "ratio_median": statistics.median(r["ratio"] for r in rounds)}


def markdown(r: dict[str, Any]) -> str:
    rows = []
    for x in r["rounds"]:
        one, bat = x["one_by_one"], x["batched"]
        succ = "; ".join(
            f"{a['seed']}: {_f(a['learner_success'])} / {_f(b['learner_success'])}"
            for a, b in zip(one["cells"], bat["cells"], strict=True))
        rows.append([x["round"], f"{one['seconds']:.1f}", f"{bat['seconds']:.1f}",
                     f"{x['ratio']:.2f}x", succ])
    return "\n".join([
        "## Sweeps: seeds one by one or vmapped", "",
        f"`{r['command']}` against the same command with `--batch-seeds 1`, taking turns, each "
        "in a fresh process with a fresh compile cache (wall clock from start to exit). Batched, "
        "a task's cells train the expert in one program and the learners whose learned DFAs "
        "are equal in another, their seeds vmapped.", "",
        md_table(["round", "one by one s", "batched s", "speed-up",
                  "learner success per seed (one by one / batched)"], rows), "",
        f"Median per-round speed-up: {r['ratio_median']:.2f}x. The batched cells' runs are "
        "not the one-by-one cells': a vmapped matmul rounds differently, and training goes "
        "down another path from there. Batched stages per round: "
        + "; ".join(f"round {x['round']}: " + ", ".join(
            f"{b['role']}s of seeds {b['seeds'][0]}-{b['seeds'][-1]} "
            f"{b['wall_s']:.0f} s" for b in x["batched"]["batches"]) for x in r["rounds"])
        + ". The rest of each cell (verdicts, traces, DFA learning, probe rounds) runs cell by "
        "cell either way, and a batch runs until its last seed stops (stopped seeds are frozen, "
        "not dropped).",
    ])


def _f(x: float | None) -> str:
    return "-" if x is None else f"{x:.3f}"


if __name__ == "__main__":
    quick_smoke_main(NAME, __doc__, run, markdown)

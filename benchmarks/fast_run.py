"""The fastest end-to-end run: ``rbil run sapientino --expert-algo q_crm --learner-algo q_crm``,
the real command in a fresh process, timed by the wall clock from start to exit.

Each seed runs twice: **cold**, with an empty compile cache (a first run on a machine), then
**warm**, the same command again with the cache the first run filled (``rbil run`` keeps JAX's
persistent compilation cache; see ``rbil_jax.cli.compile_cache_dir``). The learner's success is
the report's, judged by the true DFA. Goal (``benchmarks.common``): <= 20 s at >= 0.95 success,
judged on the cold runs; the warm ones are reported beside them.

    python -m benchmarks.fast_run            # seeds 0-2
    python -m benchmarks.fast_run --quick    # seed 0
    python -m benchmarks.fast_run --smoke    # seed 0, quick budgets (plumbing only)
"""

from __future__ import annotations

import json
import statistics
import tempfile
from pathlib import Path
from typing import Any

from benchmarks.common import (
    FAST_RUN_MAX_S,
    FAST_RUN_SUCCESS,
    md_table,
    quick_smoke_main,
    timed_cli,
)

NAME = "fast_run"
GAME = "sapientino"
ALGOS = ("--expert-algo", "q_crm", "--learner-algo", "q_crm")


def command(seed: int, out: Path, smoke: bool) -> list[str]:
    """The ``rbil run`` command line of one run."""
    return ["rbil", "run", GAME, *ALGOS, "--seed", str(seed), "--out", str(out), "--quiet",
            *(["--quick"] if smoke else [])]


def timed_run(seed: int, out: Path, cache: Path, smoke: bool) -> dict[str, Any]:
    """One run in a fresh process with its compile cache in ``cache``: wall seconds, the
    report's success rates and its own total."""
    wall = timed_cli(command(seed, out, smoke)[1:], cache)
    report = json.loads((out / "report.json").read_text())
    return {"seconds": wall, "report_total_s": report["timings_s"]["total"],
            "expert_success": report["expert"]["success_rate"],
            "learner_success": report["learner"]["success_rate"]}


def run(quick: bool, smoke: bool = False) -> dict[str, Any]:
    seeds = [0] if quick or smoke else [0, 1, 2]
    rows = []
    for seed in seeds:
        with tempfile.TemporaryDirectory() as tmp:
            cache = Path(tmp) / "cache"
            row: dict[str, Any] = {"seed": seed}
            for kind in ("cold", "warm"):
                row[kind] = timed_run(seed, Path(tmp) / kind, cache, smoke)
                print(f"seed {seed} {kind}: {row[kind]['seconds']:.1f} s, learner success "
                      f"{row[kind]['learner_success']:.3f}", flush=True)
            rows.append(row)
    return {"quick": quick, "smoke": smoke, "command": " ".join(command(0, Path("DIR"), smoke)),
            "rows": rows, "cold_median_s": statistics.median(r["cold"]["seconds"] for r in rows),
            "warm_median_s": statistics.median(r["warm"]["seconds"] for r in rows),
            "min_success": min(min(r[k]["learner_success"] for k in ("cold", "warm"))
                               for r in rows)}


def markdown(r: dict[str, Any]) -> str:
    rows = [[x["seed"], f"{x['cold']['seconds']:.1f}", f"{x['warm']['seconds']:.1f}",
             f"{x['cold']['report_total_s']:.1f} / {x['warm']['report_total_s']:.1f}",
             f"{x['cold']['learner_success']:.3f} / {x['warm']['learner_success']:.3f}"]
            for x in r["rows"]]
    met = r["cold_median_s"] <= FAST_RUN_MAX_S and r["min_success"] >= FAST_RUN_SUCCESS
    return "\n".join([
        "## Fastest end-to-end run", "",
        f"`{r['command']}` in a fresh process, wall clock from start to exit (imports, every "
        "stage, the artifacts). Cold: an empty compile cache; warm: the same command again, "
        "with the cache the cold run filled.", "",
        md_table(["seed", "cold s", "warm s", "report total s (cold / warm)",
                  "learner success (cold / warm)"], rows), "",
        f"Goal: <= {FAST_RUN_MAX_S:g} s at >= {FAST_RUN_SUCCESS:g} success, on the cold runs — "
        f"median {r['cold_median_s']:.1f} s cold ({r['warm_median_s']:.1f} s warm), least "
        f"success {r['min_success']:.3f}: " + ("met" if met else "not met") + ".",
    ])


if __name__ == "__main__":
    quick_smoke_main(NAME, __doc__, run, markdown)

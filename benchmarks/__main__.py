"""Run every benchmark and regenerate benchmarks/RESULTS.md.

    python -m benchmarks            # full mode
    python -m benchmarks --quick    # <= 10 minutes on 2 cores, all benchmarks together: each
                                    # module's path at sizes sized for that (XLA's full code
                                    # generation); its figures check plumbing and timing, the
                                    # goals are the full mode's
    python -m benchmarks --smoke    # tiny sizes, seconds each: checks each benchmark runs and
                                    # writes well-formed JSON (into $RBIL_BENCH_RESULTS_DIR or a
                                    # temporary folder, never benchmarks/results; XLA's
                                    # cheapest code generation: compiles are the cost)
    python -m benchmarks --only env_throughput ppo_throughput
    python -m benchmarks --assemble # only rebuild RESULTS.md from the result files

Each benchmark is a module ``benchmarks/<name>.py`` with ``run(quick: bool, ...) -> dict``
(``smoke=True`` for the tiny size) and a command-line entry (``--quick``, ``--smoke``) that
writes ``<name>.json`` and ``<name>.md`` through :func:`benchmarks.common.write_result`; this
runner calls each entry in its own process (so one crash does not affect the next), all of a
run's processes sharing one fresh JAX persistent compile cache (a temporary folder deleted
after the run: a program two modules compile is compiled once, and every run starts cold), then
assembles RESULTS.md: a Goals table (every performance goal of the project, its
figure and met / not met, computed from the JSON results by ``benchmarks.common.goals_for``)
followed by each benchmark's section, each ending with the machine, device, date, mode and
command it was measured with. CPU results are the reference; results measured on an
accelerator (``<name>.<backend>.json``) get their own sections and a column in the Goals table.

The ``pipeline`` benchmark's JSON (``rbil run <game>`` wall time) gives ``"runs": {"<game>":
{"seconds": s}}`` (or ``"goals": [{"id": "pipeline_<game>", ...}]``); until it exists those goals
read "not measured yet". Goal texts and thresholds: ``benchmarks.common``; competitor locations:
options or environment variables only (``benchmarks.common.COMPETITORS``, docs/benchmarks.md).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from benchmarks.common import (
    GOALS,
    RUN_MARK,
    goals_for,
    machine_info,
    machine_label,
    md_table,
    met_text,
    result_mode,
    results_dir,
    run_footer,
    smoke_env,
)

ROOT = Path(__file__).resolve().parent
# in the order RESULTS.md shows them
BENCHMARKS = [
    "ltlf_compile",
    "dfa_learning",
    "env_throughput",
    "ppo_throughput",
    "shaping",
    "presets",
    "ball_ceiling",
    "ball_seeds",
    "sample_efficiency",
    "craft_crm",
    "pipeline",
    "fast_run",
    "default_seeds",
    "sweep_batch",
    "noisy_learning",
    "continuous",
    "third_party",
    "scaling",
    "kill_resume",
    "harness",  # not a module: this runner's own record of a whole run (harness.json)
]
#: how a run's modules compile: one fresh JAX persistent cache, shared by the run's modules
#: and deleted after it (:func:`harness_env`)
COMPILE_CACHE = "one fresh JAX compile cache shared by the run's modules"
HEADLINE = ROOT / "headline.md"  # optional hand-written preface (no figures in it)


def available() -> list[str]:
    return [b for b in BENCHMARKS if (ROOT / f"{b}.py").exists()]


def harness_result(mode: str, modules: list[dict[str, Any]], total_s: float) -> dict[str, Any]:
    """The runner's record of a run of every module: ``modules`` (``name``, ``seconds``,
    ``exit``) in order, ``total_s`` (wall time of the whole run, before the assembly),
    ``complete`` (every available module ran)."""
    return {"mode": mode, "modules": modules, "total_s": total_s,
            "complete": [m["name"] for m in modules] == available(),
            "compile_cache": COMPILE_CACHE}


def harness_markdown(r: dict[str, Any]) -> str:
    """The harness section: the run's total and each module's wall time."""
    from benchmarks.common import goals_for

    rows = [[m["name"], f"{m['seconds']:.1f}", m["exit"]] for m in r["modules"]]
    g = goals_for("harness", r)[0]
    return "\n".join([
        "## harness", "",
        f"`python -m benchmarks --{r['mode']}`: every module in its own process, one after the "
        f"other, then RESULTS.md assembled: {r['total_s']:.0f} s in all. Compiled programs: "
        f"{r.get('compile_cache') or 'no cache shared by the modules'}.", "",
        md_table(["module", "seconds", "exit"], rows), "",
        f"Goal: {g['goal']} — {g['figure']}: {met_text(g['met'])}.",
    ])


def load_results(folder: Path) -> dict[str, dict[str, dict[str, Any]]]:
    """``{benchmark: {backend: json}}`` of the result files in ``folder`` (``cpu`` for
    ``<name>.json``, ``<backend>`` for ``<name>.<backend>.json``); unreadable files skipped
    with a message."""
    from rbil_jax.io import read_json

    out: dict[str, dict[str, dict[str, Any]]] = {}
    for path in sorted(folder.glob("*.json")):
        name, _, backend = path.stem.partition(".")
        if name not in BENCHMARKS:
            continue
        try:
            data = read_json(path)
        except ValueError as e:
            print(f"skipping {path}: {e}", file=sys.stderr)
            continue
        out.setdefault(name, {})[backend or "cpu"] = data
    return out


def goals_table(results: dict[str, dict[str, dict[str, Any]]]) -> str:
    """The Goals table: one row per goal in ``common.GOALS``, from the CPU (reference) results;
    accelerator figures in an extra column when any exist."""
    accel = sorted({b for per in results.values() for b in per if b != "cpu"})
    header = ["goal", "figure (CPU reference)", "met", "measured"]
    header += [f"on {b}" for b in accel]
    rows = []
    cache: dict[tuple[str, str], dict[str, dict]] = {}

    def goals_of(bench: str, backend: str) -> dict[str, dict]:
        if (bench, backend) not in cache:
            data = results.get(bench, {}).get(backend)
            cache[bench, backend] = {} if data is None else {
                g["id"]: g for g in goals_for(bench, data)}
        return cache[bench, backend]

    for gid, bench, text in GOALS:
        data = results.get(bench, {}).get("cpu")
        g = goals_of(bench, "cpu").get(gid)
        if data is None or g is None:
            cmd = "python -m benchmarks --quick" if bench == "harness" else \
                f"python -m benchmarks.{bench}"
            row = [text, "not measured yet", "not measured", f"run `{cmd}`"]
        else:
            m = data.get("machine", {})
            row = [text, g["figure"], met_text(g["met"]),
                   f"{bench} ({result_mode(data)}), {g.get('measured', m.get('date', '?'))}"]
        for b in accel:
            ga = goals_of(bench, b).get(gid)
            row.append("—" if ga is None else f"{ga['figure']} ({met_text(ga['met'])})")
        rows.append(row)
    return md_table(header, rows)


def _section(name: str, backend: str, data: dict[str, Any] | None, folder: Path) -> str:
    stem = name if backend == "cpu" else f"{name}.{backend}"
    md_path = folder / f"{stem}.md"
    if md_path.exists():
        md = md_path.read_text().rstrip()
    else:
        md = f"## {name}\n\n(no markdown section in {md_path.name})"
    if md.startswith("### "):  # every section is a level-2 heading in RESULTS.md
        md = md[1:]
    if backend != "cpu":
        head, _, body = md.partition("\n")
        md = (f"{head} — on {backend}\n\n**Measured on an accelerator ({backend}); the CPU "
              f"section above is the reference.**\n{body}")
    if RUN_MARK not in md and data is not None:
        md += "\n\n" + run_footer(data)
    return md + "\n"


def assemble(path: Path | None = None, folder: Path | None = None) -> Path:
    """Write RESULTS.md (default ``benchmarks/RESULTS.md``; for a redirected or smoke results
    folder, ``<folder>/RESULTS.md``) from the result files in ``folder``."""
    from rbil_jax.io import atomic_write_text

    folder = Path(folder) if folder is not None else results_dir()
    if path is None:
        path = ROOT / "RESULTS.md" if folder.resolve() == (ROOT / "results").resolve() \
            else folder / "RESULTS.md"
    results = load_results(folder)
    m = machine_info()
    parts = [
        "# Benchmark results\n",
        "Generated by `python -m benchmarks --assemble` from `benchmarks/results/*.json` and "
        "`*.md`; each section names its own machine, device, date, mode and command. Do not "
        "edit by hand: rerun the benchmark (`python -m benchmarks [--quick]`). Figures are "
        "median and min–max over repeats; CPU figures are the reference.\n",
        f"Last assembled on: {machine_label(m)}; {m['date']}.\n",
        *([HEADLINE.read_text().rstrip() + "\n"] if HEADLINE.exists() else []),
        "## Goals\n",
        goals_table(results) + "\n",
    ]
    for name in BENCHMARKS:
        per = results.get(name, {})
        if not per:
            if (ROOT / f"{name}.py").exists() or name in ("pipeline", "harness"):
                cmd = "--quick" if name == "harness" else f".{name}"
                parts.append(f"## {name}\n\nNot measured yet: run `python -m benchmarks"
                             f"{cmd}`.\n")
            continue
        for backend in sorted(per, key=lambda b: (b != "cpu", b)):
            parts.append(_section(name, backend, per[backend], folder))
    return atomic_write_text(path, "\n".join(parts))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks", description=__doc__.split("\n")[0])
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--quick", action="store_true", help="<= ~10 min on 2 cores in all")
    mode.add_argument("--smoke", action="store_true",
                      help="tiny sizes into $RBIL_BENCH_RESULTS_DIR or a temporary folder")
    mode.add_argument("--assemble", action="store_true", help="only rebuild RESULTS.md")
    p.add_argument("--only", nargs="*", default=None, metavar="NAME")
    args = p.parse_args(argv)
    if args.assemble:
        print(f"wrote {assemble()}")
        return 0
    names = args.only or available()
    unknown = sorted(set(names) - set(available()))
    if unknown:
        print(f"unknown benchmark(s) {unknown}; available: {available()}", file=sys.stderr)
        return 2
    folder = results_dir(args.smoke)
    with tempfile.TemporaryDirectory(prefix="rbil-harness-xla-") as cache:
        env = harness_env(folder, Path(cache), args.smoke)
        failed, timed, total_s = run_modules(names, args, env)
    if args.only is None:  # a run of every module: its own record, then the assembly
        from benchmarks.common import write_result

        mode = "smoke" if args.smoke else "quick" if args.quick else "full"
        r = harness_result(mode, timed, total_s)
        write_result("harness", r, harness_markdown(r), smoke=args.smoke)
        print(f"== harness: {r['total_s']:.1f} s", flush=True)
    print(f"wrote {assemble(folder=folder)}")
    if failed:
        print(f"failed: {failed}", file=sys.stderr)
        return 1
    return 0


def harness_env(folder: Path, cache: Path, smoke: bool) -> dict[str, str]:
    """The modules' environment: results into ``folder``, and one JAX persistent compile cache
    for the whole run, the fresh folder ``cache`` (:data:`COMPILE_CACHE`): a program that two
    modules compile (the quick Sapientino pipeline, say) compiles once per run, and every run
    starts cold. A cache of the caller's (``JAX_COMPILATION_CACHE_DIR``) is not used."""
    env = {**os.environ, "RBIL_BENCH_RESULTS_DIR": str(folder),
           "JAX_COMPILATION_CACHE_DIR": str(cache)}
    return smoke_env(env) if smoke else env


def run_modules(names: list[str], args: argparse.Namespace,
                env: dict[str, str]) -> tuple[list[str], list[dict[str, Any]], float]:
    """Each module's entry in its own process, one after the other: ``(failed names, [{name,
    seconds, exit}], total seconds)``."""
    failed, timed = [], []
    t_all = time.perf_counter()
    for name in names:
        cmd = [sys.executable, "-m", f"benchmarks.{name}"]
        if args.smoke:
            cmd.append("--smoke")
        elif args.quick:
            cmd.append("--quick")
        print(f"== {' '.join(cmd)}", flush=True)
        t0 = time.perf_counter()
        rc = subprocess.call(cmd, cwd=ROOT.parent, env=env)
        seconds = time.perf_counter() - t0
        print(f"== {name}: exit {rc} in {seconds:.1f} s", flush=True)
        timed.append({"name": name, "seconds": seconds, "exit": rc})
        if rc:
            failed.append(name)
    return failed, timed, time.perf_counter() - t_all


if __name__ == "__main__":
    sys.exit(main())

"""Shared benchmark helpers: machine description, repeated timing, result files, goals.

Result files: ``write_result(name, result, markdown)`` writes ``<dir>/<name>.json`` (the result
plus ``machine`` and ``mode``) and ``<dir>/<name>.md`` (its RESULTS.md section, with a standard
``Run:`` footer naming the machine, device, date, mode and command). ``<dir>`` is
``$RBIL_BENCH_RESULTS_DIR`` when set, else ``benchmarks/results`` -- except for smoke runs,
which never write there (they go to ``$TMPDIR/rbil_bench_smoke`` unless the variable is set).
CPU figures are the reference: a run whose JAX backend is not the CPU writes
``<name>.<backend>.json`` / ``.md`` instead (e.g. ``scaling.gpu.json``), beside the CPU files.

Goals: every project performance goal has a stable id in :data:`GOALS`; each benchmark's JSON
carries ``"goals": [{"id", "goal", "figure", "met", ...}]`` (``met`` is ``None`` when not
measured, e.g. a competitor is not installed), computed by :func:`goals_for` from the raw
figures, so ``python -m benchmarks --assemble`` can rebuild the Goals table from old results.
Every goal's threshold is defined here once (:data:`LTLF_TIME_S` ... :data:`CONTINUOUS_SUCCESS`);
the goal texts, the derivers and the benchmark modules read them.

Competitors (flloat, ltlf2dfa, dfa-identify, PureJaxRL) live outside the repository, wherever the
user installed them: each :class:`Competitor` of :data:`COMPETITORS` is found through its
command-line option or else its environment variable (:func:`locate`), never through a default
path. One that is not given, or not found where given, is "not measured" (``met`` ``None``), and
the benchmark still succeeds. Results name a competitor by name and version or commit
(:func:`describe_competitor`), never by its path, and the recorded command line shows a
competitor option's value as ``<path>``.
"""

from __future__ import annotations

import datetime as _dt
import functools
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

BENCH_DIR = Path(__file__).resolve().parent
DEFAULT_RESULTS_DIR = BENCH_DIR / "results"
# RBIL_BENCH_RESULTS_DIR redirects results (the CI smoke test writes to a temporary folder)
RESULTS_DIR = Path(os.environ.get("RBIL_BENCH_RESULTS_DIR", DEFAULT_RESULTS_DIR))
SMOKE_DIR = Path(tempfile.gettempdir()) / "rbil_bench_smoke"


# smoke runs check the harness, not speed: XLA's cheapest CPU code generation halves compiles
SMOKE_XLA_FLAGS = "--xla_backend_optimization_level=0 --xla_llvm_disable_expensive_passes=true"

# L* (ours and AALpy's, in dfa_learning and pipeline) gives up once a hypothesis exceeds this
# many states: with the open or closed oracle it can overfit and grow to thousands of states on
# 1000 traces over 16-64 symbols (hours); such runs are recorded as "capped"
LSTAR_MAX_STATES = 300


def smoke_env(env: dict[str, str] | None = None) -> dict[str, str]:
    """``env`` (default ``os.environ``) with :data:`SMOKE_XLA_FLAGS` appended to XLA_FLAGS."""
    env = dict(os.environ if env is None else env)
    env["XLA_FLAGS"] = f"{env.get('XLA_FLAGS', '')} {SMOKE_XLA_FLAGS}".strip()
    return env


def results_dir(smoke: bool = False) -> Path:
    """Where results go: ``$RBIL_BENCH_RESULTS_DIR`` if set; else a temporary folder for smoke
    runs (so they never overwrite real results) and ``benchmarks/results`` otherwise."""
    env = os.environ.get("RBIL_BENCH_RESULTS_DIR")
    if env:
        return Path(env)
    return SMOKE_DIR if smoke else DEFAULT_RESULTS_DIR


# --------------------------------------------------------------------------------------------
# competitors: found through an option or an environment variable, never a default path
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Competitor:
    """Where a benchmark finds a competitor installed outside the repository.

    Attributes:
        name: its name in tables and messages (``"PureJaxRL"``).
        option: the command-line option giving its location (``"--purejaxrl"``).
        env_var: the environment variable read when the option is not given.
        help: what the location is (a venv's python, a clone's folder).
        dist: its pip distribution, whose version :func:`describe_competitor` records (``None``
            for a git clone: its commit is recorded instead).
        aliases: older spellings of ``option``, still accepted.
    """

    name: str
    option: str
    env_var: str
    help: str
    dist: str | None = None
    aliases: tuple[str, ...] = ()


FLLOAT = Competitor("flloat", "--flloat-python", "RBIL_FLLOAT_PYTHON",
                    "python of a venv with flloat==0.3.0", dist="flloat")
LTLF2DFA = Competitor("ltlf2dfa", "--ltlf2dfa-python", "RBIL_LTLF2DFA_PYTHON",
                      "python of a venv with ltlf2dfa (needs mona on PATH)", dist="ltlf2dfa")
DFA_IDENTIFY = Competitor("dfa-identify", "--dfaid-python", "RBIL_DFAID_PYTHON",
                          "python of a venv with dfa-identify", dist="dfa-identify",
                          aliases=("--competitor-python",))
PUREJAXRL = Competitor("PureJaxRL", "--purejaxrl", "RBIL_PUREJAXRL_PATH",
                       "folder holding PureJaxRL's ppo.py (the clone's purejaxrl/ folder)")
PUREJAXRL_PYTHON = Competitor("PureJaxRL's python", "--purejaxrl-python",
                              "RBIL_PUREJAXRL_PYTHON",
                              "python of a venv with distrax that sees this project's jax",
                              aliases=("--competitor-python",))
REWARD_MACHINES = Competitor("reward_machines", "--reward-machines", "RBIL_REWARD_MACHINES_PATH",
                             "a checkout of RodrigoToroIcarte/reward_machines")
BASELINE = Competitor("rbil_jax at an earlier commit", "--baseline-tree", "RBIL_BASELINE_TREE",
                      "a checkout of this project at an earlier commit (git worktree add)")
COMPETITORS = (FLLOAT, LTLF2DFA, DFA_IDENTIFY, PUREJAXRL, PUREJAXRL_PYTHON, REWARD_MACHINES,
               BASELINE)
# in a recorded command line, a competitor option's value (a machine's path) reads as this
REDACTED = "<path>"


def add_competitor_option(parser: Any, competitor: Competitor) -> None:
    """Add ``competitor.option`` (and its aliases) to an argparse ``parser``, default ``None``."""
    parser.add_argument(competitor.option, *competitor.aliases, default=None,
                        dest=competitor.option.lstrip("-").replace("-", "_"),
                        help=f"{competitor.help} (else ${competitor.env_var}; neither: "
                             "not measured)")


def locate(competitor: Competitor, given: str | os.PathLike | None = None) -> Path | None:
    """The location of ``competitor``: ``given`` (its command-line option), else
    ``$<competitor.env_var>``; ``None`` when neither is set or the path does not exist, after
    a message on stderr saying so and how to give it (the competitor is then not measured)."""
    raw = given if given not in (None, "") else os.environ.get(competitor.env_var)
    how = f"give {competitor.option} or set ${competitor.env_var}"
    if not raw:
        print(f"{competitor.name}: not measured (no location: {how}; "
              "see the benchmark's docstring)", file=sys.stderr)
        return None
    path = Path(raw).expanduser()
    if not path.exists():
        print(f"{competitor.name}: not measured ({path} does not exist; {how})",
              file=sys.stderr)
        return None
    return path


def describe_competitor(competitor: Competitor, path: Path | None,
                        python: Path | None = None) -> dict[str, Any]:
    """What a result records about a competitor, with no machine-specific path:
    ``{"name", "version"}`` for a pip distribution (asked of its ``python``, default ``path``),
    ``{"name", "commit"}`` for a git clone at ``path``; the value is ``None`` when unknown."""
    if competitor.dist is None:
        out = _run_quiet(["git", "-C", str(path), "rev-parse", "HEAD"]) if path else None
        return {"name": competitor.name, "commit": out}
    py = python or path
    code = f"import importlib.metadata as m; print(m.version({competitor.dist!r}))"
    return {"name": competitor.name,
            "version": _run_quiet([str(py), "-c", code]) if py else None}


def _run_quiet(cmd: list[str]) -> str | None:
    """The stripped stdout of ``cmd``, or ``None`` if it fails."""
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    except (OSError, subprocess.SubprocessError):
        return None
    if proc.returncode:
        return None
    return proc.stdout.strip() or None


def _redact(args: list[str]) -> list[str]:
    """``args`` with the value of every competitor option replaced by :data:`REDACTED`."""
    options = {o for c in COMPETITORS for o in (c.option, *c.aliases)}
    out, hide = [], False
    for a in args:
        opt, eq, _ = a.partition("=")
        if hide:
            out.append(REDACTED)
        elif eq and opt in options:
            out.append(f"{opt}={REDACTED}")
        else:
            out.append(a)
        hide = not hide and a in options
    return out


def _command() -> str:
    """The command line of this process, ``python -m benchmarks.<name> ...`` for a module,
    competitor locations redacted (:func:`_redact`)."""
    if not sys.argv:
        return ""
    prog = Path(sys.argv[0])
    if prog.suffix == ".py" and prog.resolve().parent == BENCH_DIR:
        head = "python -m benchmarks" + ("" if prog.stem == "__main__" else f".{prog.stem}")
    else:
        head = prog.name
    return " ".join([head, *_redact(sys.argv[1:])])


def machine_info() -> dict[str, Any]:
    """CPU model, cores, memory, python/jax versions, JAX backend and device of this run.

    Keys: ``cpu``, ``cores``, ``memory_gib``, ``python``, ``date`` (UTC), ``command``, and when
    jax imports: ``jax``, ``backend`` (``jax.default_backend()``), ``devices`` (str of each),
    ``device`` (the first device's kind, e.g. ``"cpu"`` or ``"NVIDIA H100 80GB HBM3"``),
    ``device_count``."""
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    mem_gib = None
    try:
        mem_gib = round(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2**30, 1)
    except (ValueError, OSError, AttributeError):
        pass
    info: dict[str, Any] = {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "memory_gib": mem_gib,
        "python": sys.version.split()[0],
        "date": _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M UTC"),
        "command": _command(),
    }
    try:
        import jax

        devices = jax.devices()
        info["jax"] = jax.__version__
        info["devices"] = [str(d) for d in devices]
        info["backend"] = jax.default_backend()
        info["device"] = getattr(devices[0], "device_kind", str(devices[0]))
        info["device_count"] = len(devices)
    except Exception:  # noqa: BLE001 - jax missing is fine for host-only benchmarks
        pass
    return info


def machine_label(m: dict[str, Any]) -> str:
    """One line naming the machine of a result: CPU, cores, memory, jax, backend, device."""
    parts = [f"{m.get('cpu', '?')}, {m.get('cores', '?')} cores"]
    if m.get("memory_gib"):
        parts[0] += f", {m['memory_gib']} GiB"
    backend = m.get("backend")
    if backend:
        dev = m.get("device") or (m.get("devices") or ["?"])[0]
        n = m.get("device_count") or len(m.get("devices") or [1])
        parts.append(f"jax {m.get('jax', '?')}, backend {backend}, device {dev}"
                     + (f" x{n}" if n and n > 1 else ""))
    else:
        parts.append("no jax")
    return "; ".join(parts)


def result_mode(result: dict[str, Any]) -> str:
    """``"smoke"``, ``"quick"`` or ``"full"``."""
    if result.get("mode") in ("smoke", "quick", "full"):
        return result["mode"]
    if result.get("smoke"):
        return "smoke"
    return "quick" if result.get("quick") else "full"


RUN_MARK = "_Run:_"


def pretty_command(command: str) -> str:
    """``x.py --quick`` (as older result files recorded it) -> ``python -m benchmarks.x
    --quick`` when ``x`` is a benchmark module."""
    head, _, rest = command.partition(" ")
    if head.endswith(".py") and "/" not in head and (BENCH_DIR / head).exists():
        stem = head[:-3]
        head = "python -m benchmarks" + ("" if stem == "__main__" else f".{stem}")
        return f"{head} {rest}".strip()
    return command


def run_footer(payload: dict[str, Any]) -> str:
    """The standard last line of a section: machine, date, mode and command of the run."""
    m = payload.get("machine", {})
    return (f"{RUN_MARK} {machine_label(m)}; {m.get('date', '?')}; mode {result_mode(payload)}; "
            f"command `{pretty_command(m.get('command', '?'))}`.")


def result_stem(name: str, machine: dict[str, Any]) -> str:
    """``name`` on the CPU (the reference), ``name.<backend>`` on an accelerator."""
    backend = machine.get("backend", "cpu")
    return name if backend in (None, "cpu") else f"{name}.{backend}"


def stored_result(name: str, smoke: bool, row_keys: tuple[str, ...] = ()) -> dict | None:
    """The stored result of benchmark ``name`` on this machine's backend (``None`` if there is
    none), for a ``--merge`` run; each row under ``row_keys`` without a ``measured`` date gets
    the file's (rows from before per-row dates)."""
    path = results_dir(smoke) / f"{result_stem(name, machine_info())}.json"
    if not path.exists():
        return None
    data = json.loads(path.read_text())
    date = data.get("machine", {}).get("date", "?")
    for key in row_keys:
        for row in data.get(key, []):
            row.setdefault("measured", date)
    return data


#: the keys :func:`write_result` adds to a result
WRITER_KEYS = ("name", "machine", "mode", "goals")


def without_writer_keys(data: dict[str, Any]) -> dict[str, Any]:
    """``data`` (a stored result) without the :data:`WRITER_KEYS`, as a benchmark's ``run``
    returns it: what :func:`write_result` writes anew."""
    return {k: v for k, v in data.items() if k not in WRITER_KEYS}


def load_result(path: Path) -> dict[str, Any]:
    """A result file written by :func:`write_result` (e.g. a run's into another folder, for a
    ``--combine``), without what :func:`write_result` adds (:data:`WRITER_KEYS`)."""
    from rbil_jax.io import read_json

    return without_writer_keys(read_json(path))


def write_combined(name: str, result: dict[str, Any], markdown: str,
                   smoke: bool | None = None) -> Path:
    """:func:`write_result` for a ``--combine`` of result files: the recorded command keeps
    its options and shows every other argument (a file of some machine's folder) as
    :data:`REDACTED`; each combined row keeps its own run's command."""
    sys.argv = sys.argv[:1] + [x if x.startswith("-") else REDACTED for x in sys.argv[1:]]
    return write_result(name, result, markdown, smoke=smoke)


def repeat_timing(fn: Callable[[], Any], repeats: int = 5, warmup: int = 1) -> dict[str, float]:
    """Call ``fn`` ``warmup`` times untimed, then ``repeats`` times; seconds as
    ``{"median", "min", "max", "repeats"}``. ``fn`` must block until its result is ready.

    As :mod:`timeit`, the garbage collector is off during the timed calls (after one full
    collection), so a competitor timed after a run that left much garbage (an L* table) is not
    charged for collecting it."""
    import gc

    for _ in range(warmup):
        fn()
    times = []
    gc.collect()
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        for _ in range(repeats):
            t0 = time.perf_counter()
            fn()
            times.append(time.perf_counter() - t0)
    finally:
        if was_enabled:
            gc.enable()
    return timing_summary(times)


def timing_summary(times: list[float]) -> dict[str, Any]:
    """Seconds of repeated calls as ``{"median", "min", "max", "repeats"}``."""
    if not times:
        raise ValueError("timing_summary needs at least one time, got none")
    return {"median": statistics.median(times), "min": min(times), "max": max(times),
            "repeats": len(times)}


def rates(n: int, timing: dict[str, Any]) -> dict[str, float]:
    """``n`` steps per call as rates from a :func:`timing_summary`: ``steps_per_s_median``,
    ``steps_per_s_min`` (the slowest call) and ``steps_per_s_max`` (the fastest)."""
    return {"steps_per_s_median": n / timing["median"], "steps_per_s_min": n / timing["max"],
            "steps_per_s_max": n / timing["min"]}


def results_file(filename: str, smoke: bool) -> Path:
    """``<results_dir(smoke)>/<filename>``, the folder created: for a benchmark's plots and
    GIFs beside its JSON."""
    folder = results_dir(smoke)
    folder.mkdir(parents=True, exist_ok=True)
    return folder / filename


def sweep_folder(env_var: str, default: str, name: str, tmp: Path, temporary: bool) -> Path:
    """Where a benchmark's :func:`rbil_jax.sweep` of ``name`` runs: ``<$env_var or default>/
    <name>``, so that a rerun resumes it; under ``tmp`` when ``temporary`` (quick and smoke
    runs, whose wall time is part of what they measure)."""
    if temporary:
        return Path(tmp) / name
    return Path(os.environ.get(env_var, default)) / name


def write_result(name: str, result: dict[str, Any], markdown: str,
                 smoke: bool | None = None) -> Path:
    """Write ``<name>.json`` (result + ``machine`` + ``mode`` + ``goals``) and ``<name>.md``
    (a RESULTS.md section ending in the :func:`run_footer` line), atomically, into
    :func:`results_dir`; see the module docstring for smoke runs and accelerators.
    ``smoke`` defaults to ``result.get("smoke")`` or ``--smoke`` on the command line."""
    from rbil_jax.io import atomic_write_json, atomic_write_text

    if smoke is None:
        smoke = bool(result.get("smoke")) or "--smoke" in sys.argv[1:]
    machine = machine_info()
    payload = {"name": name, "machine": machine, **result}
    payload["mode"] = "smoke" if smoke else result_mode(result)
    if name in GOAL_DERIVERS:
        payload["goals"] = goals_for(name, payload)
    stem = result_stem(name, machine)
    path = atomic_write_json(results_file(f"{stem}.json", bool(smoke)), payload)
    md = markdown.rstrip()
    if RUN_MARK not in md:
        md += "\n\n" + run_footer(payload)
    atomic_write_text(results_file(f"{stem}.md", bool(smoke)), md + "\n")
    return path


def bench_parser(doc: str | None, name: str = "", quick_help: str | None = None,
                 smoke_help: str | None = None) -> Any:
    """An argparse parser described by ``doc``'s first line, with every benchmark's
    ``--quick`` and ``--smoke``."""
    import argparse

    p = argparse.ArgumentParser(description=(doc or name).split("\n")[0])
    p.add_argument("--quick", action="store_true", help=quick_help)
    p.add_argument("--smoke", action="store_true",
                   help=smoke_help or "tiny sizes, seconds (harness check)")
    return p


def timed_cli(argv: list[str], cache: Path) -> float:
    """Wall seconds of ``rbil ARGV`` (``argv`` without the leading ``rbil``) in a fresh
    process, from start to exit, with its compile cache in ``cache`` (``RBIL_COMPILE_CACHE``;
    a caller's ``JAX_COMPILATION_CACHE_DIR`` is not passed on).

    Raises:
      RuntimeError: the command failed (its stderr's end in the message).
    """
    env = {**os.environ, "RBIL_COMPILE_CACHE": str(cache)}
    env.pop("JAX_COMPILATION_CACHE_DIR", None)
    cmd = [sys.executable, "-m", "rbil_jax.cli", *argv]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} exited {proc.returncode}: {proc.stderr[-2000:]}")
    return wall


def quick_smoke_main(name: str, doc: str | None, run: Callable[..., dict[str, Any]],
                     markdown: Callable[[dict[str, Any]], str]) -> None:
    """The command line of a benchmark whose only options are ``--quick`` and ``--smoke``:
    ``run(quick, smoke)``, write the result (JSON + markdown), print the markdown."""
    a = bench_parser(doc, name).parse_args()
    result = run(a.quick, a.smoke)
    write_result(name, result, markdown(result), smoke=a.smoke)
    print(markdown(result))


def merge_main(name: str, doc: str | None, run: Callable[..., dict[str, Any]],
               markdown: Callable[[dict[str, Any]], str], option: str, choices: list[str],
               row_keys: tuple[str, ...],
               more: dict[str, tuple[list[str], str]] | None = None) -> None:
    """The command line of a benchmark with ``--quick``, ``--smoke``, ``option`` (e.g.
    ``--envs``: the parts to run, default all) and ``--merge`` (keep the stored rows of the
    parts not rerun): ``run(quick, smoke, parts, stored, **more_values)``, ``stored`` from
    :func:`stored_result` (``None`` without ``--merge``); ``more``: further list options,
    ``--flag -> (choices, help)``, each passed to ``run`` by its name (``None`` when not
    given). Writes and prints as :func:`quick_smoke_main`, the markdown made once."""
    p = bench_parser(doc, name)
    p.add_argument(option, nargs="+", choices=choices, default=None,
                   help="the parts to run (default: all)")
    for flag, (values, text) in (more or {}).items():
        p.add_argument(flag, nargs="+", choices=values, default=None, help=text)
    p.add_argument("--merge", action="store_true",
                   help="keep the stored rows of the parts not rerun")
    a = p.parse_args()
    stored = stored_result(name, a.smoke, row_keys) if a.merge else None
    extra = {f.lstrip("-").replace("-", "_"): getattr(a, f.lstrip("-").replace("-", "_"))
             for f in (more or {})}
    result = run(a.quick, a.smoke, getattr(a, option.lstrip("-")), stored, **extra)
    text = markdown(result)
    write_result(name, result, text, smoke=a.smoke)
    print(text)


def refinement_figures(ref: dict[str, Any]) -> dict[str, Any]:
    """A report's ``refinement`` entry in figures: probe rounds run, rounds that relearned the
    DFA, the probe agents' env steps and their learner."""
    rounds = ref["rounds"]
    return {"rounds": len(rounds), "refined": sum(bool(x["refine"]) for x in rounds),
            "probe_env_steps": sum(int(x["agent_env_steps"]) for x in rounds),
            "algo": ref["algo"]}


def word(w: Any) -> str:
    """A trace for a table: ``[["a", "b"], [], ["c"]]`` -> ``"a&b; ∅; c"`` (each step's true
    fluents joined by ``&``; ``∅`` an empty step); ``[]`` -> ``"ε (the empty trace)"``;
    ``None`` (no counterexample) -> ``"none (equivalent)"``."""
    if w is None:
        return "none (equivalent)"
    parts = ["&".join(x) if isinstance(x, list | tuple) else str(x) for x in w]
    return "; ".join(p or "∅" for p in parts) or "ε (the empty trace)"


def md_table(header: list[str], rows: list[list[Any]]) -> str:
    """A GitHub markdown table."""
    def fmt(x: Any) -> str:
        if isinstance(x, float):
            return f"{x:.4g}"
        return str(x)

    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(fmt(x) for x in r) + " |" for r in rows]
    return "\n".join(out)


# --------------------------------------------------------------------------------------------
# goal thresholds: each defined here, once; the goal texts below, the derivers and the
# benchmark modules read them
# --------------------------------------------------------------------------------------------

LTLF_TIME_S = 0.1  # every task compiles to a minimal DFA in less (median)
LTLF_SPEEDUP_VS_FLLOAT = 100.0  # and at least this much faster than flloat 0.3.0
# dfa_learning: the least speed-up (their time / ours) over every case, by goal id
DFA_MIN_SPEEDUP = {"rpni_vs_aalpy": 1.0, "rpni_vs_aalpy_end_to_end": 1.0, "sat_vs_dfaid": 5.0,
                   "lstar_vs_aalpy": 1.0}
# env_throughput's goal: ENV_GOAL_OURS's env steps/s over ENV_GOAL_REF's (the row names)
ENV_GOAL_OURS, ENV_GOAL_REF = "breakout-ball", "gymnax Breakout-MinAtar"
ENV_VS_GYMNAX_RATIO = 2.0
PPO_VS_PUREJAXRL = 1.2  # our PPO's env steps/s over PureJaxRL's, at equal return
# a PPO run's final return counts as "equal" to PureJaxRL's when at least this fraction of it
EQUAL_RETURN_FRACTION = 0.9
BOLT_OVERHEAD_MAX = 0.10  # 1 - bolted PPO steps/s / bare PPO steps/s
# the bolted breakout-ball's raw rollout time over the bare env's, at most (bolt_env_overhead)
BOLT_ENV_OVERHEAD_MAX = 1.10
# python -m benchmarks --quick, every module, on the 2-core CPU
QUICK_HARNESS_MAX_S = 600.0
# presets: the least sampled success by the true DFA (1000 episodes), per goal id and env
PRESET_GOALS = {
    "presets_variant_a": {"sapientino-omni": 0.95, "minecraft-teleport": 0.95,
                          "breakout-bullets": 0.95},
    "presets_variant_b": {"sapientino-diff": 0.95, "minecraft-diff": 0.95, "breakout-ball": 0.9},
}
PRESET_SUCCESS = {env: lim for limits in PRESET_GOALS.values() for env, lim in limits.items()}
# pipeline: `rbil run GAME`'s wall time limit, and its (expert, learner) success by the true DFA
PIPELINE_LIMITS_S = {"sapientino": 120.0, "minecraft": 120.0, "breakout": 600.0}
SUCCESS_GOALS = {"sapientino": (0.95, 0.95), "minecraft": (0.95, 0.95), "breakout": (0.95, 0.9)}
CONTINUOUS_SUCCESS = 0.9  # the brax learner's sampled success by the true DFA


@dataclass(frozen=True)
class DefaultRun:
    """A game's default run over seeds (``benchmarks.default_seeds``): the sweep's game and
    config, the command it stands for, the (expert, learner) success goal."""

    game: str
    config: dict
    command: str
    goal: tuple[float, float]

    def seed_met(self, row: dict[str, Any]) -> bool:
        """Whether one seed's row (``expert_success``, ``learner_success``) is at the goal."""
        return (row["expert_success"] >= self.goal[0]
                and row["learner_success"] >= self.goal[1])


#: every default run judged over seeds 0-7, by key (goal ``seeds_<key>``): each game's, and
#: Sapientino's with the continuous (brax) learner
DEFAULT_RUNS = {
    **{g: DefaultRun(g, {}, f"rbil run {g} --seed k", goals)
       for g, goals in SUCCESS_GOALS.items()},
    "sapientino-continuous": DefaultRun(
        "sapientino", {"learner": "continuous"},
        "rbil run sapientino --learner continuous --seed k",
        (SUCCESS_GOALS["sapientino"][0], CONTINUOUS_SUCCESS)),
}
#: the training bolts' ``terminate_on`` the learner presets were tuned under, for every game:
#: a failed episode runs on in the sink (Breakout's pipeline default ends it at the failure);
#: the presets, ball-seeds and sample-efficiency benchmarks train under it
TUNED_TERMINATE_ON = "accept"
#: ablations of a default run over the same seeds, shown beside it with no goal of their own:
#: Breakout with its failed training episodes running on in the sink (``terminate_on``
#: ``"accept"``, the pipeline's default), and also with plain RPNI (no ``sinks``): the
#: game's defaults before 2026-12-25
VARIANT_RUNS = {
    "breakout-runon": DefaultRun(
        "breakout", {"terminate_on": "accept"},
        "rbil run breakout --terminate-on accept --seed k", SUCCESS_GOALS["breakout"]),
    "breakout-plain": DefaultRun(
        "breakout", {"dfa_options": {"sinks": False}, "terminate_on": "accept"},
        "rbil run breakout --dfa-options '{\"sinks\": false}' --terminate-on accept --seed k",
        SUCCESS_GOALS["breakout"]),
}
# sample efficiency (issue 22): success judged by the true DFA, within the original code's
# budgets (its *_config.yaml nb_steps): game -> (expert, learner) env steps
SAMPLE_SUCCESS = 0.95
# benchmarks.fast_run: rbil run sapientino with the tabular learners, end to end
FAST_RUN_MAX_S = 20.0
FAST_RUN_SUCCESS = 0.95
ORIGINAL_BUDGETS = {"sapientino": (75_000, 75_000), "minecraft": (30_000, 100_000),
                    "breakout": (75_000, 75_000)}
# craft maps: the median normalised reward to reach, Toro Icarte's CRM's first step there
# (his results/summary/craft-crm.txt, used when the result does not carry his summary) and the
# speed-up over his tabular CRM run on the same machine
CRAFT_MEDIAN_TARGET = 0.99
CRAFT_HIS_CRM_STEPS = 940_000
CRAFT_SPEEDUP_MIN = 100.0
# noisy_learning: MaxSAT's time on 1000 Sapientino traces with 10% label noise, at most
NOISY_MAXSAT_TIME_S = 30.0
NOISY_TIMING_TRACES = 1000  # the traces of that timing
NOISY_SEEDS = 3  # seeds per game the equivalence goals ask for
#: noisy_learning's labels of its noise-tolerant learners
NOISY_LABELS = ("maxsat (MDL)", "maxsat (MDL, sinks)", "maxsat (noise bound)", "edsm_noisy",
                "lstar (vote)")
#: the DFA learner of a noisy_learning learner-success row that names none (rows before the
#: learner was recorded)
UNNAMED_SUCCESS_LEARNER = "maxsat (MDL)"


@functools.cache
def noisy_learner(game: str) -> str:
    """The noisy_learning label of the learner the equivalence and learner-success goals judge
    on ``game``: the game's default learner in its noise-tolerant form
    (:func:`rbil_jax.automata.learn.noise_tolerant`; MaxSAT by MDL, the noise rate unknown),
    with the game's DFA options that form takes (``sinks``), as ``rbil run GAME --algorithm
    maxsat`` learns."""
    from rbil_jax.automata.learn import noise_tolerant
    from rbil_jax.pipeline.config import LEARNING_DEFAULTS, ImitationConfig
    from rbil_jax.pipeline.games import get_game

    d = {**LEARNING_DEFAULTS, **get_game(game).defaults}
    alg, oracle = noise_tolerant(d["algorithm"], d["oracle"])
    if alg == "maxsat":
        sinks = ImitationConfig(game=game, algorithm=alg).dfa_options.get("sinks", False)
        return "maxsat (MDL, sinks)" if sinks else "maxsat (MDL)"
    return f"lstar ({oracle})" if alg == "lstar" else alg


def _at_least(limits: dict[str, float]) -> str:
    """``{"a": .95, "b": .95}`` -> ``"(a, b) >= 0.95"``; ``{"a": .95, "c": .9}`` ->
    ``"(a >= 0.95; c >= 0.9)"`` (consecutive names sharing a threshold grouped)."""
    groups: list[tuple[list[str], float]] = []
    for name, lim in limits.items():
        if groups and groups[-1][1] == lim:
            groups[-1][0].append(name)
        else:
            groups.append(([name], lim))
    if len(groups) == 1:
        return f"({', '.join(groups[0][0])}) >= {groups[0][1]:g}"
    return "(" + "; ".join(f"{', '.join(names)} >= {lim:g}" for names, lim in groups) + ")"


def _budgets_text(role: int) -> str:
    """``0`` (experts) -> ``"sapientino 75k, minecraft 30k, breakout 75k"``; ``1``: learners."""
    return ", ".join(f"{g} {b[role] // 1000}k" for g, b in ORIGINAL_BUDGETS.items())


def _success_text(game: str, expert: float, learner: float) -> str:
    both = (f"expert and learner success >= {expert:g}" if expert == learner
            else f"expert success >= {expert:g}, learner >= {learner:g}")
    return f"{game}: {both} (true DFA, `rbil run` defaults)"


# --------------------------------------------------------------------------------------------
# the project's performance goals
# --------------------------------------------------------------------------------------------

#: learner success goals (true DFA, sampled actions) of the third-party games' default runs
THIRD_PARTY_SUCCESS = {"doorkey": 0.95, "minatar-breakout": 0.9}

# (id, benchmark whose JSON holds the figure, the goal as stated)
GOALS: list[tuple[str, str, str]] = [
    ("ltlf_time", "ltlf_compile",
     f"LTLf/LDLf -> DFA compile < {LTLF_TIME_S:g} s for each task"),
    ("ltlf_vs_flloat", "ltlf_compile",
     f"LTLf/LDLf compile >= {LTLF_SPEEDUP_VS_FLLOAT:g}x faster than flloat 0.3.0"),
    ("rpni_vs_aalpy", "dfa_learning",
     "our RPNI at least as fast as AALpy's (APTA + merging, what run_RPNI does)"),
    ("rpni_vs_aalpy_end_to_end", "dfa_learning",
     "our RPNI at least as fast as AALpy's (learn_dfa end to end: + completion, minimisation)"),
    ("sat_vs_dfaid", "dfa_learning",
     f"our SAT learner >= {DFA_MIN_SPEEDUP['sat_vs_dfaid']:g}x faster than dfa-identify"),
    ("lstar_vs_aalpy", "dfa_learning", "our L* faster than AALpy's L* (same open oracle)"),
    ("env_vs_gymnax", "env_throughput",
     f"{ENV_GOAL_OURS} >= {ENV_VS_GYMNAX_RATIO:g}x {ENV_GOAL_REF} env steps/s"),
    ("bolt_env_overhead", "env_throughput",
     f"restraining bolt <= {BOLT_ENV_OVERHEAD_MAX:.2f}x the bare env's time in a raw rollout "
     "(breakout-ball, 4096 envs x 128 steps, random actions, taking turns)"),
    ("ppo_vs_purejaxrl", "ppo_throughput",
     f"our PPO >= {PPO_VS_PUREJAXRL:g}x PureJaxRL env steps/s at equal return "
     "(Breakout-MinAtar)"),
    ("bolt_overhead", "ppo_throughput",
     f"restraining-bolt overhead on PPO steps/s <= {BOLT_OVERHEAD_MAX:.0%}"),
    ("presets_variant_a", "presets",
     f"PPO + true bolt, variant A {_at_least(PRESET_GOALS['presets_variant_a'])}"),
    ("presets_variant_b", "presets",
     f"PPO + true bolt, variant B {_at_least(PRESET_GOALS['presets_variant_b'])}"),
    *[(f"pipeline_{game}", "pipeline", f"`rbil run {game}` <= {limit / 60:g} min")
      for game, limit in PIPELINE_LIMITS_S.items()],
    *[(f"success_{game}", "pipeline", _success_text(game, *limits))
      for game, limits in SUCCESS_GOALS.items()],
    ("pipeline_every_task", "pipeline",
     "every task of the games' families (sapientino rgb, seq4-seq7; the 10 craft tasks; "
     "breakout 3 and 4 columns) at the default config, one seed: learner success by the true "
     f"DFA {_at_least({g: v[1] for g, v in SUCCESS_GOALS.items()})}"),
    *[(f"third_party_{game}", "third_party",
       f"`rbil run {game}` learner >= {limit:g} success, true DFA (third-party env)")
      for game, limit in THIRD_PARTY_SUCCESS.items()],
    ("noisy_equivalent_10", "noisy_learning",
     "label noise <= 10%: the DFA of each game's default learner in its noise-tolerant form "
     "(`learn.noise_tolerant`, named per game) equivalent to the true one up to the first "
     f"acceptance, all 3 games x {NOISY_SEEDS} seeds"),
    ("noisy_equivalent_20", "noisy_learning",
     "label noise 20%: the same DFA equivalent up to the first acceptance on >= 2 games "
     "(every seed of them)"),
    ("noisy_learner_success", "noisy_learning",
     "learner on the DFA learned at 10% label noise (the same learner): success by the true DFA "
     f"{_at_least({g: v[1] for g, v in SUCCESS_GOALS.items()})}"),
    ("noisy_stability", "noisy_learning",
     "bootstrap stability of equivalent learned DFAs > that of non-equivalent ones"),
    ("noisy_maxsat_time", "noisy_learning",
     f"MaxSAT on {NOISY_TIMING_TRACES} Sapientino traces, 10% label noise < "
     f"{NOISY_MAXSAT_TIME_S:g} s"),
    ("continuous_learner", "continuous",
     f"continuous brax learner >= {CONTINUOUS_SUCCESS:g} success, true DFA (`rbil run "
     "sapientino --learner continuous`)"),
    ("sample_efficiency_expert", "sample_efficiency",
     f"true bolt: some learner reaches >= {SAMPLE_SUCCESS:g} success (true DFA) on each game's "
     f"expert env within the original's budget ({_budgets_text(0)} steps)"),
    ("sample_efficiency_learner", "sample_efficiency",
     f"true bolt: some learner reaches >= {SAMPLE_SUCCESS:g} success (true DFA) on each game's "
     f"learner env within the original's budget ({_budgets_text(1)} steps)"),
    ("craft_crm_steps", "craft_crm",
     f"craft maps: q_crm's median normalised reward reaches {CRAFT_MEDIAN_TARGET:g} in fewer env "
     f"steps than Toro Icarte's CRM ({CRAFT_HIS_CRM_STEPS // 1000}k)"),
    ("craft_crm_speed", "craft_crm",
     f"craft maps: q_crm >= {CRAFT_SPEEDUP_MIN:g}x the env steps/s of Toro Icarte's tabular CRM "
     "(his code run on the same machine)"),
    *[(f"seeds_{key}", "default_seeds",
       f"`{d.command}`, every seed 0-7, reaches its success goal "
       f"(expert / learner >= {d.goal[0]:g} / {d.goal[1]:g}, true DFA)")
      for key, d in DEFAULT_RUNS.items()],
    ("fast_run", "fast_run",
     f"`rbil run sapientino --expert-algo q_crm --learner-algo q_crm` <= {FAST_RUN_MAX_S:g} s "
     f"end to end on the 2-core CPU (a first run: empty compile cache) at >= "
     f"{FAST_RUN_SUCCESS:g} learner success by the true DFA"),
    ("quick_harness", "harness",
     f"`python -m benchmarks --quick` <= {QUICK_HARNESS_MAX_S / 60:g} min on the 2-core CPU, "
     "every module included"),
]
GOAL_TEXT = {gid: text for gid, _, text in GOALS}


def goal(gid: str, figure: str, met: bool | None, **extra: Any) -> dict[str, Any]:
    """One goal entry: ``{"id", "goal", "figure", "met", **extra}`` (``met`` None: not
    measured; ``figure`` then says why). An ``extra`` ``measured`` date (UTC, as
    :func:`machine_info`'s) stands for the file's in the goals table, where the figure comes
    from rows measured before the file was written (e.g. ``--merge``)."""
    if gid not in GOAL_TEXT:
        raise ValueError(f"unknown goal id {gid!r}; valid: {sorted(GOAL_TEXT)}")
    return {"id": gid, "goal": GOAL_TEXT[gid], "figure": figure,
            "met": None if met is None else bool(met), **extra}


def met_text(met: bool | None) -> str:
    """``"met"``, ``"**not met**"`` or ``"not measured"`` (``None``), for tables."""
    return "not measured" if met is None else ("met" if met else "**not met**")


def goal_lines(name: str, result: dict[str, Any]) -> list[str]:
    """One markdown bullet per goal of benchmark ``name``: its text, figure and verdict."""
    return [f"- {g['goal']}: {g['figure']} ({met_text(g['met'])})"
            for g in goals_for(name, result)]


def _ms(s: float) -> str:
    return f"{s * 1e3:.3g} ms"


def _goals_ltlf(r: dict[str, Any]) -> list[dict[str, Any]]:
    rows = r.get("rows", [])
    if not rows:
        return [goal("ltlf_time", "no tasks measured", None),
                goal("ltlf_vs_flloat", "no tasks measured", None)]
    worst = max(rows, key=lambda x: x["ours"]["median"])
    o = worst["ours"]
    out = [goal("ltlf_time",
                f"slowest task {worst['task']!r}: {_ms(o['median'])} median "
                f"({_ms(o['min'])}–{_ms(o['max'])}, n={o['repeats']}) over {len(rows)} tasks",
                all(x["ours"]["median"] < LTLF_TIME_S for x in rows), value=o["median"])]
    measured = [x for x in rows if x.get("speedup_vs_flloat") is not None]
    if measured:
        low = min(measured, key=lambda x: x["speedup_vs_flloat"])
        bound = any(x.get("speedup_note") for x in measured)
        out.append(goal(
            "ltlf_vs_flloat",
            f"min speed-up {low['speedup_vs_flloat']:,.0f}x ({low['task']!r}) on "
            f"{len(measured)}/{len(rows)} tasks flloat was run on"
            + ("; timeouts give lower bounds" if bound else ""),
            all(x["speedup_vs_flloat"] >= LTLF_SPEEDUP_VS_FLLOAT for x in measured),
            value=low["speedup_vs_flloat"]))
    else:
        st = {x.get("flloat", {}).get("status") for x in rows}
        why = "flloat not installed" if "not installed" in st else "flloat not run"
        out.append(goal("ltlf_vs_flloat", f"not measured ({why})", None))
    return out


_DFA_COMPETITOR = {"rpni_vs_aalpy": "AALpy", "rpni_vs_aalpy_end_to_end": "AALpy",
                   "sat_vs_dfaid": "dfa-identify", "lstar_vs_aalpy": "AALpy"}


def _goals_dfa(r: dict[str, Any]) -> list[dict[str, Any]]:
    """``dfa_learning.json`` carries ``speedups: {goal id: [their time / ours per case]}``, or
    (files from before) goals by id, each with its ``speedups``."""
    speedups = r.get("speedups") or {g["id"]: g.get("speedups") or []
                                     for g in r.get("goals", []) if g.get("id")}
    dfaid_missing = any(c["results"].get("dfa-identify", {}).get("status") == "not installed"
                        or "dfa-identify" not in c["results"] for c in r.get("cases", []))
    out = []
    for gid, need in DFA_MIN_SPEEDUP.items():
        sp = speedups.get(gid) or []
        if not sp:
            why = ("dfa-identify not installed" if gid == "sat_vs_dfaid" and dfaid_missing
                   else f"{_DFA_COMPETITOR[gid]} not run")
            out.append(goal(gid, f"not measured ({why})", None))
            continue
        out.append(goal(
            gid, f"speed-up median {statistics.median(sp):.3g}x, min {min(sp):.3g}x – max "
            f"{max(sp):.3g}x over {len(sp)} cases (their time / ours)",
            min(sp) >= need, value=min(sp), speedups=sp))
    return out


def _goals_env(r: dict[str, Any]) -> list[dict[str, Any]]:
    """``env_vs_gymnax``, and ``bolt_env_overhead`` for results that measured it."""
    out = [_goal_env_vs_gymnax(r)]
    if r.get("bolt_overhead"):
        out.append(_goal_bolt_env_overhead(r["bolt_overhead"]))
    return out


def _goal_env_vs_gymnax(r: dict[str, Any]) -> dict[str, Any]:
    envs = r.get("envs", {})
    ours, ref = envs.get(ENV_GOAL_OURS), envs.get(ENV_GOAL_REF)
    if r.get("ratio") is None or not ours or not ref:
        return goal("env_vs_gymnax", "not measured (gymnax or breakout-ball missing)", None)
    lo = ours["steps_per_s_min"] / ref["steps_per_s_max"]
    hi = ours["steps_per_s_max"] / ref["steps_per_s_min"]
    pair = r.get("pair")
    if pair:  # taking turns: the median per-round ratio
        per = pair["round_ratios"]
        how = (f"median of {pair['rounds']} rounds taking turns, {min(per):.2f}–{max(per):.2f}x; "
               f"ratio of medians {pair['ratio_of_medians']:.2f}x")
    else:
        how = f"range {lo:.2f}–{hi:.2f}x"
    return goal("env_vs_gymnax",
                f"{r['ratio']:.2f}x ({how}; {ours['steps_per_s_median']:.3g} vs "
                f"{ref['steps_per_s_median']:.3g} steps/s median apart; "
                f"{r.get('num_envs')} envs x {r.get('num_steps')} steps)",
                r["ratio"] >= ENV_VS_GYMNAX_RATIO, value=r["ratio"])


def _goal_bolt_env_overhead(b: dict[str, Any]) -> dict[str, Any]:
    """From ``env_throughput``'s ``bolt_overhead``: the larger of the two readings' median
    per-round ratios (results from before per-round figures: the larger ratio of medians)."""
    parts = []
    for reading in ("obs_read", "obs_dropped"):
        x, bare = b[reading]["bolted"], b[reading]["bare"]
        per = x["round_ratios"]
        parts.append(f"{reading} per round {x['round_ratio_median']:.3f}x ({min(per):.2f}-"
                     f"{max(per):.2f}x), ratio of medians {x['ratio']:.3f}x ("
                     f"{1e3 * bare['seconds_median']:.3g} -> {1e3 * x['seconds_median']:.3g} ms)")
    return goal("bolt_env_overhead",
                f"{b['ratio']:.3f}x: " + "; ".join(parts)
                + f"; {b['num_envs']} envs x {b['num_steps']} steps, {b['rounds']} rounds",
                b["ratio"] <= BOLT_ENV_OVERHEAD_MAX, value=b["ratio"])


def _steps_range(x: dict[str, Any]) -> str:
    t = x.get("timing", {})
    n = x["env_steps"]
    if "min" in t and "max" in t:
        return (f"{x['steps_per_s']:.3g} steps/s ({n / t['max']:.3g}–{n / t['min']:.3g}, "
                f"n={t.get('repeats')})")
    return f"{x['steps_per_s']:.3g} steps/s"


def _goals_ppo(r: dict[str, Any]) -> list[dict[str, Any]]:
    ours, bolt, pjr = r.get("ours"), r.get("ours_bolt"), r.get("purejaxrl")
    out = []
    if ours and pjr:
        sp = ours["steps_per_s"] / pjr["steps_per_s"]
        ro, rp = ours.get("final_return"), pjr.get("final_return")
        equal = ro is not None and rp is not None and ro >= EQUAL_RETURN_FRACTION * rp
        ret = (f"final return {ro:.3g} vs {rp:.3g}" if ro is not None and rp is not None
               else "final return n/a")
        rounds = r.get("round_speedups")
        paired = (f"; per round {statistics.median(rounds):.2f}x "
                  f"({min(rounds):.2f}-{max(rounds):.2f}x)" if rounds else "")
        out.append(goal("ppo_vs_purejaxrl",
                        f"{sp:.2f}x: ours {_steps_range(ours)} vs PureJaxRL {_steps_range(pjr)}"
                        f"{paired}; {ret} (equal: >= {EQUAL_RETURN_FRACTION:g}x theirs)",
                        sp >= PPO_VS_PUREJAXRL and equal, value=sp))
    else:
        out.append(goal("ppo_vs_purejaxrl", "not measured (PureJaxRL not installed)", None))
    if ours and bolt:
        ov = r.get("bolt_overhead", 1.0 - bolt["steps_per_s"] / ours["steps_per_s"])
        per = r.get("round_bolt_overheads")
        paired = (f"; per round {100 * statistics.median(per):.1f}% "
                  f"({100 * min(per):.1f}% to {100 * max(per):.1f}%)" if per else "")
        out.append(goal("bolt_overhead",
                        f"{100 * ov:.1f}%: bolted {_steps_range(bolt)} vs bare "
                        f"{_steps_range(ours)}{paired}", ov <= BOLT_OVERHEAD_MAX, value=ov))
    else:
        out.append(goal("bolt_overhead", "not measured", None))
    return out


def _default_task(game: Any) -> str | None:
    """The default task of ``game`` (the goals are about ``rbil run GAME``'s defaults)."""
    from rbil_jax.pipeline.games import games

    found = games().get(game)
    return None if found is None else found.default_task


def _goals_pipeline(r: dict[str, Any]) -> list[dict[str, Any]]:
    """``pipeline.json`` either carries goals by id or ``runs: {game: {"seconds": s}}``."""
    stored = {g.get("id"): g for g in r.get("goals", []) if g.get("id")}
    out = []
    for game, limit in PIPELINE_LIMITS_S.items():
        gid = f"pipeline_{game}"
        if gid in stored:
            out.append(stored[gid])
            continue
        run = (r.get("runs") or {}).get(game) or {}
        s = run.get("seconds", run.get("wall_s"))
        if s is None:
            out.append(goal(gid, "not measured yet", None))
        else:
            out.append(goal(gid, f"{s:.0f} s (limit {limit:.0f} s)", s <= limit, value=s,
                            **_measured(run)))
    games = {g.get("game"): g for g in r.get("games", [])
             if isinstance(g, dict) and g.get("task") in (None, _default_task(g.get("game")))}
    for game, (t_exp, t_learn) in SUCCESS_GOALS.items():
        gid = f"success_{game}"
        if gid in stored:
            out.append(stored[gid])
            continue
        g = games.get(game)
        if g is None or g.get("expert_success") is None:
            out.append(goal(gid, "not measured yet", None))
            continue
        e, le = g["expert_success"], g["learner_success"]
        out.append(goal(gid, f"expert {e:.3f}, learner {le:.3f} ({g.get('task')})",
                        e >= t_exp and le >= t_learn, value=le, **_measured(g)))
    out.append(_goal_every_task(r.get("games", [])))
    return out


def _measured(*rows: dict[str, Any]) -> dict[str, str]:
    """``{"measured": the latest of the rows' dates}`` for :func:`goal`, or ``{}`` where no
    row has one (the file's date then stands)."""
    dates = [x["measured"] for x in rows if isinstance(x, dict) and x.get("measured")]
    return {"measured": max(dates)} if dates else {}


def _goal_every_task(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """``pipeline_every_task``: each task of each game's ``TASKS`` has a row at its game's
    learner goal (:data:`SUCCESS_GOALS`); the figure lists the lowest per game and the misses."""
    from rbil_jax.pipeline.games import get_game

    have = {(g.get("game"), g.get("task")): g for g in rows if isinstance(g, dict)}
    parts, misses, missing = [], [], []
    for game, (_, t_learn) in SUCCESS_GOALS.items():
        tasks = list(get_game(game).tasks)
        got = [(t, have[(game, t)]["learner_success"]) for t in tasks if (game, t) in have]
        missing += [f"{game}/{t}" for t in tasks if (game, t) not in have]
        misses += [f"{game}/{t} {v:.3f}" for t, v in got if v < t_learn]
        if got:
            low = min(got, key=lambda x: x[1])
            parts.append(f"{game} {len(got)}/{len(tasks)} tasks, lowest {low[1]:.3f} ({low[0]})")
    figure = "; ".join(parts) + (f"; below the goal: {', '.join(misses)}" if misses else "")
    if missing:
        return goal("pipeline_every_task", figure + f"; not measured: {', '.join(missing)}",
                    None)
    return goal("pipeline_every_task", figure, not misses, **_measured(*have.values()))


def _goals_presets(r: dict[str, Any]) -> list[dict[str, Any]]:
    rows = {p["env"]: p for p in r.get("presets", [])}
    out = []
    for gid, limits in PRESET_GOALS.items():
        got = {e: rows[e]["success_sampled"] for e in limits if e in rows}
        if len(got) < len(limits):
            out.append(goal(gid, "not measured yet", None))
            continue
        fig = ", ".join(f"{e} {v:.3f} ({rows[e]['env_steps']:,} steps, {rows[e]['wall_s']:.0f} s)"
                        for e, v in got.items())
        out.append(goal(gid, fig, all(got[e] >= lim for e, lim in limits.items())))
    return out


def _goals_continuous(r: dict[str, Any]) -> list[dict[str, Any]]:
    pipe = [row for row in r.get("rows", []) if row.get("run", "").startswith("pipeline")]
    if not pipe:
        return [goal("continuous_learner", "not measured yet", None)]
    p = pipe[-1]
    return [goal("continuous_learner",
                 f"{p['success_sampled']:.3f} sampled, {p['success_deterministic']:.3f} "
                 f"deterministic ({p['env_steps']:,} steps, learner {p['train_wall_s']:.0f} s)",
                 p["success_sampled"] >= CONTINUOUS_SUCCESS, value=p["success_sampled"])]


def _goals_third_party(r: dict[str, Any]) -> list[dict[str, Any]]:
    """One goal per third-party game: met when its learner reaches the success on every seed
    it ran (the figure: each seed's learner success), ``None`` where the game has not run."""
    out = []
    for game, limit in THIRD_PARTY_SUCCESS.items():
        runs = [row for row in r.get("runs", []) if row.get("game") == game]
        if not runs:
            out.append(goal(f"third_party_{game}", "not measured yet", None))
            continue
        least = min(row["learner_success"] for row in runs)
        if len(runs) == 1:
            fig = (f"{least:.3f} (seed {runs[0]['seed']}; expert "
                   f"{runs[0]['expert_success']:.3f})")
        else:
            fig = (f"{sum(row['learner_success'] >= limit for row in runs)} of {len(runs)} "
                   "seeds (" + ", ".join(f"seed {row['seed']} {row['learner_success']:.3f}"
                                         for row in runs) + ")")
        out.append(goal(f"third_party_{game}", fig, least >= limit, value=least,
                        **_measured(*runs)))
    return out


def _goals_craft(r: dict[str, Any]) -> list[dict[str, Any]]:
    """From ``craft_crm``: our first median >= target against his CRM's; our steps/s over his
    (median of the rounds his code ran here)."""
    ours = (r.get("first_reaching") or {}).get(str(CRAFT_MEDIAN_TARGET))
    his = ((r.get("his_first_reaching") or {}).get("crm") or {}).get(str(CRAFT_MEDIAN_TARGET),
                                                                      CRAFT_HIS_CRM_STEPS)
    runs = len(r.get("maps", [])) * int(r.get("seeds", 0))
    lr = (r.get("config") or {}).get("lr")
    fig = (f"median {CRAFT_MEDIAN_TARGET} at "
           + ("never" if ours is None else f"{ours:,.0f}") + " steps"
           + ("" if lr is None else f" (lr {lr:g})") + " vs his CRM's "
           + ("never" if his is None else f"{his:,.0f}") + f" ({runs} runs)")
    for label, v in (r.get("variants") or {}).items():
        at = (v.get("first_reaching") or {}).get(str(CRAFT_MEDIAN_TARGET))
        fig += f"; {label}: " + ("never" if at is None else f"{at:,.0f}")
    out = [goal("craft_crm_steps", fig, None if not runs else (
        ours is not None and (his is None or ours < his)), value=ours)]
    timing = (r.get("his") or {}).get("timing")
    if not timing:
        out.append(goal("craft_crm_speed", "not measured (his code not run)", None))
        return out
    his_sps = statistics.median(x["his_steps_per_s"] for x in timing["rounds"])
    ratio = r["steps_per_s"] / his_sps
    out.append(goal("craft_crm_speed", f"{ratio:,.0f}x: ours {r['steps_per_s']:,.0f} steps/s "
                    f"over all runs vs his {his_sps:,.0f} steps/s (median of "
                    f"{len(timing['rounds'])} rounds taking turns)",
                    ratio >= CRAFT_SPEEDUP_MIN, value=ratio))
    return out


def _goals_sample(r: dict[str, Any]) -> list[dict[str, Any]]:
    """From ``sample_efficiency``: per game and role, the learners whose median run (over
    seeds) reached the success level within the original's budget (dated by its rows' latest
    ``measured``)."""
    out = []
    for gid, role in (("sample_efficiency_expert", "expert"),
                      ("sample_efficiency_learner", "learner")):
        rows = [e for e in r.get("envs", []) if e.get("role") == role]
        if not rows:
            out.append(goal(gid, "not measured yet", None))
            continue
        parts, ok = [], True
        for e in rows:
            hits = [a for a, x in e["learners"].items() if x.get("within_budget")]
            ok = ok and bool(hits)
            parts.append(f"{e['env']} ({e['budget'] // 1000}k): "
                         + (", ".join(hits) if hits else "none"))
        missing = sorted(set(ORIGINAL_BUDGETS) - {e.get("game") for e in rows})
        if missing:  # a game not measured: not met if another already fails, else open
            parts.append("not measured: " + ", ".join(missing))
            ok = False if not ok else None
        out.append(goal(gid, "; ".join(parts), ok,
                        **_measured(*(x for e in rows for x in e["learners"].values()))))
    return out


def _noisy_equivalence(r: dict[str, Any], gid: str, levels: list[float],
                       games_needed: int) -> dict[str, Any]:
    """``games_needed`` games (all, when it is 0) whose every seed's DFA of
    :func:`noisy_learner` is equivalent up to the first acceptance at every noise level in
    ``levels``; the figure adds, where a game records it, the seeds equivalent on the words
    its env can produce."""
    rows = [x for x in r.get("rows", []) if x.get("noise") in levels]
    if not rows:
        return goal(gid, "not measured yet", None)
    per_game: dict[str, dict[int, bool]] = {}
    feasible: dict[str, dict[int, bool]] = {}
    for x in rows:
        if x["learner"] == noisy_learner(x["game"]):
            ok = x.get("status") == "ok" and bool(x.get("equivalent_until_accept"))
            for table, y in ((per_game, ok), (feasible, ok or bool(
                    x.get("equivalent_feasible_until_accept")))):
                seeds = table.setdefault(x["game"], {})
                seeds[x["seed"]] = seeds.get(x["seed"], True) and y
    others: dict[str, tuple[int, int]] = {}
    for x in rows:
        if x["learner"] in NOISY_LABELS and x["learner"] != noisy_learner(x["game"]):
            n, k = others.get(x["learner"], (0, 0))
            others[x["learner"]] = (n + 1, k + bool(x.get("equivalent_until_accept")))
    good = [g for g, seeds in per_game.items() if all(seeds.values())]
    parts = []
    for g, v in per_game.items():
        part = f"{g} ({noisy_learner(g)}) {sum(v.values())}/{len(v)} seeds"
        if feasible[g] != v:
            part += f", {sum(feasible[g].values())}/{len(v)} on the words its env can produce"
        parts.append(part)
    fig = "; ".join(parts) + " (other learners: " + ", ".join(
        f"{lab} {k}/{n} sets" for lab, (n, k) in others.items()) + ")"
    complete = len(per_game) == 3 and all(len(v) >= NOISY_SEEDS for v in per_game.values())
    need = games_needed or 3
    failed = len(per_game) - len(good)  # games with a failing seed: final
    met: bool | None = None  # not all the seeds / games measured: no claim of success
    if 3 - failed < need:
        met = False
    elif complete:
        met = True
    return goal(gid, fig + ("" if complete else "; not every game has 3 seeds"), met)


def _noisy_learner_success(r: dict[str, Any]) -> dict[str, Any]:
    """``noisy_learner_success``: every seed's learner run on the DFA of its game's learner
    (:func:`noisy_learner`) at the game's success goal; a game with no run leaves it open."""
    ls: dict[str, list] = {}
    for x in sorted(r.get("learner_success") or [], key=lambda x: x["seed"]):
        if x.get("learner", UNNAMED_SUCCESS_LEARNER) == noisy_learner(x["game"]):
            ls.setdefault(x["game"], []).append(x)
    ok = [x["learner_success"] >= SUCCESS_GOALS[g][1] for g, xs in ls.items() for x in xs]
    def one(g: str, xs: list) -> str:
        rates = " / ".join(f"{x['learner_success']:.3f}" for x in xs)
        seeds = ", ".join(str(x["seed"]) for x in xs)
        return f"{g} {rates} ({noisy_learner(g)}, seed{'s' if len(xs) > 1 else ''} {seeds})"

    fig = ", ".join(one(g, xs) for g, xs in ls.items())
    missing = [g for g in SUCCESS_GOALS if g not in ls]
    return goal("noisy_learner_success", (fig or "not measured yet")
                + (f"; not measured: {', '.join(missing)}" if ls and missing else ""),
                False if not all(ok) else (None if missing else True))


def _goals_noisy(r: dict[str, Any]) -> list[dict[str, Any]]:
    out = [_noisy_equivalence(r, "noisy_equivalent_10", [0.0, 0.05, 0.1], 0),
           _noisy_equivalence(r, "noisy_equivalent_20", [0.2], 2)]
    out.append(_noisy_learner_success(r))
    st = {t["equivalent"]: t for t in r.get("stability", [])}
    a, b = st.get(True, {}).get("stability_mean"), st.get(False, {}).get("stability_mean")
    if a is None or b is None:
        out.append(goal("noisy_stability", "not measured (one of the groups is empty)", None))
    else:
        seeds: dict[str, set] = {}
        for x in r.get("rows", []):
            seeds.setdefault(x["game"], set()).add(x["seed"])
        complete = len(seeds) == 3 and all(len(v) >= NOISY_SEEDS for v in seeds.values())
        out.append(goal("noisy_stability",
                        f"mean {a:.2f} ({st[True]['runs']} equivalent) vs {b:.2f} "
                        f"({st[False]['runs']} not)"
                        + ("" if complete else "; not every game has 3 seeds"),
                        a > b if complete else None))
    t = r.get("timing")
    if not t:
        out.append(goal("noisy_maxsat_time", "not measured yet", None))
    else:
        enough = t["n_traces"] >= NOISY_TIMING_TRACES
        out.append(goal("noisy_maxsat_time",
                        f"median {t['median_s']:.2f} s ({min(t['seconds']):.2f}–"
                        f"{max(t['seconds']):.2f} s, n={len(t['seconds'])}; {t['n_traces']} "
                        "traces" + ("" if enough else ": too few to judge") + ")",
                        t["median_s"] < NOISY_MAXSAT_TIME_S if enough else None,
                        value=t["median_s"]))
    return out


def _goals_fast_run(r: dict[str, Any]) -> list[dict[str, Any]]:
    """From ``fast_run.json``: the cold runs' median wall time and the least success."""
    if result_mode(r) == "smoke" or not r.get("rows"):
        return [goal("fast_run", "not measured (smoke budgets)", None)]
    figure = (f"median {r['cold_median_s']:.1f} s cold, {r['warm_median_s']:.1f} s warm "
              f"(compile cache filled), {len(r['rows'])} seed(s); least learner success "
              f"{r['min_success']:.3f}")
    return [goal("fast_run", figure, r["cold_median_s"] <= FAST_RUN_MAX_S
                 and r["min_success"] >= FAST_RUN_SUCCESS, value=r["cold_median_s"])]


def _goals_default_seeds(r: dict[str, Any]) -> list[dict[str, Any]]:
    """From ``default_seeds.json``: per game, met when every seed 0-7 was run and reached the
    game's success goal (dated by its own rows); a game not run (or a quick run's one seed) is
    not measured; :data:`VARIANT_RUNS` have no goal."""
    games = {e["game"]: e for e in r.get("games", [])}
    out = []
    for key in DEFAULT_RUNS:
        e = games.get(key)
        if e is None or result_mode(r) != "full" or e["seeds"] != list(range(8)):
            out.append(goal(f"seeds_{key}", "not measured (seeds 0-7 not run)", None))
            continue
        misses = [f"seed {x['seed']} (expert {x['expert_success']:.3f}, learner "
                  f"{x['learner_success']:.3f})" for x in e["rows"]
                  if not DEFAULT_RUNS[key].seed_met(x)]
        figure = (f"{e['seeds_met']} of 8 seeds at the goal; least learner success "
                  f"{e['learner_min']:.3f}" + (f"; below it: {', '.join(misses)}" if misses
                                               else ""))
        out.append(goal(f"seeds_{key}", figure, e["all_met"], value=e["learner_min"],
                        **_measured(e)))
    return out


def _goals_harness(r: dict[str, Any]) -> list[dict[str, Any]]:
    """From ``harness.json`` (``python -m benchmarks``'s own record): met when a quick run of
    every module exited 0 within :data:`QUICK_HARNESS_MAX_S`."""
    if result_mode(r) != "quick":
        return [goal("quick_harness", f"not measured (a {result_mode(r)} run)", None)]
    mods = r.get("modules", [])
    failed = [m["name"] for m in mods if m.get("exit") != 0]
    slow = sorted(mods, key=lambda m: -m["seconds"])[:3]
    whole = "every module" if r.get("complete") else "not every module"
    figure = (f"{r['total_s']:.0f} s for {len(mods)} modules ({whole}"
              + (f"; failed: {failed}" if failed else "") + "); slowest: "
              + ", ".join(f"{m['name']} {m['seconds']:.0f} s" for m in slow))
    met = r.get("complete") and not failed and r["total_s"] <= QUICK_HARNESS_MAX_S
    return [goal("quick_harness", figure, bool(met), value=r["total_s"])]


GOAL_DERIVERS: dict[str, Callable[[dict[str, Any]], list[dict[str, Any]]]] = {
    "third_party": _goals_third_party,
    "craft_crm": _goals_craft,
    "sample_efficiency": _goals_sample,
    "noisy_learning": _goals_noisy,
    "continuous": _goals_continuous,
    "ltlf_compile": _goals_ltlf,
    "dfa_learning": _goals_dfa,
    "env_throughput": _goals_env,
    "ppo_throughput": _goals_ppo,
    "pipeline": _goals_pipeline,
    "presets": _goals_presets,
    "harness": _goals_harness,
    "fast_run": _goals_fast_run,
    "default_seeds": _goals_default_seeds,
}


def goals_for(name: str, result: dict[str, Any]) -> list[dict[str, Any]]:
    """The goal entries of benchmark ``name`` computed from its result dict (or JSON); the
    stored ``goals`` (entries with an ``id``) for a benchmark without a deriver."""
    fn = GOAL_DERIVERS.get(name)
    if fn is None:
        return [g for g in result.get("goals", []) if isinstance(g, dict) and g.get("id")]
    return fn(result)

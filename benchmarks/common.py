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
"""

from __future__ import annotations

import datetime as _dt
import json
import os
import platform
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

BENCH_DIR = Path(__file__).resolve().parent
DEFAULT_RESULTS_DIR = BENCH_DIR / "results"
# RBIL_BENCH_RESULTS_DIR redirects results (the CI smoke test writes to a temporary folder)
RESULTS_DIR = Path(os.environ.get("RBIL_BENCH_RESULTS_DIR", DEFAULT_RESULTS_DIR))
SMOKE_DIR = Path(tempfile.gettempdir()) / "rbil_bench_smoke"


# smoke runs check the harness, not speed: XLA's cheapest CPU code generation halves compiles
SMOKE_XLA_FLAGS = "--xla_backend_optimization_level=0 --xla_llvm_disable_expensive_passes=true"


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


def _command() -> str:
    """The command line of this process, ``python -m benchmarks.<name> ...`` for a module."""
    if not sys.argv:
        return ""
    prog = Path(sys.argv[0])
    if prog.suffix == ".py" and prog.resolve().parent == BENCH_DIR:
        head = "python -m benchmarks" + ("" if prog.stem == "__main__" else f".{prog.stem}")
    else:
        head = prog.name
    return " ".join([head, *sys.argv[1:]])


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
    return {
        "median": statistics.median(times),
        "min": min(times),
        "max": max(times),
        "repeats": repeats,
    }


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
    out = results_dir(bool(smoke))
    out.mkdir(parents=True, exist_ok=True)
    stem = result_stem(name, machine)
    path = atomic_write_json(out / f"{stem}.json", payload)
    md = markdown.rstrip()
    if RUN_MARK not in md:
        md += "\n\n" + run_footer(payload)
    atomic_write_text(out / f"{stem}.md", md + "\n")
    return path


def quick_smoke_main(name: str, doc: str | None, run: Callable[..., dict[str, Any]],
                     markdown: Callable[[dict[str, Any]], str]) -> None:
    """The command line of a benchmark whose only options are ``--quick`` and ``--smoke``:
    ``run(quick, smoke)``, write the result (JSON + markdown), print the markdown."""
    import argparse

    p = argparse.ArgumentParser(description=(doc or name).split("\n")[0])
    p.add_argument("--quick", action="store_true")
    p.add_argument("--smoke", action="store_true")
    a = p.parse_args()
    result = run(a.quick, a.smoke)
    write_result(name, result, markdown(result), smoke=a.smoke)
    print(markdown(result))


def merge_main(name: str, doc: str | None, run: Callable[..., dict[str, Any]],
               markdown: Callable[[dict[str, Any]], str], option: str, choices: list[str],
               row_keys: tuple[str, ...]) -> None:
    """The command line of a benchmark with ``--quick``, ``--smoke``, ``option`` (e.g.
    ``--envs``: the parts to run, default all) and ``--merge`` (keep the stored rows of the
    parts not rerun): ``run(quick, smoke, parts, stored)``, ``stored`` from
    :func:`stored_result` (``None`` without ``--merge``); writes and prints as
    :func:`quick_smoke_main`."""
    import argparse

    p = argparse.ArgumentParser(description=(doc or name).split("\n")[0])
    p.add_argument("--quick", action="store_true")
    p.add_argument("--smoke", action="store_true")
    p.add_argument(option, nargs="+", choices=choices, default=None,
                   help="the parts to run (default: all)")
    p.add_argument("--merge", action="store_true",
                   help="keep the stored rows of the parts not rerun")
    a = p.parse_args()
    stored = stored_result(name, a.smoke, row_keys) if a.merge else None
    result = run(a.quick, a.smoke, getattr(a, option.lstrip("-")), stored)
    write_result(name, result, markdown(result), smoke=a.smoke)
    print(markdown(result))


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
# the project's performance goals
# --------------------------------------------------------------------------------------------

# (id, benchmark whose JSON holds the figure, the goal as stated)
GOALS: list[tuple[str, str, str]] = [
    ("ltlf_time", "ltlf_compile", "LTLf/LDLf -> DFA compile < 0.1 s for each task"),
    ("ltlf_vs_flloat", "ltlf_compile", "LTLf/LDLf compile >= 100x faster than flloat 0.3.0"),
    ("rpni_vs_aalpy", "dfa_learning",
     "our RPNI at least as fast as AALpy's (APTA + merging, what run_RPNI does)"),
    ("rpni_vs_aalpy_end_to_end", "dfa_learning",
     "our RPNI at least as fast as AALpy's (learn_dfa end to end: + completion, minimisation)"),
    ("sat_vs_dfaid", "dfa_learning", "our SAT learner >= 5x faster than dfa-identify"),
    ("lstar_vs_aalpy", "dfa_learning", "our L* faster than AALpy's L* (same open oracle)"),
    ("env_vs_gymnax", "env_throughput",
     "breakout-ball >= 2x gymnax Breakout-MinAtar env steps/s"),
    ("bolt_env_overhead", "env_throughput",
     "restraining bolt <= 1.10x the bare env's time in a raw rollout (breakout-ball, 4096 envs x "
     "128 steps, random actions, taking turns)"),
    ("ppo_vs_purejaxrl", "ppo_throughput",
     "our PPO >= 1.2x PureJaxRL env steps/s at equal return (Breakout-MinAtar)"),
    ("bolt_overhead", "ppo_throughput", "restraining-bolt overhead on PPO steps/s <= 10%"),
    ("presets_variant_a", "presets",
     "PPO + true bolt, variant A (sapientino-omni, minecraft-teleport, breakout-bullets) >= 0.95"),
    ("presets_variant_b", "presets",
     "PPO + true bolt, variant B (sapientino-diff, minecraft-diff >= 0.95; breakout-ball >= 0.9)"),
    ("pipeline_sapientino", "pipeline", "`rbil run sapientino` <= 2 min"),
    ("pipeline_minecraft", "pipeline", "`rbil run minecraft` <= 2 min"),
    ("pipeline_breakout", "pipeline", "`rbil run breakout` <= 10 min"),
    ("success_sapientino", "pipeline",
     "sapientino: expert and learner success >= 0.95 (true DFA, `rbil run` defaults)"),
    ("success_minecraft", "pipeline",
     "minecraft: expert and learner success >= 0.95 (true DFA, `rbil run` defaults)"),
    ("success_breakout", "pipeline",
     "breakout: expert success >= 0.95, learner >= 0.9 (true DFA, `rbil run` defaults)"),
    ("continuous_learner", "continuous",
     "continuous brax learner >= 0.9 success, true DFA (`rbil run sapientino --learner "
     "continuous`)"),
    ("sample_efficiency_expert", "sample_efficiency",
     "true bolt: some learner reaches >= 0.95 success (true DFA) on each game's expert env "
     "within the original's budget (75k / 30k / 75k steps)"),
    ("sample_efficiency_learner", "sample_efficiency",
     "true bolt: some learner reaches >= 0.95 success (true DFA) on each game's learner env "
     "within the original's budget (Sapientino 75k, Minecraft 100k, Breakout 75k steps)"),
    ("craft_crm_steps", "craft_crm",
     "craft maps: q_crm's median normalised reward reaches 0.99 in fewer env steps than "
     "Toro Icarte's CRM (940k)"),
    ("craft_crm_speed", "craft_crm",
     "craft maps: q_crm >= 100x the env steps/s of Toro Icarte's tabular CRM (his code run "
     "on the same machine)"),
]
SUCCESS_GOALS = {"sapientino": (0.95, 0.95), "minecraft": (0.95, 0.95), "breakout": (0.95, 0.9)}
# sample efficiency (issue 22): success judged by the true DFA, within the original code's
# budgets (its *_config.yaml nb_steps): game -> (expert, learner) env steps
SAMPLE_SUCCESS = 0.95
ORIGINAL_BUDGETS = {"sapientino": (75_000, 75_000), "minecraft": (30_000, 100_000),
                    "breakout": (75_000, 75_000)}
# craft maps: the median normalised reward to reach, Toro Icarte's CRM's first step there
# (his results/summary/craft-crm.txt, used when the result does not carry his summary) and the
# speed-up over his tabular CRM run on the same machine
CRAFT_MEDIAN_TARGET = 0.99
CRAFT_HIS_CRM_STEPS = 940_000
CRAFT_SPEEDUP_MIN = 100.0
GOAL_TEXT = {gid: text for gid, _, text in GOALS}
PIPELINE_LIMITS_S = {"sapientino": 120.0, "minecraft": 120.0, "breakout": 600.0}
# a PPO run's final return counts as "equal" to PureJaxRL's when at least this fraction of it
EQUAL_RETURN_FRACTION = 0.9
# the bolted breakout-ball's raw rollout time over the bare env's, at most (bolt_env_overhead)
BOLT_ENV_OVERHEAD_MAX = 1.10


def goal(gid: str, figure: str, met: bool | None, **extra: Any) -> dict[str, Any]:
    """One goal entry: ``{"id", "goal", "figure", "met", **extra}`` (``met`` None: not
    measured; ``figure`` then says why)."""
    if gid not in GOAL_TEXT:
        raise ValueError(f"unknown goal id {gid!r}; valid: {sorted(GOAL_TEXT)}")
    return {"id": gid, "goal": GOAL_TEXT[gid], "figure": figure,
            "met": None if met is None else bool(met), **extra}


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
                all(x["ours"]["median"] < 0.1 for x in rows), value=o["median"])]
    measured = [x for x in rows if x.get("speedup_vs_flloat") is not None]
    if measured:
        low = min(measured, key=lambda x: x["speedup_vs_flloat"])
        bound = any(x.get("speedup_note") for x in measured)
        out.append(goal(
            "ltlf_vs_flloat",
            f"min speed-up {low['speedup_vs_flloat']:,.0f}x ({low['task']!r}) on "
            f"{len(measured)}/{len(rows)} tasks flloat was run on"
            + ("; timeouts give lower bounds" if bound else ""),
            all(x["speedup_vs_flloat"] >= 100 for x in measured),
            value=low["speedup_vs_flloat"]))
    else:
        st = {x.get("flloat", {}).get("status") for x in rows}
        why = "flloat not installed" if "not installed" in st else "flloat not run"
        out.append(goal("ltlf_vs_flloat", f"not measured ({why})", None))
    return out


_DFA_IDS = [("learn_dfa", "rpni_vs_aalpy_end_to_end"), ("APTA", "rpni_vs_aalpy"),
            ("SAT", "sat_vs_dfaid"), ("L*", "lstar_vs_aalpy")]
_DFA_COMPETITOR = {"rpni_vs_aalpy": "AALpy", "rpni_vs_aalpy_end_to_end": "AALpy",
                   "sat_vs_dfaid": "dfa-identify", "lstar_vs_aalpy": "AALpy"}


def _goals_dfa(r: dict[str, Any]) -> list[dict[str, Any]]:
    by_id: dict[str, dict] = {}
    for g in r.get("goals", []):
        gid = g.get("id") or next((i for k, i in _DFA_IDS if k in g.get("goal", "")), None)
        if gid:
            by_id[gid] = g
    dfaid_missing = any(c["results"].get("dfa-identify", {}).get("status") == "not installed"
                        or "dfa-identify" not in c["results"] for c in r.get("cases", []))
    out = []
    for gid in ("rpni_vs_aalpy", "rpni_vs_aalpy_end_to_end", "sat_vs_dfaid", "lstar_vs_aalpy"):
        g = by_id.get(gid)
        sp = (g or {}).get("speedups") or []
        if not sp:
            why = ("dfa-identify not installed" if gid == "sat_vs_dfaid" and dfaid_missing
                   else f"{_DFA_COMPETITOR[gid]} not run")
            out.append(goal(gid, f"not measured ({why})", None))
            continue
        need = 5.0 if gid == "sat_vs_dfaid" else 1.0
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
    ours, ref = envs.get("breakout-ball"), envs.get("gymnax Breakout-MinAtar")
    if r.get("ratio") is None or not ours or not ref:
        return goal("env_vs_gymnax", "not measured (gymnax or breakout-ball missing)", None)
    lo = ours["steps_per_s_min"] / ref["steps_per_s_max"]
    hi = ours["steps_per_s_max"] / ref["steps_per_s_min"]
    return goal("env_vs_gymnax",
                f"{r['ratio']:.2f}x ({ours['steps_per_s_median']:.3g} vs "
                f"{ref['steps_per_s_median']:.3g} steps/s median; range {lo:.2f}–{hi:.2f}x; "
                f"{r.get('num_envs')} envs x {r.get('num_steps')} steps)",
                r["ratio"] >= 2.0, value=r["ratio"])


def _goal_bolt_env_overhead(b: dict[str, Any]) -> dict[str, Any]:
    """From ``env_throughput``'s ``bolt_overhead``: the larger of the two readings' ratios."""
    parts = []
    for reading in ("obs_read", "obs_dropped"):
        x, bare = b[reading]["bolted"], b[reading]["bare"]
        per = x["round_ratios"]
        parts.append(f"{reading} {x['ratio']:.3f}x ({1e3 * bare['seconds_median']:.3g} -> "
                     f"{1e3 * x['seconds_median']:.3g} ms; per round "
                     f"{x['round_ratio_median']:.3f}x, {min(per):.2f}-{max(per):.2f}x)")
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
                        sp >= 1.2 and equal, value=sp))
    else:
        out.append(goal("ppo_vs_purejaxrl", "not measured (PureJaxRL not installed)", None))
    if ours and bolt:
        ov = r.get("bolt_overhead", 1.0 - bolt["steps_per_s"] / ours["steps_per_s"])
        per = r.get("round_bolt_overheads")
        paired = (f"; per round {100 * statistics.median(per):.1f}% "
                  f"({100 * min(per):.1f}% to {100 * max(per):.1f}%)" if per else "")
        out.append(goal("bolt_overhead",
                        f"{100 * ov:.1f}%: bolted {_steps_range(bolt)} vs bare "
                        f"{_steps_range(ours)}{paired}", ov <= 0.10, value=ov))
    else:
        out.append(goal("bolt_overhead", "not measured", None))
    return out


def _default_task(game: Any) -> str | None:
    """The default task of ``game`` (the goals are about ``rbil run GAME``'s defaults)."""
    from rbil_jax.imitation import GAMES

    return GAMES[game].default_task() if game in GAMES else None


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
            out.append(goal(gid, f"{s:.0f} s (limit {limit:.0f} s)", s <= limit, value=s))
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
                        e >= t_exp and le >= t_learn, value=le))
    return out


PRESET_GOALS = {
    "presets_variant_a": {"sapientino-omni": 0.95, "minecraft-teleport": 0.95,
                          "breakout-bullets": 0.95},
    "presets_variant_b": {"sapientino-diff": 0.95, "minecraft-diff": 0.95, "breakout-ball": 0.9},
}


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
                 p["success_sampled"] >= 0.9, value=p["success_sampled"])]


def _goals_craft(r: dict[str, Any]) -> list[dict[str, Any]]:
    """From ``craft_crm``: our first median >= target against his CRM's; our steps/s over his
    (median of the rounds his code ran here)."""
    ours = (r.get("first_reaching") or {}).get(str(CRAFT_MEDIAN_TARGET))
    his = ((r.get("his_first_reaching") or {}).get("crm") or {}).get(str(CRAFT_MEDIAN_TARGET),
                                                                      CRAFT_HIS_CRM_STEPS)
    runs = len(r.get("maps", [])) * int(r.get("seeds", 0))
    fig = (f"median {CRAFT_MEDIAN_TARGET} at "
           + ("never" if ours is None else f"{ours:,.0f}") + " steps vs his CRM's "
           + ("never" if his is None else f"{his:,.0f}") + f" ({runs} runs)")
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
    seeds) reached the success level within the original's budget."""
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
        out.append(goal(gid, "; ".join(parts), ok))
    return out


GOAL_DERIVERS: dict[str, Callable[[dict[str, Any]], list[dict[str, Any]]]] = {
    "craft_crm": _goals_craft,
    "sample_efficiency": _goals_sample,
    "continuous": _goals_continuous,
    "ltlf_compile": _goals_ltlf,
    "dfa_learning": _goals_dfa,
    "env_throughput": _goals_env,
    "ppo_throughput": _goals_ppo,
    "pipeline": _goals_pipeline,
    "presets": _goals_presets,
}


def goals_for(name: str, result: dict[str, Any]) -> list[dict[str, Any]]:
    """The goal entries of benchmark ``name`` computed from its result dict (or JSON); the
    stored ``goals`` (entries with an ``id``) for a benchmark without a deriver."""
    fn = GOAL_DERIVERS.get(name)
    if fn is None:
        return [g for g in result.get("goals", []) if isinstance(g, dict) and g.get("id")]
    return fn(result)

"""Benchmark: LTLf/LDLf -> minimal DFA compile time, ours vs flloat 0.3.0 vs ltlf2dfa + MONA.

Goals ``ltlf_time`` and ``ltlf_vs_flloat`` (thresholds ``benchmarks.common.LTLF_TIME_S`` and
``LTLF_SPEEDUP_VS_FLLOAT``): every task compiles fast, and much faster than flloat.

Competitors run in their own virtual environments, in a subprocess, one formula per process
with a per-formula timeout (a formula flloat cannot finish in time is reported as
``> timeout``, and the speed-up as a lower bound). Setup, never into the project's venv
(``$BENCH``: a folder of your choice outside the repository)::

    python3 -m venv "$BENCH/flloat" && "$BENCH/flloat/bin/pip" install flloat==0.3.0
    apt-get install mona            # Debian bookworm: mona 1.4-18
    python3 -m venv "$BENCH/ltlf2dfa" && "$BENCH/ltlf2dfa/bin/pip" install ltlf2dfa
    export RBIL_FLLOAT_PYTHON="$BENCH/flloat/bin/python"
    export RBIL_LTLF2DFA_PYTHON="$BENCH/ltlf2dfa/bin/python"

Run from the repository root::

    python -m benchmarks.ltlf_compile --quick      # small repeats, flloat on the cheap formulas
    python -m benchmarks.ltlf_compile              # all formulas, flloat timeout 600 s each
    python -m benchmarks.ltlf_compile --smoke      # 2 formulas, seconds (harness check)

Competitor interpreters: ``--flloat-python`` or else ``$RBIL_FLLOAT_PYTHON``;
``--ltlf2dfa-python`` or else ``$RBIL_LTLF2DFA_PYTHON`` (needs ``mona`` on ``PATH``). There is
no default: one not given, or not found, is "not installed" in its column, its goal "not
measured", and the benchmark still succeeds. The result records each competitor's version, not
its path. Times are wall-clock seconds of parse + DFA construction (ours includes
minimisation); flloat's parser object is built outside the timed region.
"""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path
from typing import Any

from benchmarks.common import (
    FLLOAT,
    LTLF2DFA,
    LTLF_SPEEDUP_VS_FLLOAT,
    LTLF_TIME_S,
    add_competitor_option,
    bench_parser,
    describe_competitor,
    locate,
    md_table,
    met_text,
    repeat_timing,
    timing_summary,
    write_result,
)

NAME = "ltlf_compile"

_NONE_S = "(!bad_beep & !red & !green & !blue)"
_F8 = tuple(f"f{i}" for i in range(8))
_SEQ10 = [_F8[i % 8] for i in range(10)]
_NONE8 = "(" + " & ".join(f"!{f}" for f in _F8) + ")*"

# (name, logic, formula (spaced, so flloat's lexer accepts it), fluents, cheap for flloat)
TASKS: list[tuple[str, str, str, tuple[str, ...], bool]] = [
    ("F(a&F(b&Fc))", "ltlf", "F(a & F(b & F c))", ("a", "b", "c"), True),
    ("F(a&F(b&F(c&Fd)))", "ltlf", "F(a & F(b & F(c & F d)))", ("a", "b", "c", "d"), False),
    ("Fa&Fb&Fc&Fd", "ltlf", "F a & F b & F c & F d", ("a", "b", "c", "d"), False),
    ("sapientino (LDLf)", "ldlf",
     f"<{_NONE_S}*; red; {_NONE_S}*; green; {_NONE_S}*; blue>tt",
     ("red", "green", "blue", "bad_beep"), True),
    ("minecraft bridge (LTLf)", "ltlf", "F(iron & F factory) & F(wood & F factory)",
     ("wood", "grass", "iron", "toolshed", "workbench", "factory"), False),
    ("breakout (LDLf)", "ldlf",
     "<(!c0 & !c1 & !c2)*; c0 & !c1 & !c2; (!c1 & !c2)*; c1 & !c2; (!c2)*; c2>tt",
     ("c0", "c1", "c2"), True),
    ("10-step F-sequence, 8 fluents", "ltlf",
     "F(" + " & F(".join(_SEQ10) + ")" * 10, _F8, False),
    ("10-step LDLf sequence, 8 fluents", "ldlf",
     f"<{_NONE8}; " + f"; {_NONE8}; ".join(_SEQ10) + ">tt", _F8, False),
]

# one formula in a competitor's interpreter (argv: tool, logic, formula, repeats, budget s):
# ``repeats`` timed parse + construction runs, one JSON line each, stopping once over budget
_CHILD = r"""
import json, sys, time
tool, logic, text = sys.argv[1], sys.argv[2], sys.argv[3]
repeats, budget = int(sys.argv[4]), float(sys.argv[5])
if tool == "flloat":
    from flloat.parser.ldlf import LDLfParser
    from flloat.parser.ltlf import LTLfParser
    parser = LTLfParser() if logic == "ltlf" else LDLfParser()
    build, size = (lambda f: f.to_automaton()), (lambda dfa: {"states": len(dfa.states)})
else:
    from ltlf2dfa.parser.ltlf import LTLfParser
    parser = LTLfParser()
    build, size = (lambda f: f.to_dfa()), (lambda dot: {})
spent = 0.0
for _ in range(repeats):
    t0 = time.perf_counter()
    out = build(parser(text))
    dt = time.perf_counter() - t0
    spent += dt
    print(json.dumps({"time": dt, **size(out)}), flush=True)
    if spent > budget:
        break
"""


def _competitor(python: Path | None, tool: str, logic: str, text: str, repeats: int,
                timeout: float) -> dict[str, Any]:
    """Time one formula in a competitor's interpreter (``tool``: ``"flloat"`` or
    ``"ltlf2dfa"``); ``status`` is ok / timeout / error / not installed (``python`` None)."""
    if python is None:
        return {"status": "not installed"}
    try:
        proc = subprocess.run(
            [str(python), "-c", _CHILD, tool, logic, text, str(repeats), str(timeout / 3)],
            capture_output=True, text=True, timeout=timeout,
        )
        out, status = proc.stdout, "ok" if proc.returncode == 0 else "error"
        lines = proc.stderr.strip().splitlines() if proc.returncode else []
        named = [ln for ln in lines if "Error" in ln or "Exception" in ln]
        err = (named or lines)[-1:]
    except subprocess.TimeoutExpired as e:
        raw = e.stdout or b""
        out = raw.decode() if isinstance(raw, bytes) else raw
        status, err = "timeout", []
    runs = [json.loads(line) for line in out.splitlines() if line.startswith("{")]
    res: dict[str, Any] = {"status": status, "timeout_s": timeout}
    if err:
        res["error"] = err[0][:200]
    if runs:
        res.update(timing_summary([r["time"] for r in runs]))
        if "states" in runs[0]:
            res["states"] = runs[0]["states"]
    if status == "timeout" and not runs:
        res["lower_bound_s"] = timeout
    return res


def _fmt_time(r: dict[str, Any]) -> str:
    if r.get("status") == "not installed":
        return "not installed"
    if r.get("status") == "skipped":
        return r.get("why", "skipped")
    if "median" in r:
        return f"{r['median']:.3g} s ({r['min']:.3g}–{r['max']:.3g}, n={r['repeats']})"
    if r.get("status") == "timeout":
        return f"> {r['timeout_s']:.0f} s (timeout)"
    return f"error: {r.get('error', '?')}"


def run(quick: bool, flloat_python: str | None = None, ltlf2dfa_python: str | None = None,
        timeout: float | None = None, smoke: bool = False) -> dict[str, Any]:
    from rbil_jax.automata.logic import compile_ldlf, compile_ltlf

    fl_py, l2d_py = locate(FLLOAT, flloat_python), locate(LTLF2DFA, ltlf2dfa_python)
    have_mona = shutil.which("mona") is not None
    quick = quick or smoke
    timeout = timeout or (30.0 if smoke else 60.0 if quick else 600.0)
    ours_repeats = 2 if smoke else 5 if quick else 30
    comp_repeats = 1 if quick else 3
    # smoke: the cheapest LTLf and LDLf tasks only
    tasks = [TASKS[0], TASKS[5]] if smoke else TASKS

    rows = []
    for name, logic, text, fluents, cheap in tasks:
        fn = compile_ltlf if logic == "ltlf" else compile_ldlf
        dfa = fn(text, fluents)
        ours = repeat_timing(lambda fn=fn, text=text, fluents=fluents: fn(text, fluents),
                             repeats=ours_repeats, warmup=1)
        if quick and not cheap:
            fl = {"status": "skipped", "why": "skipped (quick mode)"}
        else:
            fl = _competitor(fl_py, "flloat", logic, text, comp_repeats, timeout)
        if logic != "ltlf":
            mona = {"status": "skipped", "why": "n/a (LTLf only)"}
        elif not have_mona:
            mona = {"status": "not installed"}
        else:
            mona = _competitor(l2d_py, "ltlf2dfa", logic, text,
                               1 if smoke else 3 if quick else 10, timeout)
        if "median" in fl:
            ratio, ratio_txt = fl["median"] / ours["median"], None
        elif fl.get("status") == "timeout":
            ratio, ratio_txt = fl["timeout_s"] / ours["median"], "lower bound"
        else:
            ratio, ratio_txt = None, None
        rows.append({
            "task": name, "logic": logic, "formula": text, "fluents": list(fluents),
            "states": dfa.n_states, "ours": ours, "flloat": fl, "ltlf2dfa_mona": mona,
            "speedup_vs_flloat": ratio, "speedup_note": ratio_txt,
            "under_time_goal": ours["median"] < LTLF_TIME_S,
            "speedup_goal": None if ratio is None else ratio >= LTLF_SPEEDUP_VS_FLLOAT,
        })

    time_goal = all(r["under_time_goal"] for r in rows)
    measured = [r for r in rows if r["speedup_goal"] is not None]
    # None: flloat measured on no task (not installed, or skipped), so not measured
    speed_goal = all(r["speedup_goal"] for r in measured) if measured else None
    return {
        "quick": quick, "smoke": smoke, "timeout_s": timeout, "rows": rows,
        "goal": f"each task < {LTLF_TIME_S:g} s and >= {LTLF_SPEEDUP_VS_FLLOAT:g}x faster "
                "than flloat 0.3.0",
        "goal_time_met": time_goal,
        "goal_speedup_met": speed_goal,
        "speedup_measured_on": [r["task"] for r in measured],
        "competitors": {c.name: None if py is None else describe_competitor(c, py)
                        for c, py in ((FLLOAT, fl_py), (LTLF2DFA, l2d_py))},
    }


def markdown(result: dict[str, Any]) -> str:
    header = ["task", "logic", "k", "states", "ours (median, min–max)", "flloat 0.3.0",
              "speed-up vs flloat", "ltlf2dfa + MONA", f"< {LTLF_TIME_S:g} s"]
    table = []
    for r in result["rows"]:
        o = r["ours"]
        sp = r["speedup_vs_flloat"]
        sp_txt = "—" if sp is None else (f"> {sp:,.0f}x" if r["speedup_note"] else f"{sp:,.0f}x")
        table.append([
            r["task"], r["logic"], len(r["fluents"]),
            f"{r['states']}" + (f" (flloat {r['flloat']['states']})"
                                if "states" in r["flloat"] else ""),
            f"{o['median'] * 1e3:.2f} ms ({o['min'] * 1e3:.2f}–{o['max'] * 1e3:.2f}, "
            f"n={o['repeats']})",
            _fmt_time(r["flloat"]), sp_txt, _fmt_time(r["ltlf2dfa_mona"]),
            "yes" if r["under_time_goal"] else "**no**",
        ])
    lines = [
        "## LTLf/LDLf -> DFA compile time",
        "",
        md_table(header, table),
        "",
        f"Goal: {result['goal']}. Time goal: {met_text(result['goal_time_met'])}. Speed-up "
        f"goal: {met_text(result['goal_speedup_met'])} (on the tasks flloat was run on: "
        f"{', '.join(result['speedup_measured_on']) or 'none'}; a timeout gives a lower bound).",
        "",
        f"Per-formula competitor timeout {result['timeout_s']:.0f} s; competitors run in "
        "their own venvs in a subprocess (see the script's docstring). "
        + ("Quick mode: flloat only on the cheap formulas, few repeats. " if result["quick"]
           else ""),
    ]
    return "\n".join(lines)


def main() -> None:
    p = bench_parser(__doc__, NAME, smoke_help="2 formulas, few repeats (seconds)")
    add_competitor_option(p, FLLOAT)
    add_competitor_option(p, LTLF2DFA)
    p.add_argument("--timeout", type=float, default=None, help="per-formula competitor timeout")
    a = p.parse_args()
    result = run(a.quick, a.flloat_python, a.ltlf2dfa_python, a.timeout, smoke=a.smoke)
    md = markdown(result)
    path = write_result(NAME, result, md)
    print(md)
    print(f"wrote {path}")


if __name__ == "__main__":
    main()

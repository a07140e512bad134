"""The benchmark harness: every benchmark's ``--smoke`` run writes well-formed results into
``$RBIL_BENCH_RESULTS_DIR`` (never ``benchmarks/results``), competitors absent are recorded as
"not installed" / "not measured" (never a figure, never an error), and ``--assemble`` builds
RESULTS.md with the Goals table.

No speed is asserted. As in CI, the competitors' environment variables either point at paths
that do not exist (flloat, ltlf2dfa, dfa-identify) or are unset (PureJaxRL): both must read
"not measured". The module smokes run two at a time (CI has 2 cores) with the runner's smoke
XLA flags (cheapest code generation: compiling PPO is most of their time).
"""

from __future__ import annotations

import ast
import json
import os
import re
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:  # benchmarks/ is not an installed package (CI: pip install -e .)
    sys.path.insert(0, str(ROOT))

from benchmarks import common  # noqa: E402
from benchmarks.__main__ import BENCHMARKS, available, goals_table, load_results  # noqa: E402

MISSING = "/nonexistent/competitor/bin/python"
# given but absent; PureJaxRL's variables are left unset instead (see _env)
COMPETITORS_ABSENT = {
    common.FLLOAT.env_var: MISSING,
    common.LTLF2DFA.env_var: MISSING,
    common.DFA_IDENTIFY.env_var: MISSING,
}
UNSET = (common.PUREJAXRL.env_var, common.PUREJAXRL_PYTHON.env_var, common.BASELINE.env_var)
MODULES = available()
# smoked in the default suite (no training of a learner: seconds each); the others' smokes run
# under -m slow (each one trains PPO, a minute or more on 2 cores), and the default suite renders
# their stored results (test_stored_results_render)
LIGHT = [m for m in ("ltlf_compile", "dfa_learning", "env_throughput", "ppo_throughput",
                     "scaling") if m in MODULES]
HEAVY = [m for m in MODULES if m not in LIGHT]

# keys every result JSON has, and each benchmark's own
COMMON_KEYS = {"name", "machine", "mode", "quick"}
MACHINE_KEYS = {"cpu", "cores", "python", "date", "command", "jax", "backend", "device"}
OWN_KEYS = {
    "ltlf_compile": {"rows", "goal_time_met", "goal_speedup_met", "goals"},
    "dfa_learning": {"cases", "goals"},
    "env_throughput": {"envs", "ratio", "num_envs", "num_steps", "goals"},
    "ppo_throughput": {"ours", "ours_bolt", "purejaxrl", "bolt_overhead", "goals"},
    "scaling": {"env_scaling", "ppo_num_envs", "ppo_seeds", "sizes", "plot"},
    "shaping": {"runs"},
    "presets": {"presets", "ablation"},
    "ball_ceiling": {"starts", "n_starts", "n_solvable", "ceiling"},
    "ball_seeds": {"env", "seeds", "configs"},
    "pipeline": {"games", "runs", "goals"},
    "noisy_learning": {"rows", "trace_sets", "stability", "timing", "learner_success", "goals"},
    "continuous": {"rows", "goals"},
    "third_party": {"runs", "throughput"},
    "kill_resume": {"kills", "tally", "missed", "segments_s", "chains", "problems"},
    "sample_efficiency": {"envs", "learners", "goals"},
    "craft_crm": {"maps", "seeds", "ours", "his", "first_reaching", "steps_per_s", "goals"},
    "default_seeds": {"games", "goals"},
    "sweep_batch": {"rounds", "ratio_median", "seeds", "batch_seeds"},
}
GOAL_KEYS = {"id", "goal", "figure", "met"}
SMOKE_TIMEOUT_S = 420.0  # one smoke run takes < 2 min on 2 loaded cores


def _env(folder: Path) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in UNSET}
    return common.smoke_env({**env, **COMPETITORS_ABSENT, "JAX_PLATFORMS": "cpu",
                             "RBIL_BENCH_RESULTS_DIR": str(folder), "PYTHONPATH": str(ROOT)})


REAL = ROOT / "benchmarks" / "results"


def _snapshot() -> dict[str, tuple[int, int]]:
    return {p.name: (p.stat().st_mtime_ns, p.stat().st_size) for p in REAL.glob("*")}


@pytest.fixture(scope="module")
def real_before() -> dict[str, tuple[int, int]]:
    return _snapshot()


def run_smokes(folder: Path, modules: list[str]) -> None:
    """Run each module's ``--smoke`` (two at a time) into ``folder``; assert they all pass."""
    env = _env(folder)
    # heaviest first, so the two workers finish together
    order = sorted(modules, key=lambda m: ("ppo" not in m and m != "scaling", m))
    pending, running, failed = [(n, 0) for n in order], [], []
    while pending or running:
        while pending and len(running) < 2:
            name, tries = pending.pop(0)
            log = open(folder / f"{name}.log", "w")  # noqa: SIM115 - closed below
            proc = subprocess.Popen([sys.executable, "-m", f"benchmarks.{name}", "--smoke"],
                                    cwd=ROOT, env=env, stdout=log, stderr=subprocess.STDOUT)
            running.append((name, proc, log, tries, time.monotonic()))
        time.sleep(0.2)
        for item in list(running):
            name, proc, log, tries, started = item
            if proc.poll() is None and time.monotonic() - started > SMOKE_TIMEOUT_S:
                # XLA's CPU runtime has been seen to hang (all threads idle) on a jitted,
                # vmapped PPO run on an oversubscribed machine: kill and retry once
                proc.kill()
                proc.wait()
                log.close()
                running.remove(item)
                if tries == 0:
                    pending.append((name, 1))
                else:
                    failed.append((name, f"timed out twice after {SMOKE_TIMEOUT_S} s"))
                continue
            if proc.poll() is not None:
                log.close()
                running.remove(item)
                if proc.returncode:
                    failed.append((name, (folder / f"{name}.log").read_text()[-3000:]))
    assert not failed, failed


@pytest.fixture(scope="module")
def smoke_dir(tmp_path_factory, real_before) -> Path:
    """The :data:`LIGHT` modules' smoke results, in one temporary results folder."""
    folder = tmp_path_factory.mktemp("bench_results")
    run_smokes(folder, LIGHT)
    return folder


def _load(folder: Path, name: str) -> dict:
    with open(folder / f"{name}.json") as fh:
        return json.load(fh)


def test_smoke_never_writes_real_results(smoke_dir, real_before):
    assert _snapshot() == real_before
    assert {p.name for p in smoke_dir.glob("*.json")} == {f"{m}.json" for m in LIGHT}


@pytest.mark.parametrize("name", LIGHT)
def test_smoke_result_is_well_formed(smoke_dir, name):
    check_well_formed(smoke_dir, name)


@pytest.mark.slow
def test_heavy_smokes_are_well_formed(tmp_path, real_before):
    run_smokes(tmp_path, HEAVY)
    assert _snapshot() == real_before
    for name in HEAVY:
        check_well_formed(tmp_path, name)


@pytest.mark.parametrize("name", HEAVY)
def test_stored_results_render(name):
    """A module's markdown and goals from its stored (real) result: the shapes of full runs."""
    import importlib

    path = REAL / f"{name}.json"
    assert path.exists(), f"{name}: run it (python -m benchmarks.{name}) to store its result"
    data = json.loads(path.read_text())
    md = importlib.import_module(f"benchmarks.{name}").markdown(data)
    assert md.startswith("#")
    if name in common.GOAL_DERIVERS:
        for g in common.goals_for(name, data):
            assert GOAL_KEYS <= set(g) and g["met"] in (True, False, None), g


def check_well_formed(folder: Path, name: str) -> None:
    data = _load(folder, name)
    assert data["name"] == name
    assert data["mode"] == "smoke" and data["smoke"] is True
    missing = (COMMON_KEYS | OWN_KEYS[name]) - set(data)
    assert not missing, f"{name}.json lacks {sorted(missing)}"
    assert MACHINE_KEYS <= set(data["machine"]), sorted(MACHINE_KEYS - set(data["machine"]))
    assert data["machine"]["command"] == f"python -m benchmarks.{name} --smoke"
    md = (folder / f"{name}.md").read_text()
    assert md.startswith("## ") or md.startswith("### ")
    assert common.RUN_MARK in md and "mode smoke" in md
    assert f"backend {data['machine']['backend']}" in md
    for g in data.get("goals", []):
        assert GOAL_KEYS <= set(g), g
        assert g["goal"] == common.GOAL_TEXT[g["id"]]
        assert g["met"] in (True, False, None)


def test_smoke_competitors_not_installed_are_recorded(smoke_dir):
    ltlf = _load(smoke_dir, "ltlf_compile")
    assert all(r["flloat"]["status"] == "not installed" for r in ltlf["rows"])
    assert all(r["speedup_vs_flloat"] is None for r in ltlf["rows"])
    dfa = _load(smoke_dir, "dfa_learning")
    assert all(c["results"]["dfa-identify"] == {"status": "not installed"}
               for c in dfa["cases"])
    ppo = _load(smoke_dir, "ppo_throughput")
    assert ppo["purejaxrl"] is None
    goals = {g["id"]: g for name in ("ltlf_compile", "dfa_learning", "ppo_throughput")
             for g in _load(smoke_dir, name)["goals"]}
    for gid, who in (("ltlf_vs_flloat", "flloat"), ("sat_vs_dfaid", "dfa-identify"),
                     ("ppo_vs_purejaxrl", "PureJaxRL")):
        assert goals[gid]["met"] is None
        assert f"{who} not installed" in goals[gid]["figure"]
    # figures we do measure are real numbers
    assert goals["ltlf_time"]["met"] in (True, False) and goals["ltlf_time"]["value"] > 0
    assert goals["bolt_overhead"]["met"] in (True, False)
    assert ltlf["goal_speedup_met"] is None  # no flloat: not measured, not "not met"
    assert ltlf["competitors"] == {"flloat": None, "ltlf2dfa": None}
    assert dfa["competitors"] == {"dfa-identify": None}
    # PureJaxRL's variables unset: the run says so and succeeds (the fixture checked rc 0)
    log = (smoke_dir / "ppo_throughput.log").read_text()
    assert "PureJaxRL: not measured (no location: give --purejaxrl" in log
    assert "not measured" in (smoke_dir / "ppo_throughput.md").read_text()


def test_smoke_results_record_no_competitor_path(smoke_dir):
    """A competitor's location is machine-specific: no result file repeats it."""
    for path in smoke_dir.glob("*.json"):
        assert "/nonexistent" not in path.read_text(), path.name
    for path in smoke_dir.glob("*.md"):
        assert "/nonexistent" not in path.read_text(), path.name


def test_smoke_scaling_sizes_and_plot(smoke_dir):
    data = _load(smoke_dir, "scaling")
    sz = data["sizes"]
    assert [r["num_envs"] for r in data["env_scaling"]] == sz["env_num_envs"] * 2
    assert [r["num_envs"] for r in data["ppo_num_envs"]] == sz["ppo_num_envs"]
    assert [r["seeds"] for r in data["ppo_seeds"]] == sz["seeds"]
    for r in data["env_scaling"] + data["ppo_num_envs"] + data["ppo_seeds"]:
        assert r["steps_per_s_min"] <= r["steps_per_s_median"] <= r["steps_per_s_max"]
        assert r["peak_rss_mib"] > 0
    for r in data["ppo_seeds"]:  # steps count every seed
        assert r["env_steps"] == r["seeds"] * r["num_envs"] * 32 * r["updates"]
    png = smoke_dir / data["plot"]
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_assemble_goals_table(smoke_dir):
    proc = subprocess.run([sys.executable, "-m", "benchmarks", "--assemble"], cwd=ROOT,
                          env=_env(smoke_dir), capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    text = (smoke_dir / "RESULTS.md").read_text()
    assert text.index("## Goals") < text.index("## LTLf/LDLf")
    for _, _, goal_text in common.GOALS:
        assert goal_text in text, goal_text
    assert text.count("not measured yet") >= 3  # the pipeline goals (no pipeline.json)
    assert text.count(common.RUN_MARK) == len(LIGHT)  # every section names its machine
    for name in BENCHMARKS:
        if name in LIGHT:
            assert f"command `python -m benchmarks.{name} --smoke`" in text


def test_goals_table_accelerator_column_and_missing(smoke_dir):
    results = load_results(smoke_dir)
    table = goals_table(results)
    assert "on gpu" not in table
    fake = json.loads(json.dumps(results["env_throughput"]["cpu"]))
    fake["machine"]["backend"] = "gpu"  # a result measured elsewhere gets its own column
    results["env_throughput"]["gpu"] = fake
    table = goals_table(results)
    assert "on gpu" in table.splitlines()[0]
    assert common.result_stem("scaling", {"backend": "gpu"}) == "scaling.gpu"
    assert common.result_stem("scaling", {"backend": "cpu"}) == "scaling"
    empty = goals_table({})
    assert empty.count("not measured yet") == len(common.GOALS)


def test_runner_smoke_only(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "benchmarks", "--smoke", "--only",
                           "ltlf_compile"], cwd=ROOT, env=_env(tmp_path), capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert _load(tmp_path, "ltlf_compile")["mode"] == "smoke"
    assert (tmp_path / "RESULTS.md").exists()
    bad = subprocess.run([sys.executable, "-m", "benchmarks", "--only", "nope"], cwd=ROOT,
                         env=_env(tmp_path), capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "nope" in bad.stderr


def test_runner_records_a_whole_run_in_harness_json(tmp_path, monkeypatch):
    import benchmarks.__main__ as runner

    names = ["ltlf_compile", "dfa_learning"]
    monkeypatch.setattr(runner, "available", lambda: names)
    monkeypatch.setattr(runner.subprocess, "call",
                        lambda cmd, **kw: 3 if cmd[2] == "benchmarks.dfa_learning" else 0)
    monkeypatch.setenv("RBIL_BENCH_RESULTS_DIR", str(tmp_path))
    assert runner.main(["--smoke"]) == 1  # a module failed
    r = _load(tmp_path, "harness")
    assert r["mode"] == "smoke" and r["complete"]
    assert [(m["name"], m["exit"]) for m in r["modules"]] == [(names[0], 0), (names[1], 3)]
    assert r["goals"][0]["met"] is None  # only a quick run is judged
    assert "## harness" in (tmp_path / "RESULTS.md").read_text()
    monkeypatch.setattr(runner.subprocess, "call", lambda cmd, **kw: 0)
    (tmp_path / "harness.json").unlink()
    assert runner.main(["--smoke", "--only", "ltlf_compile"]) == 0
    assert not (tmp_path / "harness.json").exists()  # a partial run is no harness figure


def test_runner_shares_one_fresh_compile_cache_per_run(tmp_path, monkeypatch):
    import benchmarks.__main__ as runner

    names = ["ltlf_compile", "dfa_learning"]
    seen = []

    def call(cmd, env, **kw):
        cache = Path(env["JAX_COMPILATION_CACHE_DIR"])
        seen.append((cache, cache.is_dir() and not any(cache.iterdir())))
        (cache / f"{cmd[2]}.bin").write_bytes(b"x")  # what a module would compile
        return 0

    monkeypatch.setattr(runner, "available", lambda: names)
    monkeypatch.setattr(runner.subprocess, "call", call)
    monkeypatch.setenv("RBIL_BENCH_RESULTS_DIR", str(tmp_path))
    monkeypatch.setenv("JAX_COMPILATION_CACHE_DIR", str(tmp_path / "callers"))
    assert runner.main(["--smoke"]) == 0
    (first, empty), (second, _) = seen
    assert empty and first == second != tmp_path / "callers"  # fresh, shared, not the caller's
    assert not first.exists()  # deleted after the run
    assert _load(tmp_path, "harness")["compile_cache"] == runner.COMPILE_CACHE
    seen.clear()
    assert runner.main(["--smoke"]) == 0
    assert seen[0][0] != first and seen[0][1]  # the next run starts cold


@pytest.mark.parametrize("total, exits, complete, met", [
    (590.0, [0, 0], True, True), (601.0, [0, 0], True, False), (100.0, [0, 2], True, False),
    (100.0, [0, 0], False, False)])
def test_quick_harness_goal(total, exits, complete, met):
    mods = [{"name": n, "seconds": total / 2, "exit": e} for n, e in zip("ab", exits, strict=True)]
    g = common.goals_for("harness", {"mode": "quick", "modules": mods, "total_s": total,
                                     "complete": complete})[0]
    assert g["id"] == "quick_harness" and g["met"] is met and g["value"] == total


def test_results_dir_smoke_default(monkeypatch):
    monkeypatch.delenv("RBIL_BENCH_RESULTS_DIR", raising=False)
    assert common.results_dir(smoke=True) == common.SMOKE_DIR
    assert common.results_dir(smoke=False) == common.DEFAULT_RESULTS_DIR
    monkeypatch.setenv("RBIL_BENCH_RESULTS_DIR", "/tmp/x")
    assert common.results_dir(smoke=True) == Path("/tmp/x")


def test_bolt_overhead_figure_is_the_paired_per_round_median():
    from benchmarks.env_throughput import _vs_bare

    # the machine twice as slow in some rounds, and once between a round's two runs: the two
    # medians land in different modes, while four rounds of five say 1.05x
    bare = [0.1, 0.1, 0.2, 0.2, 0.1]
    times = {"bare": bare, "bolted": [0.105, 0.105, 0.21, 0.21, 0.21]}
    x = _vs_bare(times, "bolted")
    assert x["ratio"] > 1.10 and x["round_ratio_median"] == pytest.approx(1.05)
    b = {"obs_read": {"bare": {"seconds_median": 0.2}, "bolted": x},
         "obs_dropped": {"bare": {"seconds_median": 0.1}, "bolted": x},
         "num_envs": 8, "num_steps": 4, "rounds": 5, "ratio": x["round_ratio_median"]}
    g = {g["id"]: g for g in common.goals_for("env_throughput", {"envs": {}, "ratio": None,
                                                                   "bolt_overhead": b})}
    assert g["bolt_env_overhead"]["met"] is True and "per round 1.050x" in g[
        "bolt_env_overhead"]["figure"]


def test_goal_entries_from_figures():
    r = {"envs": {"breakout-ball": {"steps_per_s_median": 3.0, "steps_per_s_min": 2.0,
                                    "steps_per_s_max": 4.0},
                  "gymnax Breakout-MinAtar": {"steps_per_s_median": 2.0,
                                              "steps_per_s_min": 1.0, "steps_per_s_max": 2.5}},
         "ratio": 1.5, "num_envs": 8, "num_steps": 4}
    (g,) = common.goals_for("env_throughput", r)
    assert g["id"] == "env_vs_gymnax" and g["met"] is False and "1.50x" in g["figure"]
    assert common.goals_for("env_throughput", {"envs": {}, "ratio": None})[0]["met"] is None
    pipe = common.goals_for("pipeline", {"runs": {"sapientino": {"seconds": 100.0},
                                                  "breakout": {"seconds": 700.0}}})
    by = {g["id"]: g for g in pipe}
    assert by["pipeline_sapientino"]["met"] is True
    assert by["pipeline_breakout"]["met"] is False
    assert by["pipeline_minecraft"]["met"] is None
    assert by["pipeline_minecraft"]["figure"] == "not measured yet"
    with pytest.raises(ValueError, match="unknown goal id"):
        common.goal("nope", "x", True)
    ppo = {"ours": {"env_steps": 10, "steps_per_s": 12.0, "final_return": 1.0},
           "ours_bolt": {"env_steps": 10, "steps_per_s": 11.5, "final_return": 1.0},
           "purejaxrl": {"env_steps": 10, "steps_per_s": 9.0, "final_return": 2.0},
           "bolt_overhead": 1 - 11.5 / 12.0}
    by = {g["id"]: g for g in common.goals_for("ppo_throughput", ppo)}
    assert by["bolt_overhead"]["met"] is True
    assert by["ppo_vs_purejaxrl"]["met"] is False  # faster, but return not equal
    # the per-round (paired) ratios are shown beside the ratio of the medians
    ppo["purejaxrl"]["final_return"] = 1.0
    ppo["round_speedups"] = [1.25, 1.4, 1.3]
    g = {g["id"]: g for g in common.goals_for("ppo_throughput", ppo)}["ppo_vs_purejaxrl"]
    assert g["met"] is True and "1.33x" in g["figure"] and "per round 1.30x (1.25-1.40x)" in g[
        "figure"]
    ppo["round_bolt_overheads"] = [0.02, -0.01, 0.05]
    g = {g["id"]: g for g in common.goals_for("ppo_throughput", ppo)}["bolt_overhead"]
    assert g["met"] is True and "per round 2.0% (-1.0% to 5.0%)" in g["figure"]


def test_ppo_throughput_round_overheads_pair_the_runs_of_a_round():
    from benchmarks.ppo_throughput import round_overheads

    r = {"ours": {"timing": {"times": [10.0, 12.0]}},
         "ours_bolt": {"timing": {"times": [11.0, 12.0]}}}
    assert round_overheads(r) == pytest.approx([1 - 10 / 11, 0.0])


def test_pipeline_merge_replaces_the_same_game_and_task_and_keeps_the_rest():
    from benchmarks.pipeline import merge_entries

    old = [{"game": "sapientino", "task": "rgb", "v": 1}, {"game": "breakout",
                                                          "task": "left_to_right", "v": 1}]
    new = [{"game": "breakout", "task": "left_to_right", "v": 2},
           {"game": "minecraft", "task": "get_gem", "v": 2}]
    got = merge_entries(old, new)
    assert [(r["game"], r["v"]) for r in got] == [
        ("sapientino", 1), ("breakout", 2), ("minecraft", 2)]
    assert merge_entries([], new) == new and merge_entries(old, []) == old


def test_pipeline_goals_carry_the_dates_of_their_entries():
    """A merged file's goals are dated by the entries they come from, not by the file; an
    entry from before per-entry dates has none, and its goal the file's."""
    def entry(game, task, success, **kw):
        return {"game": game, "task": task, "expert_success": 1.0, "learner_success": success,
                **kw}

    r = {"runs": {"sapientino": {"seconds": 50.0},
                  "breakout": {"seconds": 300.0, "measured": "2026-12-24 21:25 UTC"}},
         "games": [entry("sapientino", "rgb", 0.98),
                   entry("breakout", "left_to_right", 0.93, measured="2026-12-24 21:25 UTC")]}
    by = {g["id"]: g for g in common.goals_for("pipeline", r)}
    assert by["pipeline_breakout"]["measured"] == "2026-12-24 21:25 UTC"
    assert by["success_breakout"]["measured"] == "2026-12-24 21:25 UTC"
    assert "measured" not in by["pipeline_sapientino"]  # the file's date stands
    assert "measured" not in by["success_sapientino"]
    assert "measured" not in by["pipeline_minecraft"]  # not measured: no date


def test_sample_efficiency_trains_every_game_under_the_tuned_termination():
    """The benchmark's bolts end training episodes as the presets were tuned
    (:data:`benchmarks.common.TUNED_TERMINATE_ON`), not at Breakout's own default."""
    from benchmarks import sample_efficiency as se
    from rbil_jax.pipeline.config import ImitationConfig

    assert ImitationConfig(game="breakout").terminate_on != common.TUNED_TERMINATE_ON
    for env_name in ("breakout-ball", "sapientino-diff"):
        benv, _, _ = se.bolted_env(env_name, 0.99)
        assert benv.tables.terminate_on == common.TUNED_TERMINATE_ON == "accept"


def test_sample_efficiency_reruns_only_the_learners_asked_and_keeps_the_others(monkeypatch):
    """``--learners``: a rerun env keeps its stored rows of the other learners (in the
    benchmark's learner order); without it the env's rows are all fresh; other envs are kept."""
    from benchmarks import sample_efficiency as se

    ran = []
    monkeypatch.setattr(se, "run_one", lambda env, algo, mode: ran.append((env, algo)) or {
        "fresh": True})
    stored = {"envs": [
        {"env": "breakout-ball", "game": "breakout", "role": "learner", "budget": 75_000,
         "learners": {"ppo": {"fresh": False}, "rmax_crm": {"fresh": False}}},
        {"env": "sapientino-diff", "game": "sapientino", "role": "learner", "budget": 75_000,
         "learners": {"q_crm": {"fresh": False}}}]}
    out = se.run(False, False, ["breakout-ball"], stored, ["sarsa_lambda", "rmax_crm"])
    assert ran == [("breakout-ball", "sarsa_lambda"), ("breakout-ball", "rmax_crm")]
    rows = {e["env"]: e["learners"] for e in out["envs"]}
    assert list(rows["breakout-ball"]) == ["ppo", "sarsa_lambda", "rmax_crm"]
    assert [x["fresh"] for x in rows["breakout-ball"].values()] == [False, True, True]
    assert rows["sapientino-diff"] == {"q_crm": {"fresh": False}}
    ran.clear()
    out = se.run(False, False, ["breakout-ball"], stored)
    assert [a for _, a in ran] == list(se.LEARNERS)
    rows = {e["env"]: e["learners"] for e in out["envs"]}
    assert list(rows["breakout-ball"]) == list(se.LEARNERS)
    assert all(x["fresh"] for x in rows["breakout-ball"].values())


def test_sample_efficiency_markdown_of_a_run_without_ppo():
    """A ``--learners`` run without PPO still renders: the episodes per evaluation come from
    the learners it has."""
    from benchmarks import sample_efficiency as se

    x = {"steps": [1000], "success": [[1.0]], "median": [1.0], "steps_to_success": 1000,
         "steps_to_success_per_seed": [1000], "within_budget": True, "train_wall_s": 2.0,
         "episodes_per_eval": 16}
    result = {"envs": [{"env": "sapientino-omni", "game": "sapientino", "role": "expert",
                        "budget": 75_000, "learners": {"rmax_crm": x}}]}
    text = se.markdown(result)
    assert "16 episodes per seed and checkpoint" in text
    assert "| sapientino-omni | expert | 75,000 | rmax_crm | 1,000 |" in text


def test_sample_efficiency_goals_are_dated_and_judged_per_role():
    """Each role's goal: met only if every env of that role has a learner within budget, dated
    by the latest of its own rows (a merged file keeps older rows); every game missing leaves
    it open."""
    def env(name, game, role, hits, dates):
        return {"env": name, "game": game, "role": role, "budget": 75_000, "learners": {
            a: {"within_budget": a in hits, "measured": d} for a, d in dates.items()}}

    old, new = "2026-12-22 11:25 UTC", "2026-12-24 23:30 UTC"
    envs = [env(f"{g}-{r}", g, r, {"q_crm"}, {"ppo": old, "q_crm": old})
            for g in common.ORIGINAL_BUDGETS for r in ("expert", "learner")]
    envs.append(env("breakout-ball-fixed", "breakout", "learner", set(), {"q_crm": new}))
    by = {g["id"]: g for g in common.goals_for("sample_efficiency", {"envs": envs})}
    assert by["sample_efficiency_expert"]["met"] is True
    assert by["sample_efficiency_expert"]["measured"] == old
    assert by["sample_efficiency_learner"]["met"] is False
    assert by["sample_efficiency_learner"]["measured"] == new
    assert "breakout-ball-fixed (75k): none" in by["sample_efficiency_learner"]["figure"]
    part = {"envs": [e for e in envs if e["game"] != "minecraft" and e["role"] == "expert"]}
    by = {g["id"]: g for g in common.goals_for("sample_efficiency", part)}
    assert by["sample_efficiency_expert"]["met"] is None  # minecraft not measured
    assert by["sample_efficiency_learner"]["met"] is None  # no learner row at all


def test_ball_ceiling_search_matches_a_plain_bfs():
    """The batched search of benchmarks/ball_ceiling.py (padding, np.unique dedup, parent
    walk) against a plain one-state-at-a-time BFS with a dict of visited states, on the smoke
    geometry: the same solvable starts and the same shortest lengths, and every path replays
    accepting (a start whose path does not would make the search unsound)."""
    from collections import deque

    import jax
    import jax.numpy as jnp
    import numpy as np

    from benchmarks import ball_ceiling as bc
    from rbil_jax.automata.dfa import is_sink
    from rbil_jax.envs.base import make
    from rbil_jax.envs.breakout import left_to_right_task

    env, params = make("breakout-ball", **bc.SMOKE_GEOMETRY)
    dfa = left_to_right_task(env.cols).dfa()
    delta, acc, sink = np.asarray(dfa.transitions), np.asarray(dfa.accepting), is_sink(dfa)
    one = jax.jit(lambda s, a: env.step_env(jax.random.key(0), s, a, params))
    batched = bc.batched_step(env, params)
    _, s0 = env.reset_env(jax.random.key(0), params)

    def plain(start):
        def key(s, q):
            return (*(int(v) for v in (s.paddle, s.ball_x, s.ball_y, s.ball_dx, s.ball_dy)),
                    tuple(np.asarray(s.bricks).reshape(-1).tolist()), q)

        depth = {key(start, int(dfa.initial)): 0}
        todo = deque([(start, int(dfa.initial), 0)])
        while todo:
            s, q, d = todo.popleft()
            if d == int(params.max_steps_in_episode):
                continue
            for a in range(3):
                _, s2, _, term, _ = one(s, a)
                q2 = int(delta[q, int(np.asarray(s2.events) @ (1 << np.arange(env.cols)))])
                if acc[q2]:
                    return d + 1
                k = key(s2, q2)
                if bool(term) or sink[q2] or k in depth:
                    continue
                depth[k] = d + 1
                todo.append((s2, q2, d + 1))
        return None

    found = []
    for x, dx in bc.starts(env):
        start = s0.replace(ball_x=jnp.int32(x), ball_dx=jnp.int32(dx))
        path = bc.shortest_accepting_path(env, params, dfa, start, batched)
        assert (None if path is None else len(path)) == plain(start), (x, dx)
        if path is not None:
            assert bc.replay_accepts(env, params, dfa, start, path)
            found.append(len(path))
    assert found and len(found) < len(bc.starts(env))  # both kinds of start occur


def test_word_formats_a_trace_for_the_tables():
    """One format for traces in every benchmark table (pipeline counterexamples, the
    continuous learner's episodes)."""
    assert common.word([["red"], [], ["green", "blue"]]) == "red; ∅; green&blue"
    assert common.word([]) == "ε (the empty trace)"
    assert common.word(None) == "none (equivalent)"
    assert common.word(["red", "green"]) == "red; green"  # steps as plain names


def test_ball_seeds_merge_keeps_the_rows_not_rerun():
    from benchmarks import ball_seeds as bs

    labels = [label for label, _ in bs.CONFIGS.values()]
    old_label, new_label = labels[0], labels[-1]
    stored = [{"label": old_label, "median_sampled": 0.5}, {"label": "gone", "x": 1},
              {"label": new_label, "median_sampled": 0.1}]
    fresh = {new_label: {"label": new_label, "median_sampled": 0.9}}
    got = bs.merge_configs(fresh, stored, [0, 1])  # the middle configuration: neither
    assert [c["label"] for c in got] == [old_label, new_label]
    assert [c["median_sampled"] for c in got] == [0.5, 0.9]
    assert all(c["seeds_run"] == [0, 1] for c in got)
    # a row stored for other seeds is not kept
    other = [{"label": old_label, "median_sampled": 0.5, "seeds_run": [0]}]
    assert [c["label"] for c in bs.merge_configs(fresh, other, [0, 1])] == [new_label]


# --------------------------------------------------------------------------------------------
# no machine-specific paths; competitors located by option or environment variable only
# --------------------------------------------------------------------------------------------

ABSOLUTE = re.compile(r"/(?:work|home|root|Users)/")
TEXT_SUFFIXES = {".py", ".md", ".json", ".txt", ".toml", ".cfg", ".yaml", ".yml", ".sh"}


def test_no_absolute_paths_in_benchmarks_or_docs():
    """No file under benchmarks/ or docs/ (code, docstrings, stored results, RESULTS.md) names
    a machine's folder: competitors and results are located by options / variables."""
    files = [p for folder in ("benchmarks", "docs") for p in (ROOT / folder).rglob("*")
             if p.is_file() and p.suffix in TEXT_SUFFIXES and "__pycache__" not in p.parts]
    assert len(files) > 30  # the stored results and docs were found
    hits = [f"{p.relative_to(ROOT)}:{i}: {line.strip()}" for p in files
            for i, line in enumerate(p.read_text(errors="replace").splitlines(), 1)
            if ABSOLUTE.search(line)]
    assert not hits, hits


def test_absolute_path_pattern_catches_the_old_defaults():
    for bad in ('DEFAULT = "/work/bench/dfaid/bin/python"', "/home/me/venv", '"/root/x"',
                "/Users/me/bench"):
        assert ABSOLUTE.search(bad), bad
    for fine in ("$BENCH/purejaxrl", "benchmarks/results/x.json", "https://github.com/a/b",
                 "/tmp/traces.json"):
        assert not ABSOLUTE.search(fine), fine


def test_locate_reads_the_option_then_the_variable_and_has_no_default(tmp_path, monkeypatch,
                                                                      capsys):
    c = common.DFA_IDENTIFY
    monkeypatch.delenv(c.env_var, raising=False)
    assert common.locate(c) is None
    assert f"not measured (no location: give {c.option} or set ${c.env_var}" in (
        capsys.readouterr().err)
    monkeypatch.setenv(c.env_var, str(tmp_path / "absent"))
    assert common.locate(c) is None
    assert "does not exist" in capsys.readouterr().err
    there = tmp_path / "python"
    there.write_text("")
    monkeypatch.setenv(c.env_var, str(there))
    assert common.locate(c) == there
    other = tmp_path / "other"
    other.write_text("")
    assert common.locate(c, str(other)) == other  # the option wins over the variable
    assert common.locate(c, "") == there  # an empty option is no option


def test_find_purejaxrl_missing_is_none_not_an_error(tmp_path, monkeypatch):
    from benchmarks.ppo_throughput import PureJaxRLInstall, find_purejaxrl

    for var in UNSET:
        monkeypatch.delenv(var, raising=False)
    assert find_purejaxrl() is None  # nothing given
    assert find_purejaxrl(str(tmp_path / "nope"), sys.executable) is None  # not there
    assert find_purejaxrl(str(tmp_path), sys.executable) is None  # there, but no ppo.py
    (tmp_path / "ppo.py").write_text("")
    monkeypatch.setenv(common.PUREJAXRL.env_var, str(tmp_path))
    assert find_purejaxrl() is None  # the folder through the variable, but no python
    monkeypatch.setenv(common.PUREJAXRL_PYTHON.env_var, sys.executable)
    assert find_purejaxrl() == PureJaxRLInstall(tmp_path, Path(sys.executable))


def test_ppo_throughput_options_and_old_spelling():
    """``--purejaxrl-python`` and its older spelling ``--competitor-python`` give one value;
    without either the parsed value is None (no default path)."""
    import argparse

    p = argparse.ArgumentParser()
    common.add_competitor_option(p, common.PUREJAXRL)
    common.add_competitor_option(p, common.PUREJAXRL_PYTHON)
    assert vars(p.parse_args([])) == {"purejaxrl": None, "purejaxrl_python": None}
    a = p.parse_args(["--purejaxrl", "X", "--competitor-python", "Y"])
    assert (a.purejaxrl, a.purejaxrl_python) == ("X", "Y")


def test_recorded_command_hides_competitor_locations(monkeypatch):
    monkeypatch.setattr(sys, "argv", [str(ROOT / "benchmarks" / "ppo_throughput.py"), "--quick",
                                      "--purejaxrl", "/somewhere/purejaxrl",
                                      "--purejaxrl-python=/somewhere/python", "--repeats", "3"])
    assert common._command() == ("python -m benchmarks.ppo_throughput --quick --purejaxrl "
                                 "<path> --purejaxrl-python=<path> --repeats 3")


def test_describe_competitor_names_version_or_commit(tmp_path):
    """A competitor is recorded by name and version (pip) or commit (git clone), never by path;
    unknown ones give None."""
    numpy_like = common.Competitor("numpy", "--x", "X", "h", dist="numpy")
    import numpy as np

    got = common.describe_competitor(numpy_like, Path(sys.executable))
    assert got == {"name": "numpy", "version": np.__version__}
    absent = common.Competitor("nope", "--x", "X", "h", dist="no-such-dist-rbil")
    assert common.describe_competitor(absent, Path(sys.executable))["version"] is None
    assert common.describe_competitor(common.PUREJAXRL, tmp_path) == {
        "name": "PureJaxRL", "commit": None}  # not a git checkout
    head = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "HEAD"], capture_output=True,
                          text=True).stdout.strip()
    assert common.describe_competitor(common.PUREJAXRL, ROOT)["commit"] == head


def test_stored_ppo_throughput_names_purejaxrl_without_a_path():
    data = json.loads((REAL / "ppo_throughput.json").read_text())
    assert "path" not in data["purejaxrl"]
    assert data["purejaxrl"]["source"]["name"] == "PureJaxRL"


# --------------------------------------------------------------------------------------------
# goal thresholds: defined in benchmarks/common.py only
# --------------------------------------------------------------------------------------------

# env_throughput.py is another engineer's file for now: when the branches merge its GOAL_RATIO,
# GOAL_ENV and GOAL_REF become common.ENV_VS_GYMNAX_RATIO, ENV_GOAL_OURS and ENV_GOAL_REF
THRESHOLD_PENDING: dict[str, set[str]] = {}


def _threshold_names(src: str) -> set[str]:
    """Module-level names of ``src`` that look like a goal threshold (``A, B = ...`` too)."""
    return {n.id for node in ast.parse(src).body if isinstance(node, ast.Assign | ast.AnnAssign)
            for t in (node.targets if isinstance(node, ast.Assign) else [node.target])
            for n in ast.walk(t)
            if isinstance(n, ast.Name) and re.search("GOAL|LIMIT|THRESHOLD", n.id)}


def test_goal_thresholds_live_only_in_common():
    """No benchmark module but common.py defines a module-level goal or limit constant."""
    found = {}
    for path in sorted((ROOT / "benchmarks").glob("*.py")):
        if path.name == "common.py":
            continue
        names = _threshold_names(path.read_text()) - THRESHOLD_PENDING.get(path.name, set())
        if names:
            found[path.name] = sorted(names)
    assert not found, found


def test_threshold_names_sees_every_assignment_form():
    src = "A_GOAL, (B, C_LIMIT) = 1, (2, 3)\nX_LIMIT: float = 3\nY = 4\ndef f():\n    Z_GOAL = 1\n"
    assert _threshold_names(src) == {"A_GOAL", "C_LIMIT", "X_LIMIT"}
    assert "GOALS" in _threshold_names((ROOT / "benchmarks" / "common.py").read_text())


def test_goal_texts_follow_the_thresholds():
    """The goal texts are written from the threshold constants, and the derivers judge by them."""
    assert common.GOAL_TEXT["ppo_vs_purejaxrl"].startswith(
        f"our PPO >= {common.PPO_VS_PUREJAXRL:g}x PureJaxRL")
    assert common.GOAL_TEXT["presets_variant_b"] == (
        "PPO + true bolt, variant B (sapientino-diff, minecraft-diff >= 0.95; "
        "breakout-ball >= 0.9)")
    assert common.GOAL_TEXT["pipeline_breakout"] == "`rbil run breakout` <= 10 min"
    assert common.GOAL_TEXT["bolt_overhead"].endswith("<= 10%")
    envs = {"breakout-ball": {"steps_per_s_median": 2.0, "steps_per_s_min": 2.0,
                              "steps_per_s_max": 2.0},
            "gymnax Breakout-MinAtar": {"steps_per_s_median": 1.0, "steps_per_s_min": 1.0,
                                        "steps_per_s_max": 1.0}}
    at = common.ENV_VS_GYMNAX_RATIO
    assert common.goals_for("env_throughput", {"envs": envs, "ratio": at})[0]["met"] is True
    below = {"envs": envs, "ratio": at * 0.99}
    assert common.goals_for("env_throughput", below)[0]["met"] is False
    assert common.PRESET_SUCCESS["breakout-ball"] == 0.9
    assert set(common.PRESET_SUCCESS) == {e for g in common.PRESET_GOALS.values() for e in g}


def test_dfa_goals_from_speedups_and_from_older_files():
    sp = {"rpni_vs_aalpy": [1.5, 2.0], "rpni_vs_aalpy_end_to_end": [0.8, 3.0],
          "sat_vs_dfaid": [], "lstar_vs_aalpy": [1.1]}
    cases = [{"results": {"dfa-identify": {"status": "not installed"}}}]
    by = {g["id"]: g for g in common.goals_for("dfa_learning", {"speedups": sp, "cases": cases})}
    assert [by[g]["met"] for g in common.DFA_MIN_SPEEDUP] == [True, False, None, True]
    assert by["sat_vs_dfaid"]["figure"] == "not measured (dfa-identify not installed)"
    # a file from before the speedups key: goals by id, each with its speed-ups
    old = {"goals": [{"id": gid, "speedups": v} for gid, v in sp.items()], "cases": cases}
    assert common.goals_for("dfa_learning", old) == list(by.values())


def test_timing_summary_and_rates():
    t = common.timing_summary([3.0, 1.0, 2.0, 4.0])
    assert t == {"median": 2.5, "min": 1.0, "max": 4.0, "repeats": 4}
    assert common.rates(8, t) == {"steps_per_s_median": 3.2, "steps_per_s_min": 2.0,
                                  "steps_per_s_max": 8.0}
    with pytest.raises(ValueError, match="at least one"):
        common.timing_summary([])


def test_stored_results_are_strict_json():
    """Every stored result parses as strict JSON: no NaN or Infinity (null where undefined)."""
    def refuse(token):
        raise ValueError(f"non-strict JSON constant {token}")

    for path in sorted(REAL.glob("*.json")):
        json.loads(path.read_text(), parse_constant=refuse)


def test_third_party_markdown_renders_the_stored_runs():
    from benchmarks import third_party

    data = json.loads((REAL / "third_party.json").read_text())
    md = third_party.markdown(data)
    assert data["runs"]
    for r in data["runs"]:
        assert f"| {r['game']} / {r['task']} (seed {r['seed']}) |" in md
    assert "not measured" in third_party.markdown({**data, "throughput": None})
    one = dict(data["runs"][0], algorithm="rpni", dfa_options={"sinks": True})
    assert 'DFA learner rpni (options `{"sinks": true}`)' in third_party.markdown(
        {**data, "runs": [one]})
    assert "DFA learner rpni," in third_party.markdown(
        {**data, "runs": [dict(one, dfa_options={})]})


def test_third_party_seeds_merge_and_the_goal_asks_every_seed(monkeypatch):
    """``--seeds`` reruns only those seeds of the chosen game, keeping the stored rows of
    other seeds and games, sorted by game then seed; the goal is met only when every seed's
    learner reaches the success."""
    from benchmarks import third_party

    def fake(game, smoke, seed=0):
        return {"game": game, "seed": seed, "learner_success": 0.99 if seed else 0.5,
                "expert_success": 1.0, "new": True}

    monkeypatch.setattr(third_party, "run_game", fake)
    monkeypatch.setattr(third_party, "throughput", lambda smoke, rounds: None)
    stored = {"runs": [{"game": "doorkey", "seed": 0, "learner_success": 0.996,
                        "expert_success": 0.98},
                       {"game": "doorkey", "seed": 1, "learner_success": 0.1,
                        "expert_success": 0.98},
                       {"game": "minatar-breakout", "seed": 0, "learner_success": 0.0,
                        "expert_success": 0.99}], "throughput": {"kept": True}}
    got = third_party.run(False, False, ["doorkey"], stored, seeds=(1, 2))["runs"]
    assert [(r["game"], r["seed"], r.get("new", False)) for r in got] == [
        ("doorkey", 0, False), ("doorkey", 1, True), ("doorkey", 2, True),
        ("minatar-breakout", 0, False)]
    by = {g["id"]: g for g in common._goals_third_party({"runs": got})}
    assert by["third_party_doorkey"]["met"] is True
    assert by["third_party_doorkey"]["figure"].startswith("3 of 3 seeds (seed 0 0.996")
    low = [dict(got[0], learner_success=0.5)] + got[1:]
    assert {g["id"]: g for g in common._goals_third_party({"runs": low})}[
        "third_party_doorkey"]["met"] is False
    assert by["third_party_minatar-breakout"]["met"] is False
    assert "measured" not in by["third_party_doorkey"]  # no row dated: the file's date
    dated = [dict(row, measured=f"2026-12-0{i + 1} 00:00 UTC") for i, row in enumerate(got)]
    by = {g["id"]: g for g in common._goals_third_party({"runs": dated})}
    assert by["third_party_doorkey"]["measured"] == "2026-12-03 00:00 UTC"  # its latest row


def test_third_party_combine_takes_the_rows_of_parallel_runs(tmp_path):
    """``--combine`` puts the game rows of runs written into other folders over the stored
    result (later files winning on a (game, seed) pair) and keeps the stored throughput."""
    from benchmarks import third_party
    from rbil_jax.io import atomic_write_json as write_json

    def row(game, seed, success):
        return {"game": game, "seed": seed, "learner_success": success}

    stored = {"runs": [row("doorkey", 0, 0.99), row("minatar-breakout", 0, 0.0)],
              "throughput": {"kept": True}, "name": "third_party", "mode": "full",
              "machine": {"date": "2026-01-02 03:04 UTC"}, "goals": []}
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    write_json(a, {"name": "third_party", "runs": [row("minatar-breakout", 1, 0.5),
                                                   row("minatar-breakout", 0, 0.7)],
                   "throughput": {"kept": False}})
    write_json(b, {"name": "third_party", "runs": [row("minatar-breakout", 1, 0.96)],
                   "throughput": None})
    got = third_party.combine(stored, [a, b])
    assert got["throughput"] == {"kept": True, "measured": "2026-01-02 03:04 UTC"}
    assert not {"name", "machine", "mode", "goals"} & set(got)  # the writer gives them anew
    assert [(r["game"], r["seed"], r["learner_success"]) for r in got["runs"]] == [
        ("doorkey", 0, 0.99), ("minatar-breakout", 0, 0.7), ("minatar-breakout", 1, 0.96)]
    assert stored["runs"][1]["learner_success"] == 0.0  # the stored result is not changed


def test_a_combined_result_records_its_command_without_the_files_paths(tmp_path, monkeypatch):
    """``write_combined`` writes the result with a fresh machine block whose command keeps the
    options and hides every file argument (some machine's folders) as ``REDACTED``."""
    monkeypatch.setenv("RBIL_BENCH_RESULTS_DIR", str(tmp_path))
    monkeypatch.setattr(sys, "argv", ["third_party.py", "--combine", "/home/me/a/x.json",
                                      "/scratch/b/x.json"])
    path = common.write_combined("third_party", {"runs": [], "throughput": None}, "## t",
                                 smoke=False)
    data = json.loads(path.read_text())
    cmd = data["machine"]["command"]
    assert cmd.endswith(f"--combine {common.REDACTED} {common.REDACTED}"), cmd
    assert "/home/me" not in path.read_text() and "/scratch" not in path.read_text()
    assert common.without_writer_keys(data) == {"runs": [], "throughput": None}


def _noisy_row(game, seed, noise, learner, eq, stability=None, until_accept=True):
    conf = None if stability is None else {"stability": stability, "cv_accuracy": 0.9,
                                           "until_accept": until_accept}
    return {"game": game, "seed": seed, "noise": noise, "learner": learner, "status": "ok",
            "equivalent_until_accept": eq, "confidence": conf}


def test_noisy_learning_goals_judge_each_games_noise_tolerant_default():
    assert common.noisy_learner("sapientino") == "lstar (vote)"  # L*, closed oracle
    assert common.noisy_learner("minecraft") == "maxsat (MDL)"  # rpni
    assert common.noisy_learner("breakout") == "maxsat (MDL, sinks)"  # rpni with sinks
    games = ("sapientino", "minecraft", "breakout")
    rows = [_noisy_row(g, s, p, common.noisy_learner(g), True)
            for g in games for s in range(3) for p in (0.0, 0.05, 0.1)]
    # another learner's failures do not count against the game; its own do
    rows += [_noisy_row("sapientino", s, 0.1, "maxsat (MDL)", False) for s in range(3)]
    by = {g["id"]: g for g in common.goals_for("noisy_learning", {"rows": rows})}
    assert by["noisy_equivalent_10"]["met"] is True
    assert "sapientino (lstar (vote)) 3/3 seeds" in by["noisy_equivalent_10"]["figure"]
    assert "maxsat (MDL) 0/3 sets" in by["noisy_equivalent_10"]["figure"]
    # a DFA equivalent only on the feasible words is counted apart, and does not pass
    rows[-4] |= {"equivalent_until_accept": False, "equivalent_feasible_until_accept": True}
    by = {g["id"]: g for g in common.goals_for("noisy_learning", {"rows": rows})}
    assert rows[-4]["game"] == "breakout" and by["noisy_equivalent_10"]["met"] is False
    assert ("breakout (maxsat (MDL, sinks)) 2/3 seeds, 3/3 on the words its env can produce"
            in by["noisy_equivalent_10"]["figure"])


def test_noisy_learning_goals_need_every_seed():
    from benchmarks.noisy_learning import merge, stability_table

    games = ("sapientino", "minecraft", "breakout")
    rows = [_noisy_row(g, s, p, common.noisy_learner(g), True, 1.0)
            for g in games for s in range(3) for p in (0.0, 0.05, 0.1, 0.2)]
    rows.append(_noisy_row("breakout", 0, 0.2, "edsm_noisy", False, 0.4))
    r = {"rows": rows, "stability": stability_table(rows), "timing": None,
         "learner_success": []}
    by = {g["id"]: g for g in common.goals_for("noisy_learning", r)}
    assert by["noisy_equivalent_10"]["met"] is True and by["noisy_equivalent_20"]["met"] is True
    assert by["noisy_stability"]["met"] is True and "1.00" in by["noisy_stability"]["figure"]
    assert by["noisy_maxsat_time"]["met"] is None
    assert by["noisy_learner_success"]["met"] is None
    ls = [{"game": "sapientino", "seed": 0, "learner": "lstar (vote)", "learner_success": 0.99},
          {"game": "breakout", "seed": 0, "learner": "maxsat (MDL, sinks)",
           "learner_success": 0.5}]
    got = {g["id"]: g for g in common.goals_for("noisy_learning", r | {"learner_success": ls})}
    assert got["noisy_learner_success"]["met"] is False  # breakout below 0.9: final
    # another learner's row (no learner named: maxsat (MDL), without sinks) is not breakout's
    other = [*ls[:1], {"game": "breakout", "seed": 0, "learner_success": 0.95}]
    got = {g["id"]: g for g in common.goals_for("noisy_learning", r | {"learner_success": other})}
    assert "not measured: minecraft, breakout" in got["noisy_learner_success"]["figure"]
    got = {g["id"]: g for g in common.goals_for("noisy_learning", r | {"learner_success": ls[:1]})}
    assert got["noisy_learner_success"]["met"] is None and "not measured: minecraft" in got[
        "noisy_learner_success"]["figure"]
    # every seed counts: breakout's seed 1 below 0.9 fails the goal though seed 0 is above it
    def bo(seed, rate):
        return {"game": "breakout", "seed": seed, "learner": "maxsat (MDL, sinks)",
                "learner_success": rate}
    mc = {"game": "minecraft", "seed": 0, "learner": "maxsat (MDL)", "learner_success": 1.0}
    for runs, met in (([bo(1, 0.92), bo(0, 0.95)], True), ([bo(0, 0.95), bo(1, 0.85)], False)):
        got = {g["id"]: g for g in common.goals_for(
            "noisy_learning", r | {"learner_success": [*ls[:1], mc, *runs]})}
        assert got["noisy_learner_success"]["met"] is met
        rates = " / ".join(f"{x['learner_success']:.3f}"
                           for x in sorted(runs, key=lambda x: x["seed"]))
        assert (f"breakout {rates} (maxsat (MDL, sinks), seeds 0, 1)"
                in got["noisy_learner_success"]["figure"])
    # one failing seed at 10% fails the first goal; 20% still holds on the other two games
    rows[0 * 12 + 1 * 4 + 2]["equivalent_until_accept"] = False  # sapientino seed 1, 10%
    rows[3]["equivalent_until_accept"] = False  # sapientino seed 0, 20%
    by = {g["id"]: g for g in common.goals_for("noisy_learning", r)}
    assert by["noisy_equivalent_10"]["met"] is False
    assert by["noisy_equivalent_20"]["met"] is True
    assert "sapientino (lstar (vote)) 2/3 seeds" in by["noisy_equivalent_10"]["figure"]
    # fewer seeds than asked: no claim of success
    one = {"rows": [x for x in rows if x["seed"] == 0 and x["game"] != "sapientino"]}
    by = {g["id"]: g for g in common.goals_for("noisy_learning", one)}
    assert by["noisy_equivalent_10"]["met"] is None
    assert "not every game has 3 seeds" in by["noisy_equivalent_10"]["figure"]
    # ... but a failure that no further seed can mend is final
    fail = [x | {"equivalent_until_accept": False} if x["game"] == "breakout" else x
            for x in one["rows"]]
    by = {g["id"]: g for g in common.goals_for("noisy_learning", {"rows": fail})}
    assert by["noisy_equivalent_10"]["met"] is False
    assert by["noisy_equivalent_20"]["met"] is None  # sapientino and minecraft may still hold
    # merging replaces the rows of the (game, seed, noise, learner) run again, keeps the
    # others (another learner's row of the same set among them) and recomputes the stability
    new = {"rows": [_noisy_row("breakout", 0, 0.1, "edsm_noisy", True, 0.2),
                    _noisy_row("breakout", 0, 0.1, common.noisy_learner("breakout"), False,
                               0.3)],
           "trace_sets": [], "learner_success": [], "timing": None, "noise_levels": [0.1]}
    got = merge(new, r | {"trace_sets": [], "noise_levels": [0.0, 0.2]})
    assert len(got["rows"]) == len(rows) + 1  # breakout seed 0 at 10%: MDL's replaced
    mine = [x for x in got["rows"] if (x["game"], x["seed"], x["noise"]) == ("breakout", 0, 0.1)]
    assert sorted(x["learner"] for x in mine) == ["edsm_noisy", common.noisy_learner("breakout")]
    assert [x["equivalent_until_accept"] for x in mine if x["learner"] != "edsm_noisy"] == [False]
    assert len([x for x in got["rows"] if (x["game"], x["seed"], x["noise"])
                == ("breakout", 0, 0.2)]) == 2
    assert got["noise_levels"] == [0.0, 0.1, 0.2]
    assert sum(t["runs"] for t in got["stability"]) == len(got["rows"])
    # rows whose resampled DFAs were compared as whole DFAs stay out of the stability table
    whole = [_noisy_row("breakout", 0, 0.0, "edsm_noisy", True, 0.0, until_accept=False)]
    assert sum(t["runs"] for t in stability_table(got["rows"] + whole)) == len(got["rows"])


def test_noisy_learning_marks_dfas_equivalent_on_the_feasible_words():
    """A DFA equivalent only on the words the env can produce gets its mark and its count,
    and ``judge`` finds it so for a DFA that differs on a column emptied twice."""
    from benchmarks.noisy_learning import _cell, _feasible_lines, judge
    from rbil_jax.automata.dfa import DFA
    from rbil_jax.bolt import feasible_words
    from rbil_jax.envs.base import make
    from rbil_jax.envs.breakout import TASKS

    env, _ = make("breakout-bullets")
    true = TASKS["left_to_right"].dfa()
    # "c0, then c1, then c2, whatever else happens": differs from the task only on words
    # with a column emptied twice (or two columns on one step)
    loose = DFA.create([[0, 1, 0, 1, 0, 1, 0, 1], [1, 1, 2, 2, 1, 1, 2, 2],
                        [2, 2, 2, 2, 3, 3, 3, 3], [3] * 8], [False, False, False, True], 0,
                       true.fluents)
    f = feasible_words(env, true.fluents)
    j = judge(loose, true, {1, 2, 4}, f)
    assert j["equivalent_until_accept"] is False and j["equivalent_feasible_until_accept"]
    assert judge(loose, true, {1, 2, 4})["equivalent_feasible_until_accept"] is None
    row = _noisy_row("breakout", 0, 0.1, "rpni", False) | {"states": 4, **j}
    assert _cell(row) == "4 ✗ (✓ on feasible words)"
    lines = _feasible_lines([row, row | {"noise": 0.2, "equivalent_feasible_until_accept": False}])
    assert lines and "rpni 1/1 sets at <= 10%, 0/1 sets at 20%" in lines[0]
    same = row | {"equivalent_feasible_until_accept": False}  # no set where it differs
    assert _feasible_lines([same]) == []


def test_noisy_learning_tables_take_sets_that_only_some_learners_ran():
    from benchmarks.noisy_learning import _main_table

    rows = [_noisy_row("minecraft", 2, 0.0, "lstar (vote)", True) | {
        "states": 6, "n_traces": 10, "n_conflicting": 0},
        _noisy_row("sapientino", 0, 0.0, "maxsat (MDL)", False) | {
        "states": 5, "n_traces": 20, "n_conflicting": 0}]
    table = _main_table(rows)
    assert "| minecraft | 2 | 0% | 10 | 0 | 6 ✓ | — |" in table
    assert "| sapientino | 0 | 0% | 20 | 0 | — | 5 ✗ |" in table


def test_noisy_learning_merge_orders_rows_by_game_seed_noise_and_learner():
    """Merged runs come back in one order (games as run, exact learners first), whatever
    order the runs were combined in."""
    from benchmarks.noisy_learning import merge

    def result(rows):
        return {"rows": rows, "trace_sets": [], "learner_success": [], "timing": None,
                "noise_levels": sorted({r["noise"] for r in rows})}

    old = result([_noisy_row("breakout", 0, 0.0, "maxsat (MDL)", True),
                  _noisy_row("sapientino", 1, 0.1, "rpni", True),
                  _noisy_row("sapientino", 1, 0.1, "edsm_noisy", True)])
    new = result([_noisy_row("sapientino", 0, 0.2, "lstar (closed)", True),
                  _noisy_row("sapientino", 1, 0.1, "maxsat (MDL)", False)])
    got = [(r["game"], r["seed"], r["noise"], r["learner"]) for r in merge(new, old)["rows"]]
    assert got == [("sapientino", 0, 0.2, "lstar (closed)"), ("sapientino", 1, 0.1, "rpni"),
                   ("sapientino", 1, 0.1, "maxsat (MDL)"), ("sapientino", 1, 0.1, "edsm_noisy"),
                   ("breakout", 0, 0.0, "maxsat (MDL)")]


@pytest.mark.parametrize("oracle", ["closed", "open"])
def test_noisy_learning_labels_have_one_home(oracle):
    """Every learner the benchmark runs has a table column and is a valid ``--learners``
    label, the noise-tolerant ones are exactly ``NOISY_LABELS`` and the exact ones
    ``EXACT_LABELS`` with the game's L*; a label the command line does not know is refused."""
    from types import SimpleNamespace

    from benchmarks import noisy_learning as nl

    labels = [x[0] for x in nl.learners(SimpleNamespace(oracle=oracle), 0.1)]
    assert len(labels) == len(set(labels))
    assert set(labels) == {*common.NOISY_LABELS, *nl.EXACT_LABELS, f"lstar ({oracle})"}
    assert set(labels) <= nl.known_labels()
    assert all(nl._column(x) in nl.COLUMNS for x in labels)
    assert "lstar (nope)" not in nl.known_labels()


def test_noisy_cache_round_trips_the_episodes():
    """The cached symbols give back the episodes' fluents up to each length (False after)."""
    import numpy as np

    from benchmarks.noisy_cache import _symbols, episodes_of

    rng = np.random.default_rng(0)
    fluents = rng.random((6, 9, 3)) < 0.4
    lengths = np.array([0, 1, 9, 4, 5, 2], np.int32)
    for i, n in enumerate(lengths):
        fluents[i, n:] = False
    ep = episodes_of({"symbols": _symbols(fluents, lengths), "fluents": ["a", "b", "c"]})
    assert ep.lengths.tolist() == lengths.tolist()
    assert np.array_equal(ep.fluents, fluents[:, : lengths.max()])


def test_noisy_cache_collects_again_under_other_defaults(tmp_path, monkeypatch):
    """An entry is reused only when it was collected under the config the game's defaults give
    now (its digest) and the current version; otherwise it is collected and written again."""
    from benchmarks import noisy_cache
    from rbil_jax.io import atomic_write_json, read_json

    calls = []

    def fake(game, seed, quick):
        calls.append((game, seed))
        return {"version": noisy_cache.CACHE_VERSION, "game": game, "n": len(calls),
                "config": noisy_cache.config(game, seed, quick).digest()}

    monkeypatch.setattr(noisy_cache, "collect", fake)
    first = noisy_cache.collected("minecraft", 1, True, tmp_path)
    assert first["n"] == 1 and noisy_cache.collected("minecraft", 1, True, tmp_path) == first
    path = tmp_path / "minecraft_1_quick.json"
    for stale in ({**first, "config": "another"}, {k: v for k, v in first.items() if k != "config"},
                  {**first, "version": noisy_cache.CACHE_VERSION - 1}):
        atomic_write_json(path, stale)
        got = noisy_cache.collected("minecraft", 1, True, tmp_path)
        assert got["n"] == len(calls) and read_json(path) == got
    assert len(calls) == 4


def test_default_seeds_goal_needs_every_seed_at_the_goal():
    """``seeds_<game>``: met only when seeds 0-7 all reach the game's expert and learner goals;
    a game not run, fewer seeds or a quick run are not measured."""
    def row(seed, expert=1.0, learner=1.0):
        return {"seed": seed, "expert_success": expert, "learner_success": learner}

    def game(name, rows):
        ok = [r["expert_success"] >= common.SUCCESS_GOALS[name][0]
              and r["learner_success"] >= common.SUCCESS_GOALS[name][1] for r in rows]
        return {"game": name, "seeds": [r["seed"] for r in rows], "rows": rows,
                "seeds_met": sum(ok), "all_met": all(ok),
                "learner_min": min(r["learner_success"] for r in rows)}

    full = {"mode": "full", "games": [
        game("sapientino", [row(s) for s in range(8)]),
        game("minecraft", [row(s, learner=0.9 if s == 5 else 1.0) for s in range(8)]),
    ]}
    goals = {g["id"]: g for g in common.goals_for("default_seeds", full)}
    assert goals["seeds_sapientino"]["met"] is True
    assert goals["seeds_minecraft"]["met"] is False
    assert "7 of 8" in goals["seeds_minecraft"]["figure"]
    assert "below it: seed 5 (expert 1.000, learner 0.900)" in goals["seeds_minecraft"]["figure"]
    assert "below it" not in goals["seeds_sapientino"]["figure"]
    assert goals["seeds_breakout"]["met"] is None  # not run
    assert goals["seeds_sapientino-continuous"]["met"] is None
    assert "--learner continuous" in goals["seeds_sapientino-continuous"]["goal"]
    few = {"mode": "full", "games": [game("sapientino", [row(0), row(1)])]}
    assert common.goals_for("default_seeds", few)[0]["met"] is None
    quick = {**full, "mode": "quick"}
    assert all(g["met"] is None for g in common.goals_for("default_seeds", quick))


def test_default_seeds_variants_have_no_goal_and_goals_keep_their_dates():
    """A variant run (``VARIANT_RUNS``) is shown with its seeds' verdict but makes no goal; a
    merged game keeps its own date in the goals table."""
    from benchmarks import default_seeds

    def game(name, met, **kw):
        rows = [{"seed": s, "expert_success": 1.0, "learner_success": 0.95} for s in range(8)]
        return {"game": name, "seeds": list(range(8)), "rows": rows, "seeds_met": 8 - (not met),
                "all_met": met, "learner_min": 0.95, **kw}

    r = {"mode": "full", "games": [game("breakout", True, measured="2026-12-18 06:47 UTC"),
                                   game("breakout-plain", False, measured="2026-12-25 01:00 UTC")]}
    goals = {g["id"]: g for g in common.goals_for("default_seeds", r)}
    assert set(goals) == {f"seeds_{k}" for k in common.DEFAULT_RUNS}
    assert goals["seeds_breakout"]["met"] is True
    assert goals["seeds_breakout"]["measured"] == "2026-12-18 06:47 UTC"
    assert default_seeds._every(r["games"][1]) == "no (a variant: no goal)"
    assert default_seeds._every(r["games"][0]) == "met"
    assert set(common.VARIANT_RUNS) <= set(default_seeds.GAMES)
    assert not set(common.VARIANT_RUNS) & set(common.DEFAULT_RUNS)


def test_craft_goal_and_table_show_the_like_for_like_run():
    """The craft result's goal judges the preset's run; the full run's row at his learning
    rate is named in the goal's figure, the table and the first-reaching rows."""
    from benchmarks import craft_crm

    rows = [[s, 0.5, min(1.0, s / 6e5), 1.0] for s in range(10_000, 1_000_001, 10_000)]
    slow = [[s, 0.4, s / 1.2e6, 1.0] for s in range(10_000, 1_000_001, 10_000)]
    label = craft_crm.HIS_LR[0]
    result = {"maps": ["M1"], "seeds": 2, "env_steps_per_run": 1_000_000, "config": {"lr": 1.0},
              "ours": rows, "per_map": [{"map": "M1", "env_steps": 2_000_000,
                                         "optimal_reward_per_step": [0.1] * 10}],
              "wall_s": 10.0, "steps_per_s": 2e5, "his": {"status": "not measured"},
              "first_reaching": {str(x): craft_crm.first_reaching(rows, x)
                                 for x in craft_crm.LEVELS},
              "variants": {label: {"ours": slow, "first_reaching": {
                  str(x): craft_crm.first_reaching(slow, x) for x in craft_crm.LEVELS}}}}
    goal = {g["id"]: g for g in common._goals_craft(result)}["craft_crm_steps"]
    assert goal["met"] is True and goal["value"] == 600_000  # before his CRM's 940k
    assert "(lr 1)" in goal["figure"] and f"{label}: never" in goal["figure"]
    md = craft_crm.markdown(result)
    assert f"| env steps | ours: q_crm (lr 1) | {label} |" in md
    assert f"| {label} | 360,000 | not reached | not reached |" in md


def test_every_benchmark_prints_its_help():
    """``python -m benchmarks.NAME --help`` works for every module (argparse formats each
    option's help with ``%``: a bare ``%`` in one made ``--help`` crash)."""
    code = textwrap.dedent("""
        import contextlib, io, runpy, sys
        from benchmarks.__main__ import available
        bad = []
        for name in available():
            sys.argv = [name, "--help"]
            out = io.StringIO()
            try:
                with contextlib.redirect_stdout(out):
                    runpy.run_module(f"benchmarks.{name}", run_name="__main__")
            except SystemExit as e:
                if e.code != 0 or "usage:" not in out.getvalue():
                    bad.append(name)
            except Exception as e:
                bad.append(f"{name}: {e!r}")
            else:
                bad.append(f"{name}: no exit")
        print(bad)
        sys.exit(1 if bad else 0)
    """)
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]


def test_every_task_goal_needs_each_task_of_each_game_at_its_learner_goal():
    from rbil_jax.pipeline.games import get_game

    rows = [{"game": g, "task": t, "learner_success": 1.0}
            for g in common.SUCCESS_GOALS for t in get_game(g).tasks]
    assert common._goal_every_task(rows)["met"] is True
    low = [dict(r) for r in rows]
    next(r for r in low if r["game"] == "breakout")["learner_success"] = 0.89  # goal 0.9
    g = common._goal_every_task(low)
    assert g["met"] is False and "below the goal: breakout/left_to_right 0.890" in g["figure"]
    ok = [dict(r) for r in rows]
    next(r for r in ok if r["game"] == "breakout")["learner_success"] = 0.9
    next(r for r in ok if r["game"] == "sapientino")["learner_success"] = 0.95
    assert common._goal_every_task(ok)["met"] is True
    g = common._goal_every_task([r for r in rows if r["task"] != "get_gem"])
    assert g["met"] is None and "not measured: minecraft/get_gem" in g["figure"]


def test_presets_rerun_of_one_env_reruns_its_ablation_and_keeps_the_others(monkeypatch):
    from benchmarks import presets

    calls = []

    def fake(env_name, over, smoke):
        calls.append((env_name, tuple(sorted(over))))
        return {"env": env_name, "new": True, "success_sampled": 1.0, "wall_s": 1.0}

    monkeypatch.setattr(presets, "run_one", fake)
    old = {"presets": [{"env": e, "new": False} for e in presets.ENVS],
           "ablation": [{"env": e, "label": lab, "new": False}
                        for e in presets.ABLATED for lab in presets.ABLATION]}
    got = presets.run(False, False, ["sapientino-diff"], old)
    assert [c[0] for c in calls] == ["sapientino-diff"] * (1 + len(presets.ABLATION))
    assert [(r["env"], r["new"]) for r in got["presets"]] == [
        (e, e == "sapientino-diff") for e in presets.ENVS]
    assert [(r["env"], r["new"]) for r in got["ablation"]] == (
        [("sapientino-diff", True)] * 3 + [("minecraft-diff", False)] * 3)
    calls.clear()
    got = presets.run(False, False, ["breakout-ball"], old)  # no ablation of its own
    assert calls == [("breakout-ball", ())] and got["ablation"] == old["ablation"]


def test_noisy_learning_held_out_check_of_the_local_search():
    """The held-out section: one row per random target, its figures consistent, rendered, and
    kept by a merge that did not rerun it."""
    from benchmarks.noisy_learning import HELD_OUT_QUICK, held_out, markdown, merge

    h = held_out(HELD_OUT_QUICK)
    assert [x["target"] for x in h["rows"]] == list(range(HELD_OUT_QUICK["targets"]))
    for x in h["rows"]:
        assert 0 <= x["cost"] <= x["labels"] and x["states"] >= 1
        if x["equivalent"]:  # the same language overrules the same labels
            assert x["cost"] == x["target_cost"]
    base = {"rows": [], "trace_sets": [], "learner_success": [], "timing": None,
            "noise_levels": [], "stability": []}
    kept = merge(base | {"held_out": None}, base | {"held_out": h})
    assert kept["held_out"] == h
    assert "### The local search on random targets (held out)" in markdown(kept | {"goals": []})

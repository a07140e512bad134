"""Sweeps (rbil_jax.pipeline.sweep): the grid and its checks, resume (finished cells read, not
rerun; a killed sweep resumes), the table (medians and mins by hand), the command line's bad
input (exit code 2, nothing written), a real quick sweep of a toy game, and two local CPU
processes under jax.distributed giving one table with every cell.

Most tests replace ``imitate`` by a fake that writes what ``imitate`` writes (``config.json``
with the config's digest, then ``report.json``); the real pipeline runs in the quick sweep of
the toy ``line`` game (the learner stage alone, the true DFA as bolt) and in the slow
two-process test.
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from rbil_jax import cli
from rbil_jax.io import atomic_write_json
from rbil_jax.pipeline import sweep as sw
from rbil_jax.pipeline.games import get_game

ROOT = Path(__file__).resolve().parents[1]
TASKS = ["make_bridge", "get_gold"]  # two minecraft tasks


# --------------------------------------------------------------------------------------------
# the grid
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("text, want", [
    ("0-7", list(range(8))), ("3", [3]), ("0,3,5-6", [0, 3, 5, 6]), (" 2 - 4 , 9", [2, 3, 4, 9]),
    (5, [5]), (range(3), [0, 1, 2]), ([4, 1], [4, 1]),
])
def test_parse_seeds(text, want):
    assert sw.parse_seeds(text) == want


@pytest.mark.parametrize("bad, words", [
    ("7-0", "backwards"), ("a-b", "not a seed"), ("", "not a seed"), ("1-", "not a seed"),
    ("-1", "not a seed"), ("1,1", "twice"), ("0-2,2", "twice"), ([], "no seeds"),
    ([True], "ints"), ([-1], "in [0"), ("2147483648", "in [0"), (True, "ints"), ("1.5", "not"),
])
def test_parse_seeds_refuses(bad, words):
    with pytest.raises(ValueError, match=None) as e:
        sw.parse_seeds(bad)
    assert words in str(e.value)


def test_resolve_tasks():
    game = get_game("minecraft")
    assert sw.resolve_tasks("minecraft", None) == [game.default_task]
    assert sw.resolve_tasks("minecraft", "all") == list(game.tasks)
    assert sw.resolve_tasks("minecraft", "get_gold, make_bridge") == ["get_gold", "make_bridge"]
    assert sw.resolve_tasks("minecraft", TASKS) == TASKS
    for bad, words in (("nope", "valid"), ("", "no tasks"), ("get_gold,get_gold", "twice")):
        with pytest.raises(ValueError, match=words):
            sw.resolve_tasks("minecraft", bad)
    with pytest.raises(ValueError, match="unknown game 'nogame'; valid"):
        sw.resolve_tasks("nogame", None)


def test_plan_cells_and_config_checks():
    cells = sw.plan_cells("minecraft", TASKS, "0-1", {"quick": True, "n_episodes": 50})
    assert [c.name for c in cells] == ["make_bridge/seed0", "make_bridge/seed1",
                                      "get_gold/seed0", "get_gold/seed1"]
    assert all(c.config.quick and c.config.n_episodes == 50 for c in cells)
    assert cells[1].config.seed == 1 and cells[2].config.task == "get_gold"
    for config, words in (({"seed": 1}, "sweep's game, tasks and seeds"),
                          ({"nope": 1}, "unknown config field"),
                          ({"n_episodes": 0}, r"n_episodes must be in \[1, "),
                          ("quick", "must be a dict"), ({"algorithm": "nope"}, "valid")):
        with pytest.raises(ValueError, match=words):
            sw.plan_cells("minecraft", None, "0", config)


# --------------------------------------------------------------------------------------------
# a fake imitate: what imitate writes, with chosen figures
# --------------------------------------------------------------------------------------------

LEARNER = {("make_bridge", 0): 0.2, ("make_bridge", 1): 0.9, ("make_bridge", 2): 0.5,
           ("get_gold", 0): 0.1, ("get_gold", 1): 0.4, ("get_gold", 2): float("nan")}
EXPERT = {("make_bridge", 0): 1.0, ("make_bridge", 1): 0.8, ("make_bridge", 2): 0.95,
          ("get_gold", 0): 0.7, ("get_gold", 1): 0.6, ("get_gold", 2): 0.65}


class FakeImitate:
    """Records its calls; ``fail_at``: raise ``KeyboardInterrupt`` (a kill) in that call, after
    ``config.json`` is written, as a real run killed in its expert stage leaves it."""

    def __init__(self, fail_at: int | None = None):
        self.calls: list[tuple[str, int, bool, bool]] = []
        self.given: list[bool] = []  # whether a DFA was given (the true one, bolt="true")
        self.fail_at = fail_at

    def __call__(self, cfg, out_dir, resume, learned_dfa, progress, artifacts):
        out = Path(out_dir)
        partial = (out / "config.json").exists()
        self.calls.append((cfg.task, cfg.seed, resume, partial))
        self.given.append(learned_dfa is not None)
        atomic_write_json(out / "config.json", {"config": cfg.to_dict(), "digest": cfg.digest()})
        if self.fail_at is not None and len(self.calls) == self.fail_at:
            raise KeyboardInterrupt
        key = (cfg.task, cfg.seed)
        data = {
            "expert": None if learned_dfa is not None else {
                "success_rate": EXPERT[key], "env_steps": 1000 * (cfg.seed + 1),
                "stop_reason": "target"},
            "learner": {"success_rate": LEARNER[key], "success_rate_greedy": 0.5,
                        "success_rate_learned_dfa": 0.6, "env_steps": 500 + cfg.seed,
                        "stop_reason": "budget"},
            "dfa": {"source": "user" if learned_dfa is not None else "learned", "n_states": 4,
                    "equivalent_until_accept": cfg.seed != 1},
            "timings_s": {"expert": 1.0, "total": 2.0 + cfg.seed},
        }
        atomic_write_json(out / "report.json", data)
        return type("R", (), {"data": json.loads(json.dumps(data).replace("NaN", "null"))})()


@pytest.fixture
def fake(monkeypatch):
    f = FakeImitate()
    monkeypatch.setattr(sw, "imitate", f)
    return f


def strict_load(path: Path):
    def refuse(c):
        raise ValueError(f"non-strict JSON constant {c}")

    return json.loads(path.read_text(), parse_constant=refuse)


def without_times(data: dict) -> dict:
    """``sweep.json`` without its wall times (and process count)."""
    if isinstance(data, dict):
        return {k: without_times(v) for k, v in data.items()
                if not k.endswith("_s") and k != "processes"}
    if isinstance(data, list):
        return [without_times(v) for v in data]
    return data


# --------------------------------------------------------------------------------------------
# resume, the table
# --------------------------------------------------------------------------------------------


def test_finished_cells_are_not_rerun(fake, tmp_path):
    res = sw.sweep("minecraft", TASKS, "0-1", out_dir=tmp_path, config={"quick": True})
    assert len(fake.calls) == 4 and len(res.ran) == 4 and not res.skipped
    first = strict_load(tmp_path / "sweep.json")
    again = sw.sweep("minecraft", TASKS, "0-1", out_dir=tmp_path, config={"quick": True})
    assert len(fake.calls) == 4 and not again.ran and len(again.skipped) == 4
    (tmp_path / "get_gold" / "seed1" / "report.json").unlink()
    third = sw.sweep("minecraft", TASKS, "0-1", out_dir=tmp_path, config={"quick": True})
    assert len(fake.calls) == 5 and [c.name for c in third.ran] == ["get_gold/seed1"]
    assert fake.calls[-1] == ("get_gold", 1, True, True)  # resumed from its folder
    assert without_times(strict_load(tmp_path / "sweep.json")) == without_times(first)
    # another config over the same folder: refused before anything runs
    with pytest.raises(ValueError, match="another configuration"):
        sw.sweep("minecraft", TASKS, "0-1", out_dir=tmp_path, config={"quick": False})
    with pytest.raises(ValueError, match="already holds sweep cells"):
        sw.sweep("minecraft", TASKS, "0-1", out_dir=tmp_path, config={"quick": True},
                 resume=False)
    assert len(fake.calls) == 5


def test_a_killed_sweep_resumes(monkeypatch, tmp_path):
    killed = FakeImitate(fail_at=3)
    monkeypatch.setattr(sw, "imitate", killed)
    with pytest.raises(KeyboardInterrupt):
        sw.sweep("minecraft", TASKS, "0-1", out_dir=tmp_path / "a")
    assert not (tmp_path / "a" / "sweep.json").exists()
    resumed = FakeImitate()
    monkeypatch.setattr(sw, "imitate", resumed)
    res = sw.sweep("minecraft", TASKS, "0-1", out_dir=tmp_path / "a")
    # the killed cell resumes from its folder; the two finished ones are read
    assert resumed.calls == [("get_gold", 0, True, True), ("get_gold", 1, False, False)]
    assert [c.name for c in res.skipped] == ["make_bridge/seed0", "make_bridge/seed1"]
    whole = FakeImitate()
    monkeypatch.setattr(sw, "imitate", whole)
    sw.sweep("minecraft", TASKS, "0-1", out_dir=tmp_path / "b")
    assert without_times(strict_load(tmp_path / "a" / "sweep.json")) == without_times(
        strict_load(tmp_path / "b" / "sweep.json"))


def test_table_medians_and_mins_by_hand(fake, tmp_path):
    res = sw.sweep("minecraft", TASKS, "0-2", out_dir=tmp_path)
    data = strict_load(tmp_path / "sweep.json")  # strict: the NaN success is null
    assert data == res.data
    mb, gg = data["per_task"]["make_bridge"], data["per_task"]["get_gold"]
    assert mb["cells"] == 3 and gg["cells"] == 3
    assert mb["learner_success_median"] == 0.5 and mb["learner_success_min"] == 0.2
    assert mb["expert_success_median"] == 0.95 and mb["expert_success_min"] == 0.8
    # get_gold's seed 2 has no learner figure: the median of 0.1 and 0.4
    assert gg["learner_success_median"] == pytest.approx(0.25) and gg["learner_success_min"] == 0.1
    assert gg["expert_success_median"] == 0.65 and gg["expert_success_min"] == 0.6
    assert mb["expert_env_steps_median"] == 2000 and mb["learner_env_steps_median"] == 501
    assert mb["wall_s"] == 2.0 + 3.0 + 4.0
    rows = {(r["task"], r["seed"]): r for r in data["cells"]}
    assert [(r["task"], r["seed"]) for r in data["cells"]] == [
        (t, s) for t in TASKS for s in range(3)]
    assert rows["get_gold", 2]["learner_success"] is None
    assert rows["make_bridge", 1]["learner_success"] == 0.9
    assert rows["make_bridge", 1]["dfa_equivalent_until_accept"] is False
    md = (tmp_path / "sweep.md").read_text()
    assert "| make_bridge | 3 | 0.500 | 0.200 | 0.950 | 0.800 | 2,000 | 501 | 9 |" in md
    assert "| get_gold | 2 | - |" in md  # the undefined figure


def test_true_bolt_cells_have_no_expert(fake, tmp_path):
    data = sw.sweep("minecraft", None, "0-1", out_dir=tmp_path, bolt="true").data
    assert fake.given == [True, True]
    assert data["per_task"]["make_bridge"]["expert_success_median"] is None
    assert all(r["dfa_source"] == "user" for r in data["cells"])
    assert "user DFA" in (tmp_path / "sweep.md").read_text()


# --------------------------------------------------------------------------------------------
# the command line
# --------------------------------------------------------------------------------------------


def rbil(argv: list[str]) -> int:
    return cli.main(argv)


@pytest.mark.parametrize("args, words", [
    (["nogame"], "unknown game"),
    (["minecraft", "--tasks", "nope"], "unknown task 'nope'"),
    (["minecraft", "--seeds", "7-0"], "backwards"),
    (["minecraft", "--seeds", "a-b"], "not a seed"),
    (["minecraft", "--seeds", ""], "not a seed"),
    (["minecraft", "--config", "{"], "not valid JSON"),
    (["minecraft", "--config", "[1]"], "JSON object"),
    (["minecraft", "--config", '{"seed": 3}'], "sweep's game"),
    (["minecraft", "--config", '{"n_episodes": -1}'], "n_episodes must be in [1, "),
    (["minecraft", "--bolt", "nope"], ""),  # argparse's own refusal
    (["minecraft", "--batch-seeds", "0"], "batch_seeds must be an int >= 1"),
    (["minecraft", "--batch-seeds", "two"], "invalid int value"),
    (["minecraft", "--seeds", "0", "--coordinator", "localhost"], "together"),
    (["minecraft", "--coordinator", "localhost", "--num-processes", "1", "--process-id", "0"],
     "host:port"),
    (["minecraft", "--coordinator", "localhost:1234"], "needs --out"),
    (["minecraft", "--coordinator", "localhost:1", "--num-processes", "2", "--process-id", "2"],
     "process_id"),
])
def test_cli_bad_input_exits_2_and_writes_nothing(args, words, tmp_path, capsys, fake):
    out = tmp_path / "out"
    with_out = args if "--coordinator" in args and "needs --out" in words else [
        *args, "--out", str(out)]
    try:
        code = rbil(["sweep", *with_out])
    except SystemExit as e:  # argparse's refusal
        code = e.code
    assert code == 2
    assert words in capsys.readouterr().err
    assert not out.exists() and not fake.calls


def test_cli_another_config_exits_2_and_leaves_the_folder(fake, tmp_path, capsys):
    assert rbil(["sweep", "minecraft", "--seeds", "0", "--out", str(tmp_path), "--quick",
                 "--quiet"]) == 0
    before = {p: p.read_bytes() for p in tmp_path.rglob("*") if p.is_file()}
    assert rbil(["sweep", "minecraft", "--seeds", "0", "--out", str(tmp_path)]) == 2
    assert "another configuration" in capsys.readouterr().err
    assert {p: p.read_bytes() for p in tmp_path.rglob("*") if p.is_file()} == before
    assert rbil(["sweep", "minecraft", "--seeds", "0", "--out", str(tmp_path), "--quick",
                 "--fresh"]) == 2
    assert len(fake.calls) == 1


def test_cli_runs_a_sweep(fake, tmp_path, capsys):
    assert rbil(["sweep", "minecraft", "--tasks", ",".join(TASKS), "--seeds", "0,2",
                 "--out", str(tmp_path), "--episodes", "64", "--bolt", "true"]) == 0
    assert [c[:2] for c in fake.calls] == [(t, s) for t in TASKS for s in (0, 2)]
    data = strict_load(tmp_path / "sweep.json")
    assert data["seeds"] == [0, 2] and data["config"] == {"n_episodes": 64}
    assert "## Per task" in capsys.readouterr().out


# --------------------------------------------------------------------------------------------
# the real pipeline: a quick sweep of the toy line game (the learner stage alone)
# --------------------------------------------------------------------------------------------

LINE = {"quick": True, "algorithm": "rpni"}


def test_a_quick_two_cell_sweep_then_its_resume(line_game, tmp_path, monkeypatch):
    res = sw.sweep(line_game, None, "0-1", out_dir=tmp_path, config=LINE, bolt="true")
    assert [c.name for c in res.ran] == ["left_then_right/seed0", "left_then_right/seed1"]
    data = strict_load(tmp_path / "sweep.json")
    assert data == res.data and data["processes"] == 1
    for row, seed in zip(data["cells"], (0, 1), strict=True):
        report = strict_load(tmp_path / row["dir"] / "report.json")
        assert row["seed"] == seed and row["dfa_source"] == report["dfa"]["source"]
        assert row["learner_success"] == report["learner"]["success_rate"]
        assert 0.0 <= row["learner_success"] <= 1.0 and row["expert_success"] is None
    successes = [r["learner_success"] for r in data["cells"]]
    entry = data["per_task"]["left_then_right"]
    assert entry["learner_success_min"] == min(successes)
    assert entry["learner_success_median"] == pytest.approx(sum(successes) / 2)
    assert "| left_then_right | 2 |" in (tmp_path / "sweep.md").read_text()

    def refuse(*a, **k):
        raise AssertionError("a finished cell was rerun")

    monkeypatch.setattr(sw, "imitate", refuse)
    again = sw.sweep(line_game, None, "0-1", out_dir=tmp_path, config=LINE, bolt="true")
    assert not again.ran and len(again.skipped) == 2
    assert without_times(again.data) == without_times(data)


# --------------------------------------------------------------------------------------------
# two local CPU processes under jax.distributed
# --------------------------------------------------------------------------------------------

PROCESS = textwrap.dedent("""
    import json, sys
    args = json.loads(sys.argv[1])
    from rbil_jax.pipeline import sweep as sw
    if args["real"]:  # the runtime before the game's registration computes (sweep skips it)
        import jax
        jax.distributed.initialize(args["address"], 2, args["id"])
        from test_games import line_game
        from rbil_jax.pipeline import games
        games.register_game(line_game())
    else:
        import test_sweep
        sw.imitate = test_sweep.FakeImitate()
    if args.get("cli"):  # the command line's path: rbil sweep --coordinator ...
        from rbil_jax import cli
        rc = cli.main(["sweep", args["game"], "--tasks", ",".join(args["tasks"]),
                       "--seeds", args["seeds"], "--out", args["out"], "--quick", "-q",
                       "--coordinator", args["address"], "--num-processes", "2",
                       "--process-id", str(args["id"])])
        ran = [f"{t}/seed{s}" for t, s, *_ in sw.imitate.calls]
        print("RESULT " + json.dumps({"ran": ran, "rc": rc}))
        sys.exit(0)
    res = sw.sweep(args["game"], args["tasks"], args["seeds"], out_dir=args["out"],
                   config=args["config"], bolt=args["bolt"],
                   coordinator_address=args["address"], num_processes=2,
                   process_id=args["id"])
    print("RESULT " + json.dumps({"ran": [c.name for c in res.ran], "rows": len(res.rows)}))
""")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("localhost", 0))
        return s.getsockname()[1]


def two_processes(out: Path, timeout_s: float, **sweep_args) -> list[dict]:
    """Run a sweep in two local processes (one jax.distributed runtime, a localhost
    coordinator); each one's ``RESULT`` line."""
    env = {**os.environ, "JAX_PLATFORMS": "cpu",
           "PYTHONPATH": os.pathsep.join([str(ROOT), str(ROOT / "tests")])}
    address = f"localhost:{free_port()}"
    procs = [subprocess.Popen(
        [sys.executable, "-c", PROCESS, json.dumps({**sweep_args, "out": str(out),
                                                    "address": address, "id": i})],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for i in range(2)]
    try:
        outs = [p.communicate(timeout=timeout_s) for p in procs]
    finally:
        for p in procs:
            p.kill()
    for i, (_, err) in enumerate(outs):  # kept for a look after a failure
        (out.parent / f"process{i}.err").write_text(err)
    for i, (p, (_, err)) in enumerate(zip(procs, outs, strict=True)):
        assert p.returncode == 0, f"process {i}: {err[-3000:]}"
    return [json.loads(o.split("RESULT ", 1)[1]) for o, _ in outs]


def test_two_processes_split_the_cells_and_write_one_table(fake, tmp_path):
    got = two_processes(tmp_path / "two", 180, game="minecraft", tasks=TASKS, seeds="0-2",
                        config={"quick": True}, bolt="learned", real=False)
    names = [f"{t}/seed{s}" for t in TASKS for s in range(3)]
    assert [g["ran"] for g in got] == [names[0::2], names[1::2]]  # cell i on process i % 2
    assert all(g["rows"] == 6 for g in got)
    two = strict_load(tmp_path / "two" / "sweep.json")
    assert two["processes"] == 2 and len(two["process_wall_s"]) == 2
    one = sw.sweep("minecraft", TASKS, "0-2", out_dir=tmp_path / "one", config={"quick": True})
    assert without_times(two) == without_times(one.data)
    # the two processes' folder resumed by one: every cell read, none rerun
    fake.calls.clear()
    again = sw.sweep("minecraft", TASKS, "0-2", out_dir=tmp_path / "two", config={"quick": True})
    assert not fake.calls and len(again.skipped) == 6
    assert without_times(again.data) == without_times(one.data)


def test_two_cli_processes_write_the_one_process_table(fake, tmp_path):
    got = two_processes(tmp_path / "two", 180, game="minecraft", tasks=TASKS, seeds="0-1",
                        config=None, bolt=None, real=False, cli=True)
    names = [f"{t}/seed{s}" for t in TASKS for s in range(2)]
    assert [g["ran"] for g in got] == [names[0::2], names[1::2]] and [g["rc"] for g in got] == [
        0, 0]
    two = strict_load(tmp_path / "two" / "sweep.json")
    assert two["processes"] == 2
    assert rbil(["sweep", "minecraft", "--tasks", ",".join(TASKS), "--seeds", "0-1", "--out",
                 str(tmp_path / "one"), "--quick", "-q"]) == 0
    assert without_times(two) == without_times(strict_load(tmp_path / "one" / "sweep.json"))


@pytest.mark.slow
def test_two_processes_run_real_cells(tmp_path):
    got = two_processes(tmp_path / "two", 600, game="line", tasks=None, seeds="0-2",
                        config=LINE, bolt="true", real=True)
    assert [len(g["ran"]) for g in got] == [2, 1]
    two = strict_load(tmp_path / "two" / "sweep.json")
    assert [r["seed"] for r in two["cells"]] == [0, 1, 2] and two["processes"] == 2
    for row in two["cells"]:
        report = strict_load(tmp_path / "two" / row["dir"] / "report.json")
        assert row["learner_success"] == report["learner"]["success_rate"]
    again = two_processes(tmp_path / "two", 300, game="line", tasks=None, seeds="0-2",
                          config=LINE, bolt="true", real=True)
    assert [g["ran"] for g in again] == [[], []]  # resumed: every cell read, none rerun

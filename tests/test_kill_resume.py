"""Runs that survive being killed: ``rbil run sapientino --quick`` SIGKILLed at random moments
and resumed (the short version of ``benchmarks/kill_resume.py``), and the harness's own checks
of a run folder's files."""

from __future__ import annotations

import json
import random
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:  # benchmarks/ is not an installed package
    sys.path.insert(0, str(ROOT))

from benchmarks import kill_resume as kr  # noqa: E402


def test_killed_runs_resume_to_the_same_report(tmp_path):
    """Five kills in five different segments of one run folder, each followed by ``--resume``:
    after each kill every file is whole, and the last resume's report equals the uninterrupted
    run's (the compilation cache of conftest.py reaches the runs through the environment)."""
    r = kr.experiment(5, kill_seed=11, work=tmp_path, per_chain=5)
    assert r["problems"] == []
    assert r["kills"] >= 5, r["chains"]
    landed = {k["landed"] for c in r["chains"] for k in c["kills"]}
    assert len(landed - {None}) >= 3, r["chains"]
    assert any(k["resume"] for c in r["chains"] for k in c["kills"])  # resumed runs killed too


def test_plan_spreads_kills_over_every_segment_in_order():
    spans = {s: 1.0 + i for i, s in enumerate(kr.SEGMENTS)}
    chains = kr.plan(21, spans, random.Random(0))
    kills = [k for c in chains for k in c]
    assert len(chains) == 3 and len(kills) == 21
    assert {s: sum(k.segment == s for k in kills) for s in kr.SEGMENTS} == dict.fromkeys(
        kr.SEGMENTS, 3)
    rank = {s: i for i, s in enumerate(kr.SEGMENTS)}
    for c in chains:
        assert [rank[k.segment] for k in c] == sorted(rank[k.segment] for k in c)
    assert all(0 <= k.offset <= spans[k.segment] for k in kills)
    assert kr.plan(21, spans, random.Random(0)) == chains  # the same seed, the same moments


def test_durations_from_segment_starts():
    got = kr.durations({"startup": 0.0, "expert": 2.0, "learner": 5.0}, 6.0)
    assert got == {"startup": 2.0, "expert": 3.0, "learner": 1.0}


def _good_folder(out: Path) -> None:
    from flax import serialization

    out.mkdir()
    (out / "report.json").write_text(json.dumps({"a": [1, None]}))
    (out / "metrics.jsonl").write_text('{"x": 1}\n{"y": null}\n')
    (out / "learned_dfa.dot").write_text("digraph learned {\n}\n")
    (out / "curves.png").write_bytes(b"\x89PNG....IEND\xaeB`\x82")
    (out / "learner.gif").write_bytes(b"GIF89a...;")
    (out / "checkpoints").mkdir()
    state = {"runner": {"w": np.zeros(3)}, "metrics": {"m": np.zeros(4), "n": np.ones(4)}}
    (out / "checkpoints" / "expert.msgpack").write_bytes(serialization.msgpack_serialize(state))


def test_check_folder_accepts_whole_files_and_interrupted_writes(tmp_path):
    out = tmp_path / "run"
    _good_folder(out)
    assert kr.check_folder(out, finished=True) == []
    (out / ".report.json.abc123.tmp").write_text('{"a": ')
    assert kr.check_folder(out) == []  # a killed atomic write: the next run removes it
    assert kr.check_folder(out, finished=True) == [
        ".report.json.abc123.tmp: temporary file left by a finished run"]


@pytest.mark.parametrize("name, data, why", [
    ("report.json", b'{"a": [1, ', "JSONDecodeError"),
    ("report.json", b'{"a": NaN}', "non-strict JSON constant NaN"),
    ("expert.json", b"\x00\xff\xfe", "UnicodeDecodeError"),
    ("metrics.jsonl", b'{"x": 1}\n{"y": ', "a partial last line"),
    ("metrics.jsonl", b'{"x": 1}\n{"y": Infinity}\n', "line 2: non-strict"),
    ("curves.png", b"\x89PNG....", "truncated"),
    ("learner.gif", b"GIF89a..", "truncated"),
    ("learned_dfa.dot", b"digraph learned {\n", "truncated"),
    ("checkpoints/expert.msgpack", b"\x82\xa6runner", ""),
    ("notes.txt", b"hello", "unexpected file"),
])
def test_check_folder_finds_each_kind_of_damage(tmp_path, name, data, why):
    out = tmp_path / "run"
    _good_folder(out)
    (out / name).write_bytes(data)
    problems = kr.check_folder(out)
    assert len(problems) == 1 and problems[0].startswith(name) and why in problems[0], problems


def test_stable_report_and_differences():
    a = {"timings_s": {"x": 1.0}, "versions": {"jax": "1"}, "dfa": {"time_s": 2.0, "n": 3},
         "curve": [{"time_s": 1, "v": 1}]}
    b = {"timings_s": {"x": 9.0}, "dfa": {"time_s": 7.0, "n": 3}, "curve": [{"v": 1}]}
    assert kr.stable(a) == kr.stable(b) == {"dfa": {"n": 3}, "curve": [{"v": 1}]}
    assert kr.differences({"a": {"b": 1, "c": 2}}, {"a": {"b": 1, "c": 3, "d": 0}}) == [
        ".a.d: only in one", ".a.c: 2 != 3"]


def test_a_resumed_jsonl_log_cuts_the_partial_line_a_kill_left(tmp_path):
    from rbil_jax.pipeline.monitor import JsonlLogger

    path = tmp_path / "metrics.jsonl"
    path.write_text('{"kind": "figures"}\n{"kind": "metr')  # killed mid-line
    log = JsonlLogger(path)
    log.figures("dfa", {"n_states": 3})
    log.close()
    lines = path.read_text().splitlines()
    assert [json.loads(line)["kind"] for line in lines] == ["figures", "figures"]
    JsonlLogger(path).close()  # a whole file is left as it is
    assert path.read_text().splitlines() == lines

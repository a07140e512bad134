"""A full disk: every artifact write fails cleanly (``OSError`` naming the file, the old file
and the folder's other files intact, no temporary file left), and ``rbil run`` answers with one
clear line and exit code 2."""

from __future__ import annotations

import errno
import json
import sys
from pathlib import Path

import pytest

import rbil_jax.io as rio
from rbil_jax.cli import main

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from benchmarks.kill_resume import check_folder  # noqa: E402

RUN = ["run", "sapientino", "--quick", "--seed", "3", "--quiet", "--chunk-updates", "2"]


def _disk_full_for(monkeypatch, *names: str) -> list[str]:
    """Make every atomic write fail with ENOSPC once a file of ``names`` is written (the
    writes before succeed); returns the names of the files written, in order."""
    real, written, full = rio._write_synced, [], []

    def write(fd, data):
        if full:
            import os

            os.close(fd)
            raise OSError(errno.ENOSPC, "No space left on device")
        return real(fd, data)

    def mkstemp(*args, **kwargs):
        name = kwargs.get("prefix", "")[1:-1]
        if name in names:
            full.append(name)
        written.append(name)
        return real_mkstemp(*args, **kwargs)

    real_mkstemp = rio.tempfile.mkstemp
    monkeypatch.setattr(rio, "_write_synced", write)
    monkeypatch.setattr(rio.tempfile, "mkstemp", mkstemp)
    return written


def test_a_failed_write_keeps_the_old_file_and_names_the_path(tmp_path, monkeypatch):
    path = tmp_path / "a.json"
    rio.atomic_write_json(path, {"v": 1})
    _disk_full_for(monkeypatch, "a.json")
    with pytest.raises(OSError) as info:
        rio.atomic_write_json(path, {"v": 2})
    assert info.value.errno == errno.ENOSPC and info.value.filename == str(path)
    assert json.loads(path.read_text()) == {"v": 1}
    assert [p.name for p in tmp_path.iterdir()] == ["a.json"]  # no temporary file left


def test_rbil_run_on_a_full_disk_exits_2_and_keeps_the_earlier_files(tmp_path, monkeypatch,
                                                                      capsys):
    out = tmp_path / "run"
    written = _disk_full_for(monkeypatch, "expert.json")
    assert main([*RUN, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("rbil: error: cannot write the run to") and err.count("\n") == 1
    assert "No space left on device" in err and "expert.json" in err and "--resume" in err
    assert "traces.json" in written and written[-1] == "expert.json"
    assert not (out / "expert.json").exists()
    assert check_folder(out, finished=True) == []  # every file whole, no temporary file
    before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    assert {"config.json", "true_dfa.json", "traces.json", "expert.msgpack"} <= {
        p.name for p in before}
    # resumed on a disk that fills up again while the traces are rewritten: the old ones stay
    monkeypatch.undo()
    _disk_full_for(monkeypatch, "traces.json")
    assert main([*RUN, "--out", str(out), "--resume"]) == 2
    assert "traces.json" in capsys.readouterr().err
    after = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    assert after.keys() == before.keys()
    changed = [p.name for p in before if p.suffix != ".jsonl" and after[p] != before[p]]
    assert changed == [], changed


def test_rbil_run_into_a_folder_that_refuses_writes_exits_2(tmp_path, monkeypatch, capsys):
    out = tmp_path / "run"
    _disk_full_for(monkeypatch, "config.json")
    assert main([*RUN, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "config.json" in err and "No space left" in err and "--resume" not in err

"""Progress and logging: the plain display off a terminal, the progress bars on a captured
console, ``--quiet``, and the loggers (TensorBoard, wandb offline, CSV), read back from their
files, holding the figures the monitor sent them and, after a run, those of report.json."""

from __future__ import annotations

import csv
import io
import json
import math
import os
import struct
import time

import numpy as np
import pytest
from rich.console import Console

from rbil_jax.cli import main
from rbil_jax.pipeline import loggers as lg
from rbil_jax.pipeline.display import Bars, display_for, summary_table
from rbil_jax.pipeline.monitor import Lines, Monitor, Silent, report_figures

pytest.importorskip("tensorboardX", reason="the [log] extra is not installed")
pytest.importorskip("wandb", reason="the [log] extra is not installed")

# --------------------------------------------------------------------------------------------
# readers of what the loggers wrote, independent of the loggers' code
# --------------------------------------------------------------------------------------------


def tfrecords(data: bytes):
    """The payloads of a TFRecord file (length u64, crc u32, payload, crc u32)."""
    i = 0
    while i < len(data):
        (n,) = struct.unpack("<Q", data[i:i + 8])
        yield data[i + 12:i + 12 + n]
        i += 16 + n


def read_tensorboard(logdir):
    """``(scalars {tag: {step: value}}, texts {tag: text}, images {tag: (h, w)})`` of every
    event file under ``logdir``."""
    from tensorboardX.proto.event_pb2 import Event

    scalars, texts, images = {}, {}, {}
    for path in sorted(logdir.glob("events.out.tfevents.*")):
        for rec in tfrecords(path.read_bytes()):
            ev = Event.FromString(rec)
            for v in ev.summary.value:
                if v.HasField("simple_value"):
                    scalars.setdefault(v.tag, {})[ev.step] = v.simple_value
                elif v.HasField("image"):
                    images[v.tag] = (v.image.height, v.image.width)
                elif v.HasField("tensor") and v.tensor.string_val:
                    texts[v.tag.removesuffix("/text_summary")] = v.tensor.string_val[0].decode()
    return scalars, texts, images


def wandb_records(path):
    """The records of a wandb ``.wandb`` file: a 7-byte header, then a LevelDB-style log of
    32 KiB blocks, each record ``crc u32, length u16, type u8`` (1 full, 2 first, 3 middle,
    4 last) and its bytes."""
    from wandb.proto import wandb_internal_pb2 as pb

    data = path.read_bytes()
    assert data[:4] == b":W&B"
    pos, block, parts = 7, 32768, b""
    while pos + 7 <= len(data):
        if block - pos % block < 7:  # a block's tail too short for a header is padding
            pos += block - pos % block
            continue
        _, n, kind = struct.unpack("<IHB", data[pos:pos + 7])
        if kind == 0 or pos + 7 + n > len(data):  # the end, or a record still being written
            break
        chunk, pos = data[pos + 7:pos + 7 + n], pos + 7 + n
        parts = chunk if kind in (1, 2) else parts + chunk
        if kind in (1, 4):
            yield pb.Record.FromString(parts)


def read_wandb(folder, timeout=30.0):
    """``(history rows, summary {key: value})`` of the one offline run under ``folder``, once
    its file ends with the run's exit record (wandb's service may still be writing it after
    ``finish`` returned)."""
    (path,) = folder.glob("wandb/offline-run-*/run-*.wandb")
    t0 = time.monotonic()
    while True:
        records = list(wandb_records(path))
        if any(r.WhichOneof("record_type") == "exit" for r in records):
            break
        assert time.monotonic() - t0 < timeout, f"{path} has no exit record"
        time.sleep(0.1)
    rows, summary = [], {}
    for r in records:
        kind = r.WhichOneof("record_type")
        if kind == "history":
            rows.append({("/".join(i.nested_key) or i.key): json.loads(i.value_json)
                         for i in r.history.item})
        elif kind == "summary":
            for i in r.summary.update:
                summary["/".join(i.nested_key) or i.key] = json.loads(i.value_json)
    return rows, summary


def read_csv(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def same(got, want):
    """Equal, floats up to TensorBoard's float32 where ``got`` went through it."""
    if isinstance(want, bool) or not isinstance(want, int | float):
        return got == want
    return math.isclose(float(got), float(want), rel_tol=1e-6, abs_tol=1e-9)


# --------------------------------------------------------------------------------------------
# displays
# --------------------------------------------------------------------------------------------


def fake_run(monitor: Monitor, wait=lambda: None) -> None:
    """What the pipeline sends a monitor: stages, progress, notes, metrics, summary
    (``wait()`` while traces are collected)."""
    monitor.stage("task", "line: task 'x' -> true DFA 3 states")
    monitor.stage("expert", "stage 1/5: expert PPO", 4096)
    for k in (1, 2):
        rows = {"env_steps": np.array([1024.0, 2048.0]) + 2048 * (k - 1),
                "goal_success": np.array([np.nan, 0.25 * k]),
                "episode_return": np.array([0.5, 1.0 * k])}
        monitor.metrics("expert", rows)
        monitor.advance(2048 * k, success=0.25 * k, ret=1.0 * k, steps_per_s=512.0)
    monitor.note("expert success (true DFA): 0.906")
    monitor.stage("traces", "stage 2/5: traces")
    wait()
    monitor.display.summary([("game / task", "line / x"), ("learner success", "0.156")])
    monitor.close()


def test_plain_lines_when_stdout_is_not_a_terminal():
    out = io.StringIO()
    display = display_for(stream=out)
    assert isinstance(display, Lines)
    fake_run(Monitor(display))
    lines = out.getvalue().splitlines()
    assert lines[:3] == ["[rbil] line: task 'x' -> true DFA 3 states",
                         "[rbil] stage 1/5: expert PPO",
                         "  expert 2,048 env steps  success 0.250  ret 1.000  steps_per_s 512.000"]
    assert "[rbil]   expert success (true DFA): 0.906" in lines
    assert lines[-3:] == ["game / task      line / x", "learner success  0.156", "=" * 55]
    assert "\x1b[" not in out.getvalue()  # no escape codes off a terminal


def test_quiet_shows_nothing_and_a_terminal_gets_bars():
    assert isinstance(display_for(quiet=True), Silent)

    class Tty(io.StringIO):
        def isatty(self):
            return True

    assert isinstance(display_for(stream=Tty()), Bars)
    assert isinstance(display_for(quiet=True, stream=Tty()), Silent)


def test_bars_render_to_a_captured_console():
    console = Console(file=io.StringIO(), record=True, width=110, color_system="truecolor")
    now = [0.0]
    bars = Bars(console)
    bars.progress.get_time = lambda: now[0]
    fake_run(Monitor(bars), wait=lambda: now.__setitem__(0, 2.0))  # traces take 2 s
    text = console.export_text()
    assert "[rbil] stage 1/5: expert PPO" in text
    assert "  expert success (true DFA): 0.906" in text
    bars = [ln for ln in text.splitlines() if ln.startswith("✓ ")]
    assert len(bars) == 2  # expert and traces: the instant task stage leaves no bar
    assert "expert" in bars[0] and "4,096/4,096 steps" in bars[0]
    assert "success 0.500" in bars[0] and "512 steps/s" in bars[0]
    assert bars[1].split()[1] == "traces" and "steps" not in bars[1]
    assert text.index("✓ traces") < text.index("run summary")  # the table after the bars
    assert "│ learner success │ 0.156" in text
    assert "<svg" in console.export_svg()


def test_bars_show_the_eta_while_running():
    now = [0.0]
    console = Console(file=io.StringIO(), width=120)
    bars = Bars(console)
    bars.progress.get_time = lambda: now[0]
    bars.start("learner", "stage 4/5", 1000)
    for t in (1.0, 2.0, 3.0):  # 100 steps a second: 700 steps left at t = 3, 7 s
        now[0] = t
        bars.advance(int(100 * t), {"success": float("nan"), "steps_per_s": 100.0})
    console.print(bars.progress.make_tasks_table(bars.progress.tasks))
    bars.close()
    shown = console.file.getvalue()
    assert "300/1,000 steps" in shown and "success -" in shown and "ETA 0:00:07" in shown


def test_summary_table_holds_every_row():
    console = Console(file=io.StringIO(), width=80, record=True)
    console.print(summary_table([("a", "1"), ("b", "x y")]))
    text = console.export_text()
    assert "│ a │ 1   │" in text and "│ b │ x y │" in text


def test_steps_per_s_is_the_rate_over_each_chunk():
    clock = iter([10.0, 12.0, 13.0])
    got = []

    class Keep:
        def metrics(self, stage, step, values):
            got.append((stage, step, values["steps_per_s"]))

    m = Monitor(Silent(), [Keep()])
    m.clock = lambda: next(clock)
    m.stage("learner", "x")  # t = 10
    m.metrics("learner", {"env_steps": np.array([100.0, 200.0])})  # t = 12: 200 steps in 2 s
    m.metrics("learner", {"env_steps": np.array([300.0, 400.0])})  # t = 13: 200 steps in 1 s
    assert got == [("learner", 100, 100.0), ("learner", 200, 100.0),
                   ("learner", 300, 200.0), ("learner", 400, 200.0)]


# --------------------------------------------------------------------------------------------
# loggers
# --------------------------------------------------------------------------------------------


FIGURES = {"success_rate": 0.90625, "n_states": 4, "equivalent": False, "algorithm": "rpni",
           "counterexample": None, "mean_steps": float("nan")}


def test_loggers_write_what_they_receive(tmp_path, monkeypatch):
    """Each logger's files hold the metrics, figures and picture it was sent; wandb stays
    offline even where the environment asks for online, and leaves the environment as it
    was."""
    from rbil_jax.automata.logic import compile_ltlf
    from rbil_jax.pipeline.artifacts import dfa_png

    monkeypatch.setenv("WANDB_MODE", "online")
    png = dfa_png(compile_ltlf("F(a & F b)", ("a", "b")))
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    m = Monitor(Silent(), lg.make_loggers(["tensorboard,csv", "wandb"], tmp_path))
    fake_run_rows = [{"env_steps": np.array([512.0, 1024.0]), "goal_success": [np.nan, 0.5],
                      "entropy": [1.5, 1.25], "steps_per_s": [99.0, 99.0]}]
    m.stage("expert", "x", 1024)
    m.metrics("expert", fake_run_rows[0])
    m.figures("expert", FIGURES)
    m.image("learned_dfa", png)
    m.close()
    assert os.environ["WANDB_MODE"] == "online"
    want = {k: v for k, v in FIGURES.items() if v is not None and not
            (isinstance(v, float) and math.isnan(v))}

    scalars, texts, images = read_tensorboard(tmp_path / "tensorboard")
    assert scalars["expert/entropy"] == {512: 1.5, 1024: 1.25}
    assert scalars["expert/goal_success"] == {1024: 0.5}  # NaN: not written
    assert scalars["expert/steps_per_s"] == {512: 99.0, 1024: 99.0}
    for k, v in want.items():
        got = texts.get(f"figures/expert/{k}") if isinstance(v, str) else (
            scalars[f"figures/expert/{k}"][0])
        assert same(got, float(v) if isinstance(v, bool) else v), k
    assert "figures/expert/counterexample" not in scalars
    assert images["images/learned_dfa"][0] > 50

    rows, summary = read_wandb(tmp_path)
    history = [r for r in rows if "expert/env_steps" in r]
    assert [r["expert/env_steps"] for r in history] == [512, 1024]
    assert [r.get("expert/goal_success") for r in history] == [None, 0.5]
    assert [r["expert/entropy"] for r in history] == [1.5, 1.25]
    assert {k.removeprefix("figures/expert/"): v for k, v in summary.items()
            if k.startswith("figures/")} == want
    assert any(r.get("images/learned_dfa/format") == "png" for r in rows)

    table = read_csv(tmp_path / "csv" / "expert.csv")
    assert [r["step"] for r in table] == ["512", "1024"]
    assert [r["goal_success"] for r in table] == ["", "0.5"]
    assert [float(r["entropy"]) for r in table] == [1.5, 1.25]
    figs = {r["key"]: json.loads(r["value"]) for r in read_csv(tmp_path / "csv" / "figures.csv")}
    assert figs == {**want, "counterexample": None, "mean_steps": None}
    assert (tmp_path / "csv" / "learned_dfa.png").read_bytes() == png


def test_a_resumed_csv_log_appends_under_the_same_columns(tmp_path):
    first = lg.CsvLogger(tmp_path)
    first.metrics("learner", 512, {"goal_success": 0.5, "entropy": 1.0})
    first.close()
    again = lg.CsvLogger(tmp_path)  # a resumed run: another order, one key more
    again.metrics("learner", 1024, {"entropy": 0.75, "goal_success": float("nan"), "new": 2.0})
    again.close()
    rows = read_csv(tmp_path / "learner.csv")
    assert rows == [{"step": "512", "goal_success": "0.5", "entropy": "1.0"},
                    {"step": "1024", "goal_success": "", "entropy": "0.75"}]


def test_the_dfa_picture_draws_every_edge_of_the_dot_text():
    """The matplotlib drawing (used where Graphviz is missing): a circle per state, two per
    accepting one, and one label per edge that :meth:`DFA.to_dot` draws."""
    from matplotlib.patches import Circle

    from rbil_jax.automata.logic import compile_ltlf
    from rbil_jax.pipeline.artifacts import dfa_figure

    dfa = compile_ltlf("F(a & X F b) & G !c", ("a", "b", "c"))
    fig = dfa_figure(dfa)
    ax = fig.axes[0]
    dot = dfa.to_dot()
    edges = [ln for ln in dot.splitlines() if "->" in ln and "__start" not in ln]
    labels = [t.get_text() for t in ax.texts if not t.get_text().isdigit()]
    circles = [p for p in ax.patches if isinstance(p, Circle)]
    assert len(circles) == dfa.n_states + int(np.sum(dfa.accepting))
    assert sorted(labels) == sorted(json.loads(ln.split("label=", 1)[1].rstrip("];"))
                                    for ln in edges)


def test_unknown_logger_names_the_choices(tmp_path, capsys, monkeypatch):
    with pytest.raises(ValueError, match="unknown logger 'mlflow'; choose from tensorboard, "
                                         "wandb, csv"):
        lg.make_loggers(["csv,mlflow"], tmp_path)
    monkeypatch.chdir(tmp_path)
    assert main(["run", "sapientino", "--log", "tb", "--out", "o"]) == 2
    assert "unknown logger 'tb'" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_a_missing_package_names_the_extra(tmp_path, monkeypatch):
    real = lg.importlib.util.find_spec
    monkeypatch.setattr(lg.importlib.util, "find_spec",
                        lambda name: None if name == "wandb" else real(name))
    with pytest.raises(ValueError, match=r"'wandb' needs wandb: pip install -e \"\.\[log\]\""):
        lg.make_loggers(["wandb"], tmp_path)


def test_cli_quiet_and_log_reach_imitate(tmp_path, capsys, monkeypatch):
    """``rbil run --quiet --log ...``: a silent display, the loggers asked for in the run
    folder, nothing printed but the last line; without ``--quiet`` off a terminal, lines."""
    import rbil_jax.pipeline as pipeline

    seen = {}

    def fake_imitate(cfg, out_dir, progress, loggers, **kw):
        seen.update(progress=progress, loggers=loggers, out=out_dir)
        fake_run(Monitor.of(progress, loggers))

    monkeypatch.setattr(pipeline, "imitate", fake_imitate)
    out = tmp_path / "run"
    assert main(["run", "sapientino", "--quick", "--out", str(out), "--quiet", "--log",
                 "csv,tensorboard", "--log", "csv"]) == 0
    assert capsys.readouterr().out == f"wrote {out}/report.json\n"
    assert isinstance(seen["progress"], Silent)
    assert [type(x) for x in seen["loggers"]] == [lg.CsvLogger, lg.TensorBoardLogger]
    assert (out / "csv" / "expert.csv").exists() and any((out / "tensorboard").iterdir())
    assert main(["run", "sapientino", "--quick", "--out", str(tmp_path / "b")]) == 0
    shown = capsys.readouterr().out
    assert isinstance(seen["progress"], Lines) and seen["loggers"] == []
    assert shown.startswith("[rbil] line: task") and shown.endswith("report.json\n")


def check_report_figures(out):
    """Each logger's "report" figures in the run folder ``out`` are report.json's
    (:func:`report_figures`; TensorBoard's as float32, undefined ones left out but by CSV),
    and the learner's per-update metrics are its curve's."""
    report = json.loads((out / "report.json").read_text())
    want = report_figures(report)
    assert want["learner.success_rate"] is not None and len(want) > 30
    defined = {k: v for k, v in want.items() if v is not None}

    scalars, texts, _ = read_tensorboard(out / "tensorboard")
    tb = {k.removeprefix("figures/report/"): v[0] for k, v in scalars.items()
          if k.startswith("figures/report/")}
    tb.update({k.removeprefix("figures/report/"): v for k, v in texts.items()
               if k.startswith("figures/report/")})
    assert tb.keys() == defined.keys()
    for k, v in defined.items():
        assert same(tb[k], float(v) if isinstance(v, bool) else v), k
    curve = report["learner"]["curve"]
    assert scalars["learner/episode_return"] == pytest.approx(
        {s: r for s, r in zip(curve["env_steps"], curve["episode_return"], strict=True)
         if r is not None})
    assert {"learner/goal_success", "learner/entropy", "learner/actor_loss",
            "learner/value_loss", "learner/failure", "learner/steps_per_s"} <= scalars.keys()

    _, summary = read_wandb(out)
    wb = {k.removeprefix("figures/report/"): v for k, v in summary.items()
          if k.startswith("figures/report/")}
    assert wb == defined

    figs = [r for r in read_csv(out / "csv" / "figures.csv") if r["stage"] == "report"]
    assert {r["key"]: json.loads(r["value"]) for r in figs} == want
    learner = read_csv(out / "csv" / "learner.csv")
    assert [int(r["step"]) for r in learner] == curve["env_steps"]
    assert [None if r["goal_success"] == "" else float(r["goal_success"])
            for r in learner] == curve["goal_success"]
    return report


def test_every_logger_gets_the_figures_of_report_json(tmp_path):
    """A quick run (the learner trained with the true DFA as bolt, to keep it short) with
    every logger."""
    from rbil_jax.pipeline import imitate
    from rbil_jax.pipeline.run import resolve_config
    from rbil_jax.pipeline.stages import true_task

    cfg = resolve_config("sapientino", {"quick": True})
    _, true_dfa = true_task(cfg)
    out = tmp_path / "run"
    report = imitate(cfg, out_dir=out, learned_dfa=true_dfa, artifacts=False,
                     loggers=lg.make_loggers(lg.LOGGERS, out))
    check_report_figures(out)

    # the run's summary: the same plain text as artifacts.summary, or the same rows as a table
    from rbil_jax.pipeline.artifacts import summary, summary_rows

    lines = []
    Monitor(Lines(lines.append)).summary(report)
    assert lines == ["\n" + summary(report)]
    console = Console(file=io.StringIO(), record=True, width=200)
    Monitor(Bars(console)).summary(report)
    text = console.export_text()
    for k, v in summary_rows(report):
        assert f"│ {k}" in text and v in text, k


@pytest.mark.slow
def test_a_logged_cli_run_end_to_end(tmp_path, capsys):
    """``rbil run sapientino --quick --quiet --log tensorboard,wandb --log csv``: every stage,
    nothing printed but the last line, every logger holding report.json's figures and the
    expert's per-update metrics."""
    out = tmp_path / "run"
    assert main(["run", "sapientino", "--quick", "--out", str(out), "--log",
                 "tensorboard,wandb", "--log", "csv", "--quiet"]) == 0
    assert capsys.readouterr().out == f"wrote {out}/report.json\n"
    report = check_report_figures(out)
    expert = read_csv(out / "csv" / "expert.csv")
    assert [int(r["step"]) for r in expert] == report["expert"]["curve"]["env_steps"]
    figs = {(r["stage"], r["key"]): json.loads(r["value"])
            for r in read_csv(out / "csv" / "figures.csv")}
    assert figs["expert", "success_rate"] == report["expert"]["success_rate"]
    assert figs["traces", "n_positive"] == report["traces"]["n_positive"]
    assert figs["dfa", "n_states"] == report["dfa"]["n_states"]

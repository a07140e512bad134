"""Where a run reports while it runs: a display (progress lines, or bars) and loggers.

:class:`Monitor` is what the pipeline talks to. Its display shows the stages and their
progress (:class:`Lines` prints plain lines, :class:`Silent` nothing; a progress-bar display
has the same three methods); its loggers receive every update's training metrics, each
stage's figures and the finished report (:class:`JsonlLogger` writes them to the run folder).
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from rbil_jax.io import strict


class Display(Protocol):
    """Shows progress: a stage starts, advances (env steps done of ``total``), lines.

    A display may also have ``summary(rows)``, the run's summary as ``(name, value)`` rows
    (:func:`~rbil_jax.pipeline.artifacts.summary_rows`); one without it gets the summary as a
    note of plain text."""

    def start(self, stage: str, text: str, total: int | None) -> None: ...

    def advance(self, done: int, figures: dict[str, float]) -> None: ...

    def note(self, text: str) -> None: ...

    def close(self) -> None: ...


class Logger(Protocol):
    """Receives figures: per update (``metrics``), per stage (``figures``), the report."""

    def metrics(self, stage: str, step: int, values: dict[str, float]) -> None: ...

    def figures(self, stage: str, values: dict[str, Any]) -> None: ...

    def image(self, name: str, png: bytes) -> None: ...

    def close(self) -> None: ...


class Silent:
    """A display that shows nothing."""

    def start(self, stage: str, text: str, total: int | None) -> None:
        pass

    def advance(self, done: int, figures: dict[str, float]) -> None:
        pass

    def note(self, text: str) -> None:
        pass

    def summary(self, rows: Sequence[tuple[str, str]]) -> None:
        pass

    def close(self) -> None:
        pass


class Lines:
    """A display of plain lines through ``say`` (e.g. ``print``): one per stage, one per
    progress report, and the notes."""

    def __init__(self, say: Callable[[str], None] = print):
        self.say = say
        self.stage = ""

    def start(self, stage: str, text: str, total: int | None) -> None:
        self.stage = stage
        self.say(f"[rbil] {text}")

    def advance(self, done: int, figures: dict[str, float]) -> None:
        shown = "  ".join(f"{k} {_fmt(v)}" for k, v in figures.items())
        self.say(f"  {self.stage} {done:,} env steps  {shown}")

    def note(self, text: str) -> None:
        self.say(f"[rbil]   {text}" if not text.startswith("\n") else text)

    def summary(self, rows: Sequence[tuple[str, str]]) -> None:
        self.say("\n" + summary_text(rows))

    def close(self) -> None:
        pass


def summary_text(rows: Sequence[tuple[str, str]]) -> str:
    """The summary rows as plain text, framed by ``=`` lines."""
    width = max((len(k) for k, _ in rows), default=0)
    lines = ["", "=" * (width + 40)]
    lines += [f"{k.ljust(width)}  {v}" for k, v in rows]
    lines.append("=" * (width + 40))
    return "\n".join(lines)


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.3f}" if np.isfinite(v) else "-"
    return str(v)


class JsonlLogger:
    """Writes every figure as one JSON line (strict JSON) to ``path``, appending: lines of
    ``{"kind": "metrics" | "figures" | "image", "stage", "step", "values"}``. Each line is
    flushed as written, so a killed run loses at most the line being written."""

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._fh = open(self.path, "a")  # noqa: SIM115 - kept open for the run, closed by close

    def _write(self, record: dict) -> None:
        self._fh.write(json.dumps(strict(record), allow_nan=False) + "\n")
        self._fh.flush()

    def metrics(self, stage: str, step: int, values: dict[str, float]) -> None:
        self._write({"kind": "metrics", "stage": stage, "step": int(step), "values": values})

    def figures(self, stage: str, values: dict[str, Any]) -> None:
        self._write({"kind": "figures", "stage": stage, "values": values})

    def image(self, name: str, png: bytes) -> None:
        self._write({"kind": "image", "stage": name, "values": {"bytes": len(png)}})

    def close(self) -> None:
        self._fh.close()


class Monitor:
    """The pipeline's one channel outwards: a :class:`Display` and :class:`Logger` s.

    Args:
      display: shows progress (default :class:`Silent`).
      loggers: receive the figures (see :class:`Logger`).
    """

    clock = staticmethod(time.perf_counter)  # the wall clock of ``steps_per_s``

    def __init__(self, display: Display | None = None, loggers: Sequence[Logger] = ()):
        self.display = display or Silent()
        self.loggers = list(loggers)
        self._since = self.clock()  # when the current stage started
        self._marks: dict[str, tuple[float, int]] = {}  # stage -> (time, env steps) so far

    @classmethod
    def of(cls, progress: Any, loggers: Sequence[Logger] = ()) -> Monitor:
        """A monitor from :func:`~rbil_jax.pipeline.run.imitate`'s ``progress``: a
        :class:`Monitor` (with ``loggers`` added), a :class:`Display`, a function of lines
        (e.g. ``print``: :class:`Lines`), or ``None`` (:class:`Silent`)."""
        if isinstance(progress, Monitor):
            progress.loggers.extend(loggers)
            return progress
        if progress is None:
            return cls(Silent(), loggers)
        if hasattr(progress, "start") and hasattr(progress, "advance"):
            return cls(progress, loggers)
        return cls(Lines(progress), loggers)

    def stage(self, stage: str, text: str, total: int | None = None) -> None:
        """A stage starts; ``total``: the env steps it will take at most (for a bar)."""
        self._since = self.clock()
        self._marks.pop(stage, None)
        self.display.start(stage, text, total)

    def advance(self, done: int, **figures: float) -> None:
        self.display.advance(done, figures)

    def note(self, text: str) -> None:
        self.display.note(text)

    def metrics(self, stage: str, rows: dict[str, np.ndarray]) -> None:
        """Per-update training metrics of ``stage`` (arrays, one row per update; the step of a
        row is its ``env_steps``) to every logger, each row with ``steps_per_s`` added where
        absent: the wall-clock env steps per second over the rows of this call (a chunk of
        updates; the first chunk of a stage includes its compilation)."""
        if not self.loggers or not rows:
            return
        steps = np.asarray(rows["env_steps"])
        rate = self._rate(stage, steps)
        for i, step in enumerate(steps):
            values = {k: float(np.asarray(v)[i]) for k, v in rows.items()}
            values.setdefault("steps_per_s", rate)
            for lg in self.loggers:
                lg.metrics(stage, int(step), values)

    def _rate(self, stage: str, steps: np.ndarray) -> float:
        """Env steps per second since the stage's previous rows (or its start)."""
        now = self.clock()
        if stage in self._marks:
            t0, s0 = self._marks[stage]
        else:  # the steps before these rows: one update's worth before the first
            delta = steps[1] - steps[0] if len(steps) > 1 else steps[0]
            t0, s0 = self._since, max(0, int(steps[0] - delta))
        self._marks[stage] = (now, int(steps[-1]))
        return float((int(steps[-1]) - s0) / max(now - t0, 1e-9))

    def figures(self, stage: str, values: dict[str, Any]) -> None:
        for lg in self.loggers:
            lg.figures(stage, values)

    def image(self, name: str, png: bytes) -> None:
        """A picture (PNG bytes, e.g. :func:`~rbil_jax.pipeline.artifacts.dfa_png`) to every
        logger."""
        for lg in self.loggers:
            lg.image(name, png)

    def summary(self, report: Any) -> None:
        """The run's summary (:func:`~rbil_jax.pipeline.artifacts.summary_rows` of ``report``)
        to the display: its ``summary`` where it has one, else a note of plain text."""
        from rbil_jax.pipeline.artifacts import summary_rows

        rows = summary_rows(report)
        show = getattr(self.display, "summary", None)
        if show is not None:
            show(rows)
        else:
            self.display.note("\n" + summary_text(rows))

    def close(self) -> None:
        self.display.close()
        for lg in self.loggers:
            lg.close()


def report_figures(data: dict) -> dict[str, Any]:
    """The scalar figures of a report, by dotted key (``"learner.success_rate"``): what every
    logger receives as the ``"report"`` stage; curves and configs are left out."""
    out: dict[str, Any] = {}

    def walk(node: Any, prefix: str) -> None:
        if isinstance(node, dict):
            for k, v in node.items():
                if k not in ("curve", "config", "ppo", "brax_ppo", "versions", "report", "info"):
                    walk(v, f"{prefix}{k}.")
        elif isinstance(node, bool | int | float | str) or node is None:
            out[prefix[:-1]] = node

    walk(data, "")
    return out

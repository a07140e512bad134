"""Where a run reports while it runs: a display (progress lines, or bars) and loggers.

:class:`Monitor` is what the pipeline talks to. Its display shows the stages and their
progress (:class:`Lines` prints plain lines, :class:`Silent` nothing; a progress-bar display
has the same three methods); its loggers receive every update's training metrics, each
stage's figures and the finished report (:class:`JsonlLogger` writes them to the run folder).
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from rbil_jax.io import strict


class Display(Protocol):
    """Shows progress: a stage starts, advances (env steps done of ``total``), lines."""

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

    def close(self) -> None:
        pass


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

    def __init__(self, display: Display | None = None, loggers: Sequence[Logger] = ()):
        self.display = display or Silent()
        self.loggers = list(loggers)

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
        self.display.start(stage, text, total)

    def advance(self, done: int, **figures: float) -> None:
        self.display.advance(done, figures)

    def note(self, text: str) -> None:
        self.display.note(text)

    def metrics(self, stage: str, rows: dict[str, np.ndarray]) -> None:
        """Per-update training metrics of ``stage`` (arrays, one row per update; the step of a
        row is its ``env_steps``) to every logger."""
        if not self.loggers or not rows:
            return
        steps = np.asarray(rows["env_steps"])
        for i, step in enumerate(steps):
            values = {k: float(np.asarray(v)[i]) for k, v in rows.items()}
            for lg in self.loggers:
                lg.metrics(stage, int(step), values)

    def figures(self, stage: str, values: dict[str, Any]) -> None:
        for lg in self.loggers:
            lg.figures(stage, values)

    def image(self, name: str, png: bytes) -> None:
        for lg in self.loggers:
            lg.image(name, png)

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

"""Progress bars for a run: a :class:`~rbil_jax.pipeline.monitor.Display` drawn with ``rich``.

:class:`Bars` shows one line per stage: a bar of the env steps done of the stage's maximum
(a pulsing bar where the stage has no maximum, e.g. collecting traces), the goal success of the
latest update, env steps per second, elapsed time and ETA. The stage headers and notes are
printed above the bars; the run's summary ends it as a table. :func:`display_for` picks the
display a command-line run gets: bars on a terminal, plain lines (:class:`Lines`) when stdout
is a pipe or a file, nothing with ``quiet``.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from typing import Any

import numpy as np
from rich.console import Console
from rich.progress import (
    BarColumn,
    Progress,
    ProgressColumn,
    SpinnerColumn,
    Task,
    TextColumn,
    TimeElapsedColumn,
)
from rich.table import Table
from rich.text import Text

from rbil_jax.pipeline.monitor import Display, Lines, Silent


class StepsColumn(ProgressColumn):
    """``3,072/10,240 steps``: env steps done of the stage's maximum (``3,072 steps`` without
    one; nothing before the stage's first report)."""

    def render(self, task: Task) -> Text:
        if not task.fields.get("reported"):
            return Text("")
        done = int(task.completed)
        cap = task.fields.get("cap")
        shown = f"{done:,}/{cap:,}" if cap else f"{done:,}"
        return Text(f"{shown} steps", style="progress.download")


class EtaColumn(ProgressColumn):
    """``ETA 0:01:23`` while a stage with a maximum runs (``ETA -:--:--`` before its speed is
    known); nothing once it is done or without a maximum."""

    max_refresh = 0.5

    def render(self, task: Task) -> Text:
        if task.finished or task.total is None or not task.fields.get("reported"):
            return Text("")
        left = task.time_remaining
        if left is None:
            return Text("ETA -:--:--", style="progress.remaining")
        m, s = divmod(int(left), 60)
        h, m = divmod(m, 60)
        return Text(f"ETA {h:d}:{m:02d}:{s:02d}", style="progress.remaining")


def _figure(v: Any, fmt: str) -> str:
    """``v`` formatted, ``-`` where undefined (None, NaN)."""
    if v is None or (isinstance(v, float) and not np.isfinite(v)):
        return "-"
    return format(v, fmt)


class Bars:
    """A :class:`~rbil_jax.pipeline.monitor.Display` of ``rich`` progress bars, one per stage.

    Args:
      console: where to draw (default: a ``rich`` console on stdout); a
        ``Console(record=True)`` keeps what was drawn for ``export_text``/``save_svg``.
      refresh_per_second: how often the bars are redrawn.
    """

    def __init__(self, console: Console | None = None, refresh_per_second: float = 4):
        self.console = console or Console()
        self.progress = Progress(
            SpinnerColumn(finished_text="[green]✓"),
            TextColumn("{task.description:<8}"),
            BarColumn(bar_width=24),
            StepsColumn(),
            TextColumn("{task.fields[shown]}"),
            TimeElapsedColumn(),
            EtaColumn(),
            console=self.console, refresh_per_second=refresh_per_second,
        )
        self.task: Any = None
        self.started = False

    def _finish(self) -> None:
        """Mark the current stage done: its bar full at the steps it took; a stage that
        reported no steps and took under a second (e.g. compiling the task) leaves no line."""
        if self.task is None:
            return
        t = next(t for t in self.progress.tasks if t.id == self.task)
        if not t.fields.get("reported") and (t.elapsed or 0.0) < 1.0:
            self.progress.remove_task(self.task)
        else:
            done = max(t.completed, 1)
            self.progress.update(self.task, total=done, completed=done)
        self.task = None

    def start(self, stage: str, text: str, total: int | None) -> None:
        self._finish()
        if not self.started:
            self.progress.start()
            self.started = True
        self.progress.console.print(Text("[rbil] ", style="bold cyan") + Text(text))
        self.task = self.progress.add_task(stage, total=total, cap=total, shown="",
                                           reported=False)

    def advance(self, done: int, figures: dict[str, float]) -> None:
        if self.task is None:
            return
        parts = []
        if "success" in figures:
            parts.append(f"success {_figure(figures['success'], '.3f')}")
        if "steps_per_s" in figures:
            parts.append(f"{_figure(figures['steps_per_s'], ',.0f')} steps/s")
        self.progress.update(self.task, completed=done, shown="  ".join(parts), reported=True)

    def note(self, text: str) -> None:
        shown = text if text.startswith("\n") else "  " + text
        self.progress.console.print(Text(shown), highlight=False)

    def summary(self, rows: Sequence[tuple[str, str]]) -> None:
        """The bars stop where they are; the summary table follows them."""
        self.close()
        self.console.print(summary_table(rows))

    def close(self) -> None:
        self._finish()
        if self.started:
            self.progress.stop()
            self.started = False


def summary_table(rows: Sequence[tuple[str, str]], title: str = "run summary") -> Table:
    """The run's summary rows (:func:`~rbil_jax.pipeline.artifacts.summary_rows`) as a
    ``rich`` table."""
    table = Table(title=title, show_header=False, title_justify="left")
    table.add_column(style="bold")
    table.add_column(overflow="fold")
    for k, v in rows:
        table.add_row(k, v)
    return table


def display_for(quiet: bool = False, stream: Any = None) -> Display:
    """The display of a command-line run: :class:`~rbil_jax.pipeline.monitor.Silent` with
    ``quiet``, :class:`Bars` when ``stream`` (default stdout) is a terminal, else
    :class:`~rbil_jax.pipeline.monitor.Lines` printed to it."""
    stream = sys.stdout if stream is None else stream
    if quiet:
        return Silent()
    if getattr(stream, "isatty", lambda: False)():
        return Bars(Console(file=stream))
    return Lines(lambda line: print(line, file=stream, flush=True))

"""Experiment loggers for a run: TensorBoard, Weights & Biases (offline) and CSV.

Each is a :class:`~rbil_jax.pipeline.monitor.Logger`: it receives every update's training
metrics (``metrics(stage, step, values)``: return, goal success, failure, losses, entropy,
steps/s, ... at the update's env steps), each stage's figures and, as stage ``"report"``, the
report's scalar figures (:func:`~rbil_jax.pipeline.monitor.report_figures`), and pictures
(``image``: the learned DFA). The names they write under are the same everywhere:

- per update, ``<stage>/<metric>`` at step = env steps (e.g. ``learner/goal_success``);
- per stage, ``figures/<stage>/<key>`` (e.g. ``figures/report/learner.success_rate``);
- pictures, ``images/<name>``.

Figures that are undefined (``None``; NaN in a metric) are not written. TensorBoard and
wandb need the ``[log]`` extra (``pip install -e ".[log]"``: tensorboardX, wandb); each
logger opens its writer on the first figure it receives, so an unused logger writes nothing.
:func:`make_loggers` builds them by name for ``rbil run --log``.
"""

from __future__ import annotations

import contextlib
import csv
import importlib.util
import io
import json
import math
import os
import re
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

from rbil_jax.io import strict

#: the logger names of ``rbil run --log`` and :func:`make_loggers`
LOGGERS = ("tensorboard", "wandb", "csv")


def _number(v: Any) -> float | None:
    """``v`` as a finite float (bools as 0/1), or None for text, None and NaN/inf."""
    if isinstance(v, bool | int | float) and math.isfinite(float(v)):
        return float(v)
    return None


def _need(module: str) -> Any:
    """Import ``module`` of the ``[log]`` extra.

    Raises:
      ImportError: it is not installed, saying how to install it.
    """
    try:
        return importlib.import_module(module)
    except ImportError as e:
        raise ImportError(f"this logger needs {module}: pip install -e \".[log]\" "
                          f"(or pip install {module})") from e


class TensorBoardLogger:
    """Writes scalars (and text, images) with ``tensorboardX.SummaryWriter`` to ``logdir``.

    Per-update metrics and numeric figures are scalars (figures at step 0; TensorBoard keeps
    them as float32), text figures are ``add_text``, pictures ``add_image``.

    Args:
      logdir: the event files' folder (``rbil run --log tensorboard``: ``<run>/tensorboard``).
    """

    def __init__(self, logdir: str | os.PathLike):
        self.logdir = Path(logdir)
        self._writer: Any = None

    @property
    def writer(self) -> Any:
        if self._writer is None:
            self._writer = _need("tensorboardX").SummaryWriter(str(self.logdir))
        return self._writer

    def metrics(self, stage: str, step: int, values: dict[str, float]) -> None:
        for k, v in values.items():
            x = _number(v)
            if x is not None:
                self.writer.add_scalar(f"{stage}/{k}", x, int(step))

    def figures(self, stage: str, values: dict[str, Any]) -> None:
        for k, v in values.items():
            x, tag = _number(v), f"figures/{stage}/{k}"
            if x is not None:
                self.writer.add_scalar(tag, x, 0)
            elif isinstance(v, str):
                self.writer.add_text(tag, v, 0)
        self.writer.flush()

    def image(self, name: str, png: bytes) -> None:
        self.writer.add_image(f"images/{name}", _pixels(png), 0, dataformats="HWC")
        self.writer.flush()

    def close(self) -> None:
        if self._writer is not None:
            self._writer.close()
            self._writer = None


def _pixels(png: bytes) -> Any:
    """``uint8[H, W, 3]``: a PNG's pixels (alpha dropped)."""
    import numpy as np
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"))


class WandbLogger:
    """Logs to Weights & Biases in offline mode: a run under ``<dir>/wandb/`` and nothing
    sent anywhere (``wandb sync`` uploads it later, if one wants).

    Per-update metrics are ``run.log`` rows, each stage's against its own step metric
    ``<stage>/env_steps``; figures go to the run's summary (``figures/<stage>/<key>``),
    pictures are ``wandb.Image`` s.

    Args:
      dir: the folder of the ``wandb/`` runs (``rbil run --log wandb``: the run folder).
      project, name, config: the wandb run's project, name and config.
    """

    def __init__(self, dir: str | os.PathLike, project: str = "rbil_jax",
                 name: str | None = None, config: dict | None = None):
        self.dir = Path(dir)
        self.project, self.name, self.config = project, name, config
        self._run: Any = None
        self._stages: set[str] = set()

    @property
    def run(self) -> Any:
        if self._run is None:
            wandb = _need("wandb")
            self.dir.mkdir(parents=True, exist_ok=True)
            settings = wandb.Settings(mode="offline", console="off", silent=True,
                                      x_disable_stats=True, save_code=False, disable_git=True)
            # offline whatever the environment says (WANDB_MODE=online included), while the
            # run and wandb's service start; the caller's environment is restored after
            with _environ(WANDB_MODE="offline", WANDB_SILENT="true", WANDB_DIR=str(self.dir)):
                self._run = wandb.init(dir=str(self.dir), project=self.project,
                                       name=self.name, config=self.config, mode="offline",
                                       settings=settings, reinit="create_new")
        return self._run

    def metrics(self, stage: str, step: int, values: dict[str, float]) -> None:
        if stage not in self._stages:
            self._stages.add(stage)
            self.run.define_metric(f"{stage}/env_steps")
            self.run.define_metric(f"{stage}/*", step_metric=f"{stage}/env_steps")
        row = {f"{stage}/{k}": x for k, v in values.items() if (x := _number(v)) is not None}
        row[f"{stage}/env_steps"] = int(step)
        self.run.log(row)

    def figures(self, stage: str, values: dict[str, Any]) -> None:
        summary = {f"figures/{stage}/{k}": v for k, v in strict(values).items()
                   if v is not None}
        self.run.summary.update(summary)

    def image(self, name: str, png: bytes) -> None:
        from PIL import Image

        wandb = _need("wandb")
        self.run.log({f"images/{name}": wandb.Image(Image.open(io.BytesIO(png)))})

    def close(self) -> None:
        if self._run is not None:
            self._run.finish()
            self._run = None


@contextlib.contextmanager
def _environ(**values: str):
    """Environment variables set to ``values`` inside the block, restored after."""
    saved = {k: os.environ.get(k) for k in values}
    os.environ.update(values)
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


class CsvLogger:
    """Writes one CSV file per stage of its per-update metrics, ``<dir>/<stage>.csv`` (a
    ``step`` column, then the metrics of the stage's first row; an empty cell where a value
    is undefined), and the figures to ``<dir>/figures.csv`` (``stage, key, value``, the value
    as JSON); pictures as ``<dir>/<name>.png``. Rows are appended and flushed as written (a
    resumed run appends to the same files).

    Args:
      dir: the CSV files' folder (``rbil run --log csv``: ``<run>/csv``).
    """

    def __init__(self, dir: str | os.PathLike):
        self.dir = Path(dir)
        self._files: dict[str, tuple[Any, csv.DictWriter]] = {}

    def _writer(self, name: str, fields: Sequence[str]) -> csv.DictWriter:
        if name not in self._files:
            self.dir.mkdir(parents=True, exist_ok=True)
            path = self.dir / f"{name}.csv"
            if path.exists() and path.stat().st_size:  # resumed: keep the file's columns
                with open(path, newline="") as fh:
                    fields = next(csv.reader(fh))
                new = False
            else:
                new = True
            fh = open(path, "a", newline="")  # noqa: SIM115 - closed by close()
            w = csv.DictWriter(fh, fieldnames=list(fields), restval="", extrasaction="ignore")
            if new:
                w.writeheader()
            self._files[name] = (fh, w)
        return self._files[name][1]

    def _row(self, name: str, fields: Sequence[str], row: dict[str, Any]) -> None:
        self._writer(name, fields).writerow(row)
        self._files[name][0].flush()

    def metrics(self, stage: str, step: int, values: dict[str, float]) -> None:
        row = {k: ("" if (x := _number(v)) is None else repr(x)) for k, v in values.items()}
        self._row(_file_name(stage), ["step", *values], {"step": int(step), **row})

    def figures(self, stage: str, values: dict[str, Any]) -> None:
        for k, v in strict(values).items():
            self._row("figures", ["stage", "key", "value"],
                      {"stage": stage, "key": k, "value": json.dumps(v, allow_nan=False)})

    def image(self, name: str, png: bytes) -> None:
        from rbil_jax.io import atomic_write_bytes

        self.dir.mkdir(parents=True, exist_ok=True)
        atomic_write_bytes(self.dir / f"{_file_name(name)}.png", png)

    def close(self) -> None:
        for fh, _ in self._files.values():
            fh.close()
        self._files.clear()


def _file_name(stage: str) -> str:
    """A stage's name as a file name (anything but letters, digits, ``._-`` as ``_``)."""
    return re.sub(r"[^A-Za-z0-9._-]", "_", stage) or "_"


def parse_names(specs: Iterable[str] | None) -> list[str]:
    """Logger names from ``--log`` values, each one name or several comma-separated,
    duplicates dropped, in order.

    Raises:
      ValueError: a name not in :data:`LOGGERS`, naming it and the choices.
    """
    names: list[str] = []
    for spec in specs or []:
        for name in (n.strip().lower() for n in spec.split(",")):
            if not name:
                continue
            if name not in LOGGERS:
                raise ValueError(f"unknown logger {name!r}; choose from {', '.join(LOGGERS)}")
            if name not in names:
                names.append(name)
    return names


def make_loggers(specs: Iterable[Any] | None, out_dir: str | os.PathLike,
                 config: dict | None = None) -> list[Any]:
    """Loggers for a run in ``out_dir``: each of ``specs`` a logger name (see
    :func:`parse_names`; ``"tensorboard"`` writes ``<out>/tensorboard``, ``"wandb"``
    ``<out>/wandb``, ``"csv"`` ``<out>/csv``) or a ready :class:`Logger` (kept as is).

    Raises:
      ValueError: an unknown name, or a logger whose package is not installed (naming the
        ``[log]`` extra).
    """
    out = Path(out_dir)
    made, names = [], []
    for spec in specs or []:
        if isinstance(spec, str):
            names.extend(parse_names([spec]))
        else:
            made.append(spec)
    build = {"tensorboard": lambda: TensorBoardLogger(out / "tensorboard"),
             "wandb": lambda: WandbLogger(out, name=out.name, config=config),
             "csv": lambda: CsvLogger(out / "csv")}
    needs = {"tensorboard": "tensorboardX", "wandb": "wandb"}
    for name in dict.fromkeys(names):
        if name in needs and importlib.util.find_spec(needs[name]) is None:
            raise ValueError(f"logger {name!r} needs {needs[name]}: pip install -e \".[log]\"")
        made.append(build[name]())
    return made

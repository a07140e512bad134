"""A learner's training in chunks of updates, checkpointed after each chunk and resumable, and
the rule that stops it once success stops rising (:class:`Budget`)."""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path
from typing import Any

import jax
import numpy as np

from rbil_jax.io import atomic_write_bytes, check_leaves
from rbil_jax.learners.ppo import check_finite


@dataclasses.dataclass(frozen=True)
class Budget:
    """When training stops before its maximum number of updates (checked after each chunk).

    Attributes:
      target: stop (``"target"``) once the mean goal success over the last ``window`` share
        of the maximum updates is at least this.
      window: the share of the maximum updates the mean spans (at least 5 updates).
      patience: stop (``"plateau"``) once that mean has not risen by ``min_delta`` over its
        best for this share of the maximum updates, after it has reached ``min_delta`` once (a
        run that has never succeeded, or only in a stray episode or two, goes on to the
        maximum).
      min_delta: the rise that counts as a gain.

    Raises:
      ValueError: a value out of range.
    """

    target: float = 0.97
    window: float = 0.05
    patience: float = 0.3
    min_delta: float = 0.01

    def __post_init__(self):
        for name, lo, hi in (("target", 0.0, 1.0), ("window", 0.0, 1.0), ("patience", 0.0, 1.0),
                             ("min_delta", 0.0, 1.0)):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and lo < v <= hi):
                raise ValueError(f"Budget.{name} must be in ({lo}, {hi}], got {v!r}")

    def stop(self, success: np.ndarray, n_total: int) -> str | None:
        """Why to stop after the updates of ``success`` (``float[n]``, NaN where no episode
        ended), or ``None``: ``"target"``, ``"plateau"``, or ``"budget"`` at ``n_total``."""
        n = len(success)
        if n >= n_total:
            return "budget"
        w = max(5, round(self.window * n_total))
        if n < w:
            return None
        means = _windowed(np.asarray(success, np.float64), w)
        if means[-1] >= self.target:
            return "target"
        ref, last = means[0], 0  # the level of the last gain, and where it was reached
        for i, m in enumerate(means):
            if m >= ref + self.min_delta:
                ref, last = m, i
        seen = means.max() >= self.min_delta
        if seen and len(means) - 1 - last >= max(1, round(self.patience * n_total)):
            return "plateau"
        return None


def _windowed(x: np.ndarray, w: int) -> np.ndarray:
    """The mean of each run of ``w`` updates ending at update ``w-1 .. n-1``, NaN skipped
    (0 for a window without any ended episode)."""
    ok = np.isfinite(x)
    s = np.convolve(np.where(ok, x, 0.0), np.ones(w), "valid")
    c = np.convolve(ok.astype(np.float64), np.ones(w), "valid")
    return np.where(c > 0, s / np.maximum(c, 1), 0.0)


def train_chunked(
    trainer: Any,
    num_updates: int,
    key: jax.Array,
    checkpoint: Path | None = None,
    chunk_updates: int = 20,
    monitor: Any = None,
    label: str = "",
    budget: Budget | None = None,
) -> tuple[Any, dict[str, np.ndarray], str]:
    """Run up to ``num_updates`` updates of a learner's ``trainer`` (``init``, ``update``,
    ``policy``: :class:`rbil_jax.learners.ppo.Trainer`'s fields) in chunks of
    ``chunk_updates``, checkpointing the runner and the metrics so far after each chunk (one
    msgpack file, written atomically) and resuming from ``checkpoint`` when it exists. With a
    ``budget``, stop after the first chunk its rule says to (:meth:`Budget.stop`). After each
    chunk the :class:`~rbil_jax.pipeline.monitor.Monitor` ``monitor`` gets the chunk's
    per-update metrics (as stage ``label``) and the progress so far.

    Returns:
      ``(policy params, metrics, reason)``: numpy metrics, one row per update run (without a
      budget, the same as ``trainer.train(key)`` gives in one call), and why training stopped
      (``"budget"``: all ``num_updates``, ``"target"``, ``"plateau"``).
    """
    n_total = int(num_updates)
    chunk = max(1, min(chunk_updates, n_total))

    def scan(runner: Any, n: int):
        return jax.lax.scan(lambda r, _: trainer.update(r), runner, None, length=n)

    run = jax.jit(scan, static_argnums=1)
    runner = jax.jit(trainer.init)(key)
    metrics: list[dict[str, np.ndarray]] = []
    if checkpoint is not None and checkpoint.exists():
        runner, saved = load_run(checkpoint, runner)
        metrics = [saved]
    done, t0 = int(runner.update), time.perf_counter()
    runner, why = next_reason(trainer, runner, metrics, done, n_total, budget)
    while why is None:
        n = min(chunk, run_end(trainer, runner, n_total) - done)
        runner, m = run(runner, n)
        m = {k: np.asarray(v) for k, v in jax.device_get(m).items()}
        check_finite(m)
        metrics.append(m)
        done += n
        if checkpoint is not None:
            save_run(checkpoint, runner, concat(metrics))
        if monitor is not None:
            monitor.metrics(label, m)
            steps = int(m["env_steps"][-1])
            monitor.advance(steps, success=float(m["goal_success"][-1]),
                            ret=float(m["episode_return"][-1]),
                            steps_per_s=float(steps / max(time.perf_counter() - t0, 1e-9)))
        runner, why = next_reason(trainer, runner, metrics, done, n_total, budget)
    return trainer.policy(runner), concat(metrics), why


def stop_reason(chunks: list[dict[str, np.ndarray]], done: int, n_total: int,
                budget: Budget | None, polish_from: int | None = None,
                polish_updates: int = 0) -> str | None:
    """Why training stops after ``done`` of ``n_total`` updates whose metrics are ``chunks``
    (``"budget"`` at ``n_total``, else ``budget``'s rule: :meth:`Budget.stop`), or ``None``
    to go on.

    A run whose polishing phase began at update ``polish_from`` (of ``polish_updates``
    updates) ends when the phase does (``"plateau"`` if that is before ``n_total``: the
    phase was started by the plateau rule) or on reaching the target; the plateau rule does
    not stop a polish."""
    end = n_total if polish_from is None else min(n_total, polish_from + polish_updates)
    if done >= end:
        return "budget" if end >= n_total else "plateau"
    if budget is None or not chunks:
        return None
    why = budget.stop(concat(chunks)["goal_success"], n_total)
    return None if why == "plateau" and polish_from is not None else why


def run_end(trainer: Any, runner: Any, n_total: int) -> int:
    """The update at which a run ends at the latest: ``n_total``, or the end of a polishing
    phase begun early (:func:`next_reason`)."""
    start = trainer.polish_from(runner) if getattr(trainer, "polish", None) else None
    return n_total if start is None else min(n_total, start + trainer.polish_updates)


def next_reason(trainer: Any, runner: Any, chunks: list[dict[str, np.ndarray]], done: int,
                n_total: int, budget: Budget | None) -> tuple[Any, str | None]:
    """``(runner, why)``: :func:`stop_reason` for one runner (no seed axis), except that where
    the plateau rule would stop a trainer that has a polishing phase not yet begun
    (``trainer.polish``), the phase starts now instead (the returned runner) and training
    goes on."""
    can = getattr(trainer, "polish", None) is not None
    start = trainer.polish_from(runner) if can else None
    why = stop_reason(chunks, done, n_total, budget, start, trainer.polish_updates if can else 0)
    if why == "plateau" and can and start is None:
        return trainer.polish(runner), None
    return runner, why


def concat(chunks: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """Chunks of per-update metrics joined along the update axis."""
    if not chunks:
        return {}
    return {k: np.concatenate([np.atleast_1d(c[k]) for c in chunks]) for k in chunks[0]}


def save_run(path: Path, runner: Any, metrics: dict[str, np.ndarray]) -> None:
    """Write a runner state and its metrics so far as one flax msgpack file, atomically."""
    from flax import serialization

    state = {"runner": serialization.to_state_dict(jax.device_get(runner)),
             "metrics": {k: np.asarray(v) for k, v in metrics.items()}}
    atomic_write_bytes(path, serialization.msgpack_serialize(state))


def load_run(path: Path, template: Any) -> tuple[Any, dict[str, np.ndarray]]:
    """``(runner, metrics)`` from a :func:`save_run` file, the runner in ``template``'s
    structure.

    Raises:
      ValueError: an unreadable, truncated or corrupt file, or one that does not match
        ``template`` (structure, or a leaf's shape or dtype).
    """
    from flax import serialization

    try:
        raw = serialization.msgpack_restore(Path(path).read_bytes())
        runner = serialization.from_state_dict(template, raw["runner"])
        metrics = {k: np.asarray(v) for k, v in raw["metrics"].items()}
    except OSError as e:
        raise ValueError(f"cannot read checkpoint {str(path)!r}: {e}") from e
    except Exception as e:  # noqa: BLE001 - msgpack/structure errors vary
        raise ValueError(f"checkpoint {str(path)!r} does not match this run: {e}") from e
    if jax.tree.structure(runner) != jax.tree.structure(template):
        raise ValueError(f"checkpoint {str(path)!r} does not match this run")
    check_leaves(path, runner, template)
    lengths = {v.shape[:1] for v in metrics.values()}
    if len(lengths) > 1 or any(v.dtype == object for v in metrics.values()):
        raise ValueError(f"checkpoint {str(path)!r}: its metrics are not one row per update")
    return jax.tree.map(jax.numpy.asarray, runner), metrics


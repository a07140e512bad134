"""A learner's training in chunks of updates, checkpointed after each chunk and resumable."""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import jax
import numpy as np

from rbil_jax.io import atomic_write_bytes
from rbil_jax.learners.ppo import check_finite


def train_chunked(
    trainer: Any,
    num_updates: int,
    key: jax.Array,
    checkpoint: Path | None = None,
    chunk_updates: int = 20,
    progress: Callable[[str], None] | None = None,
    label: str = "",
) -> tuple[Any, dict[str, np.ndarray]]:
    """Run ``num_updates`` updates of a learner's ``trainer`` (``init``, ``update``,
    ``policy``: :class:`rbil_jax.learners.ppo.Trainer`'s fields) in chunks of
    ``chunk_updates``, checkpointing the runner and the metrics so far after each chunk (one
    msgpack file, written atomically) and resuming from ``checkpoint`` when it exists.

    Returns:
      ``(policy params, metrics)``: numpy metrics, one row per update, the same as
      ``trainer.train(key)`` gives in one call.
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
    while done < n_total:
        n = min(chunk, n_total - done)
        runner, m = run(runner, n)
        m = {k: np.asarray(v) for k, v in jax.device_get(m).items()}
        check_finite(m)
        metrics.append(m)
        done += n
        if checkpoint is not None:
            save_run(checkpoint, runner, concat(metrics))
        if progress is not None:
            progress(_line(label, done, n_total, m, time.perf_counter() - t0))
    return trainer.policy(runner), concat(metrics)


def _line(label: str, done: int, total: int, m: dict[str, np.ndarray], seconds: float) -> str:
    return (f"  {label} update {done}/{total}  steps {int(m['env_steps'][-1]):,}  "
            f"success {float(m['goal_success'][-1]):.3f}  "
            f"return {float(m['episode_return'][-1]):.3f}  [{seconds:.0f} s]")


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
      ValueError: an unreadable file or one that does not match ``template``.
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
    return jax.tree.map(jax.numpy.asarray, runner), metrics

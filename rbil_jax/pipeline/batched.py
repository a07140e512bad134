"""Seeds vmapped inside a stage: one learner trained for several seeds in one program.

A sweep's cells that differ only in their seed train the same learner on the same bolted env,
so one ``vmap`` over their keys trains them together (:func:`train_seeds`), the seed axis
sharded over the process's devices (``jax.local_devices()``). Each seed keeps its own budget
(:class:`~rbil_jax.pipeline.training.Budget`): a seed whose rule stops it is frozen (its
runner kept as it was) while the others go on, and the stage ends when every seed has stopped.

:func:`train_cells` writes each cell's result as the checkpoint its own run would have left
(``checkpoints/<role>.msgpack``, :func:`~rbil_jax.pipeline.training.save_run`) and its
per-update metrics into its ``metrics.jsonl``; the cell's :func:`~rbil_jax.pipeline.run.imitate`
then resumes from there with the stage already trained. The batch checkpoints itself after each
chunk (one msgpack file, written atomically), so a killed batch resumes where it stopped.

A vmapped matmul rounds differently from a single one, so a batched seed's run is not
bit-identical to the same seed trained alone; it is deterministic for the same batch.
"""

from __future__ import annotations

import dataclasses
import hashlib
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from rbil_jax.io import atomic_write_bytes, check_leaves
from rbil_jax.learners.ppo import check_finite
from rbil_jax.pipeline.rollout import where_rows
from rbil_jax.pipeline.training import (
    Budget,
    TargetCheck,
    concat,
    next_reason,
    run_end,
    save_run,
    stop_reason,
    with_check_column,
)


@dataclasses.dataclass(frozen=True)
class SeedRun:
    """One seed's share of :func:`train_seeds`.

    Attributes:
      runner: its runner state when it stopped (no seed axis).
      metrics: its per-update metrics, numpy, one row per update it ran.
      reason: why it stopped (``"target"``, ``"plateau"``, ``"budget"``).
    """

    runner: Any
    metrics: dict[str, np.ndarray]
    reason: str


def seed_sharding(n: int) -> tuple[Any, int]:
    """``(sharding, padded n)``: the leading (seed) axis split over ``jax.local_devices()``,
    ``n`` rounded up to a multiple of their number."""
    from jax.sharding import Mesh, NamedSharding, PartitionSpec

    devices = jax.local_devices()
    mesh = Mesh(np.asarray(devices), ("seeds",))
    return NamedSharding(mesh, PartitionSpec("seeds")), n + (-n) % len(devices)


def _updates(chunks: list[dict[str, np.ndarray]]) -> int:
    """The updates a seed has run: the rows of its chunks of metrics."""
    return sum(len(c["env_steps"]) for c in chunks)


def _chunk_fn(trainer: Any) -> Callable:
    """``chunk(runner, active, n) -> (runner, metrics)``: ``n`` updates of every seed, the
    seeds not ``active`` kept as they were."""

    def chunk(runner: Any, active: jax.Array, n: int):
        def scan(r: Any):
            return jax.lax.scan(lambda r, _: trainer.update(r), r, None, length=n)

        new, metrics = jax.vmap(scan)(runner)
        return jax.tree.map(lambda a, b: where_rows(active, a, b), new, runner), metrics

    return jax.jit(chunk, static_argnums=2)


def _reasons(trainer: Any, runner: Any, metrics: list[list[dict[str, np.ndarray]]],
             n_total: int, budget: Budget | None, checks: list[TargetCheck] | None = None,
             say: Callable[[str], None] | None = None) -> tuple[Any, list[str | None], list[int]]:
    """``(runner, why, ends)`` of a batch: each seed's :func:`~rbil_jax.pipeline.training
    .next_reason` (a seed the plateau rule would stop starts its polishing phase instead, the
    other rows kept; a seed's ``"target"`` stop stands where its check of ``checks`` confirms
    it) and the update its run ends at the latest."""
    if getattr(trainer, "polish", None) is None and checks is None:
        return runner, [stop_reason(m, _updates(m), n_total, budget) for m in metrics], (
            [n_total] * len(metrics))
    why, ends, start = [], [], np.zeros(jax.tree.leaves(runner)[0].shape[0], bool)
    for s, m in enumerate(metrics):
        row = jax.tree.map(lambda x, s=s: x[s], runner)
        check = None if checks is None else checks[s]
        tell = None if say is None else (lambda t, s=s: say(f"seed index {s}: {t}"))
        new, r = next_reason(trainer, row, m, _updates(m), n_total, budget, check, tell)
        start[s] = new is not row
        why.append(r)
        ends.append(run_end(trainer, new, n_total))
    if start.any():
        mask = jnp.asarray(start)
        runner = jax.tree.map(lambda a, b: where_rows(mask, a, b),
                              jax.vmap(trainer.polish)(runner), runner)
    return runner, why, ends


def train_seeds(trainer: Any, num_updates: int, keys: jax.Array, checkpoint: Path | None = None,
                chunk_updates: int = 20, budget: Budget | None = None,
                progress: Callable[[str], None] | None = None,
                checks: list[TargetCheck] | None = None) -> list[SeedRun]:
    """Train ``trainer`` (``init``, ``update``: a learner's trainer) for each of ``keys``
    (``[S]`` keys, one per seed) in one vmapped program, in chunks of ``chunk_updates``, each
    seed until ``budget`` stops it (or ``num_updates``), checkpointing the whole batch after
    each chunk into ``checkpoint`` and resuming from it when it exists. With ``checks`` (one
    :class:`~rbil_jax.pipeline.training.TargetCheck` per key), a seed stops at the target only
    where its check confirms it, as :func:`~rbil_jax.pipeline.training.train_chunked` does.

    Returns:
      one :class:`SeedRun` per key, in order.

    Raises:
      ValueError: a checkpoint that does not match this batch.
      FloatingPointError: a seed's loss or parameters became non-finite.
    """
    n_seeds, n_total = len(keys), int(num_updates)
    chunk = max(1, min(chunk_updates, n_total))
    sharding, padded = seed_sharding(n_seeds)
    keys = jnp.concatenate([keys, jnp.repeat(keys[:1], padded - n_seeds, axis=0)])
    runner = jax.jit(jax.vmap(trainer.init), out_shardings=sharding)(
        jax.device_put(keys, sharding))
    metrics: list[list[dict[str, np.ndarray]]] = [[] for _ in range(n_seeds)]
    if checkpoint is not None and checkpoint.exists():
        runner, metrics = load_batch(checkpoint, runner, n_seeds)
        runner = jax.device_put(runner, sharding)
        if checks is not None:
            metrics = [[with_check_column(c) for c in m] for m in metrics]
    run, say, t0 = _chunk_fn(trainer), progress or (lambda s: None), time.perf_counter()
    runner, why, ends = _reasons(trainer, runner, metrics, n_total, budget, checks, say)
    while any(r is None for r in why):
        active = np.asarray([r is None for r in why] + [False] * (padded - n_seeds))
        done = max(_updates(m) for m, r in zip(metrics, why, strict=True) if r is None)
        end = min(e for e, r in zip(ends, why, strict=True) if r is None)
        runner, m = run(runner, jax.device_put(active, sharding), min(chunk, end - done))
        m = {k: np.asarray(v) for k, v in jax.device_get(m).items()}
        for s in np.flatnonzero(active):
            mine = {k: v[s] for k, v in m.items()}
            check_finite(mine)
            metrics[s].append(with_check_column(mine) if checks is not None else mine)
        runner, why, ends = _reasons(trainer, runner, metrics, n_total, budget, checks, say)
        if checkpoint is not None:
            save_batch(checkpoint, runner, metrics)
        say(f"{sum(r is None for r in why)} of {n_seeds} seeds training; "
            f"{done + len(m['env_steps'][0]):,} of {n_total:,} updates "
            f"({time.perf_counter() - t0:.0f} s)")
    host = jax.device_get(runner)  # once, not per seed
    return [SeedRun(jax.tree.map(lambda x, s=s: np.asarray(x[s]), host), concat(metrics[s]),
                    why[s]) for s in range(n_seeds)]


def save_batch(path: Path, runner: Any, metrics: list[list[dict[str, np.ndarray]]]) -> None:
    """Write a batch's runner states (seed axis first) and each seed's metrics so far as one
    flax msgpack file, atomically."""
    from flax import serialization

    state = {"runner": serialization.to_state_dict(jax.device_get(runner)),
             "metrics": {str(s): concat(m) for s, m in enumerate(metrics)}}
    atomic_write_bytes(path, serialization.msgpack_serialize(state))


def load_batch(path: Path, template: Any, n_seeds: int
               ) -> tuple[Any, list[list[dict[str, np.ndarray]]]]:
    """``(runner, per-seed metrics as one chunk each)`` from a :func:`save_batch` file, the
    runner in ``template``'s structure.

    Raises:
      ValueError: an unreadable or corrupt file, or one of another batch (structure, a leaf's
        shape or dtype, the number of seeds).
    """
    from flax import serialization

    try:
        raw = serialization.msgpack_restore(Path(path).read_bytes())
        runner = serialization.from_state_dict(template, raw["runner"])
        saved = [raw["metrics"][str(s)] for s in range(n_seeds)]
        metrics = [[{k: np.asarray(v) for k, v in m.items()}] if m else [] for m in saved]
    except OSError as e:
        raise ValueError(f"cannot read batch checkpoint {str(path)!r}: {e}") from e
    except Exception as e:  # noqa: BLE001 - msgpack/structure errors vary
        raise ValueError(f"batch checkpoint {str(path)!r} does not match this batch: {e}") from e
    if jax.tree.structure(runner) != jax.tree.structure(template) or len(raw["metrics"]) != \
            n_seeds:
        raise ValueError(f"batch checkpoint {str(path)!r} does not match this batch")
    check_leaves(path, runner, template)
    return jax.tree.map(jnp.asarray, runner), metrics


# --------------------------------------------------------------------------------------------
# a sweep's cells
# --------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Batch:
    """Cells trained together: their configs (equal but for the seed), folders, the bolt's
    DFA, and the batch's checkpoint file."""

    role: str
    configs: list[Any]
    folders: list[Path]
    dfa: Any
    checkpoint: Path

    @property
    def seeds(self) -> list[int]:
        return [c.seed for c in self.configs]


def batch_file(folder: Path, role: str, configs: list[Any], dfa: Any) -> Path:
    """The checkpoint of a batch of ``role`` over ``configs`` and ``dfa``: under ``folder``
    (the task's folder of the sweep), named by a digest of all three, so a resumed sweep that
    forms the same batch finds it."""
    text = "|".join([role, dfa.to_json(), *(c.digest() for c in configs)])
    return folder / ".batches" / f"{role}-{hashlib.sha256(text.encode()).hexdigest()[:16]}.msgpack"


def train_cells(batch: Batch, progress: Callable[[str], None] | None = None) -> float:
    """Train ``batch.role`` of every cell of ``batch`` in one :func:`train_seeds` and write
    each cell's checkpoint and metrics as its own run would; then drop the batch's checkpoint.

    Returns:
      the wall seconds it took.
    """
    from rbil_jax.pipeline import stages
    from rbil_jax.pipeline.monitor import JsonlLogger, Monitor
    from rbil_jax.pipeline.run import train_key

    t0 = time.perf_counter()
    cfg = batch.configs[0]
    b = stages.bolted_trainer(cfg, batch.role, batch.dfa)
    keys = jnp.stack([train_key(c, batch.role) for c in batch.configs])
    check = stages.target_check(cfg, b, batch.dfa, keys[0])  # one rollout program for all
    checks = None if check is None else [
        dataclasses.replace(check, key=stages.check_key(k)) for k in keys]
    runs = train_seeds(b.trainer, b.config.num_updates, keys, batch.checkpoint,
                       cfg.chunk_updates, cfg.budget, progress, checks)
    for folder, r in zip(batch.folders, runs, strict=True):
        path = folder / "checkpoints" / f"{batch.role}.msgpack"
        if path.exists():  # written before this batch's run was killed
            continue
        log = Monitor(None, [JsonlLogger(folder / "metrics.jsonl")])
        log.metrics(batch.role, r.metrics)
        log.close()
        save_run(path, r.runner, r.metrics)
    batch.checkpoint.unlink(missing_ok=True)
    return time.perf_counter() - t0

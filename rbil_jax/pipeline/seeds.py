"""Several seeds of one training stage in one ``jax.vmap``: the counterpart of
:func:`rbil_jax.pipeline.training.train_chunked` for seeds that share a trainer (same env, same
bolt, same PPO config), each seed checkpointed in ``train_chunked``'s own file format, so that a
seed's run resumes either here or in ``train_chunked`` (and so in
:func:`~rbil_jax.pipeline.run.imitate`).

A vmapped seed is not bit-identical to a lone run of that seed: the batched computation may
reassociate float sums (the seeds' keys, chunks and stopping rule are the same).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from rbil_jax.learners.ppo import check_finite
from rbil_jax.pipeline.training import Budget, concat, load_run, save_run


@dataclasses.dataclass(frozen=True)
class SeedRun:
    """One seed's training as :func:`train_chunked_seeds` left it.

    Attributes:
      metrics: numpy per-update metrics, one row per update run (as ``train_chunked``'s).
      reason: why training stopped (``"budget"``, ``"target"``, ``"plateau"``).
      updates: updates done.
    """

    metrics: dict[str, np.ndarray]
    reason: str
    updates: int


def train_chunked_seeds(
    trainer: Any,
    num_updates: int,
    keys: Sequence[jax.Array],
    checkpoints: Sequence[Path | None],
    chunk_updates: int = 20,
    budget: Budget | None = None,
    devices: Sequence[Any] | None = None,
    progress: Callable[[str], None] | None = None,
    label: str = "",
) -> list[SeedRun]:
    """Train one seed per key of ``keys`` with ``trainer`` (``init``, ``update``: a
    :class:`rbil_jax.learners.ppo.Trainer` built for one device) in one jitted ``vmap``, in
    chunks of ``chunk_updates`` updates, each seed stopping where ``train_chunked`` would stop
    it (``budget``'s rule after each chunk, or ``num_updates``). A seed that has stopped (or is
    ahead, after a resume) is frozen while the others go on. After each chunk each running
    seed's runner and metrics are written to its checkpoint (:func:`~rbil_jax.pipeline.
    training.save_run`, atomically); a seed whose checkpoint exists starts from it.

    Args:
      keys: one PRNG key (``uint32[2]``) per seed.
      checkpoints: one path (or ``None``) per seed.
      devices: the seed axis is sharded over these (default: ``jax.local_devices()``); the
        batch is padded to a multiple of their number with frozen copies of the first seed.

    Returns:
      One :class:`SeedRun` per key, in order.

    Raises:
      ValueError: ``keys`` and ``checkpoints`` of different lengths, no keys, or a checkpoint
        that does not match the trainer.
      FloatingPointError: a seed's loss or parameters were not finite.
    """
    if len(keys) != len(checkpoints) or not keys:
        raise ValueError(f"need one checkpoint per key and at least one key, got {len(keys)} "
                         f"keys and {len(checkpoints)} checkpoints")
    n_total = int(num_updates)
    chunk = max(1, min(chunk_updates, n_total))
    devices = list(jax.local_devices() if devices is None else devices)
    n = len(keys)
    n_pad = -n % len(devices)
    runner, metrics = _start(trainer, [*keys, *[keys[0]] * n_pad], [*checkpoints, *[None] * n_pad])
    runner = _shard(runner, devices)
    done = [int(u) for u in np.asarray(runner.update)]

    def reason(i: int) -> str | None:
        if i >= n:
            return "padding"
        if done[i] >= n_total:
            return "budget"
        if budget is None or not metrics[i]:
            return None
        return budget.stop(concat(metrics[i])["goal_success"], n_total)

    run = jax.jit(jax.vmap(lambda r, k: _scan(trainer, r, k), in_axes=(0, None)),
                  static_argnums=1)
    stops = [reason(i) for i in range(n + n_pad)]
    while any(s is None for s in stops):
        at = min(done[i] for i, s in enumerate(stops) if s is None)
        active = np.array([s is None and d == at for s, d in zip(stops, done, strict=True)])
        k = min(chunk, n_total - at)
        new, m = run(runner, k)
        runner = _where(active, new, runner)
        host_m = {key: np.asarray(v) for key, v in jax.device_get(m).items()}
        host_r = jax.device_get(runner) if any(c is not None for c in checkpoints) else None
        for i in np.flatnonzero(active):
            mi = {key: v[i] for key, v in host_m.items()}
            check_finite(mi)
            metrics[i].append(mi)
            done[i] += k
            if checkpoints[i] is not None:
                save_run(checkpoints[i], jax.tree.map(lambda x, i=i: x[i], host_r),
                         concat(metrics[i]))
            stops[i] = reason(i)
        if progress is not None:
            progress(_line(label, done[:n], n_total, [stops[i] for i in range(n)]))
    return [SeedRun(concat(metrics[i]), stops[i], done[i]) for i in range(n)]


def _scan(trainer: Any, runner: Any, n: int):
    return jax.lax.scan(lambda r, _: trainer.update(r), runner, None, length=n)


def _start(trainer: Any, keys: list, checkpoints: list) -> tuple[Any, list[list[dict]]]:
    """The stacked runners (a fresh ``init`` per key, or its checkpoint) and the metrics so far
    of each seed."""
    fresh = jax.device_get(jax.jit(jax.vmap(trainer.init))(jnp.stack(
        [jnp.asarray(k, jnp.uint32) for k in keys])))
    runners, metrics = [], []
    for i, path in enumerate(checkpoints):
        r = jax.tree.map(lambda x, i=i: x[i], fresh)
        if path is not None and Path(path).exists():
            r, saved = load_run(path, r)
            metrics.append([saved])
        else:
            metrics.append([])
        runners.append(jax.device_get(r))
    return jax.tree.map(lambda *xs: jnp.stack(xs), *runners), metrics


def _shard(tree: Any, devices: list) -> Any:
    """``tree`` with its leading (seed) axis sharded over ``devices`` (as is, for one)."""
    if len(devices) < 2:
        return tree
    mesh = jax.sharding.Mesh(np.array(devices), ("seeds",))
    return jax.device_put(tree, jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec(
        "seeds")))


def _where(active: np.ndarray, new: Any, old: Any) -> Any:
    """Per seed (leading axis): ``new`` where ``active``, else ``old``."""
    def pick(a, b):
        return jnp.where(jnp.asarray(active).reshape((-1,) + (1,) * (a.ndim - 1)), a, b)

    return jax.tree.map(pick, new, old)


def _line(label: str, done: list[int], total: int, stops: list[str | None]) -> str:
    running = sum(s is None for s in stops)
    return (f"  {label} {len(done)} seeds in one vmap: updates {min(done)}-{max(done)}/{total}, "
            f"{running} running")

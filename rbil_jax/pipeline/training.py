"""A learner's training in chunks of updates, checkpointed after each chunk and resumable, and
the rule that stops it once success stops rising (:class:`Budget`), with fresh episodes of the
policy it would return played before a stop at the target (:class:`TargetCheck`)."""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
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

    def stop(self, success: np.ndarray, n_total: int, reach: bool = True) -> str | None:
        """Why to stop after the updates of ``success`` (``float[n]``, NaN where no episode
        ended), or ``None``: ``"target"`` (not with ``reach`` false: the rules but the
        target's), ``"plateau"``, or ``"budget"`` at ``n_total``."""
        n = len(success)
        if n >= n_total:
            return "budget"
        w = max(5, round(self.window * n_total))
        if n < w:
            return None
        means = _windowed(np.asarray(success, np.float64), w)
        if reach and means[-1] >= self.target:
            return "target"
        ref, last = means[0], 0  # the level of the last gain, and where it was reached
        for i, m in enumerate(means):
            if m >= ref + self.min_delta:
                ref, last = m, i
        seen = means.max() >= self.min_delta
        if seen and len(means) - 1 - last >= max(1, round(self.patience * n_total)):
            return "plateau"
        return None


#: the per-update metric that holds a :class:`TargetCheck`'s success (NaN where none ran)
CHECK = "target_check"


@dataclasses.dataclass(frozen=True)
class TargetCheck:
    """Fresh episodes of the policy a run would return, played before it stops at the target.

    The budget's training success is that of the policies that played each rollout, before
    their updates; the policy returned is the one after the last update, which no rollout
    played, and PPO's iterates can differ by several points of success from one update to
    the next. So a ``"target"`` stop stands only where this check's success of the returned
    policy also reaches the target; else training goes on (the plateau rule and the maximum
    still stop it).

    Attributes:
      play: ``play(policy, key) -> float``, the success rate of fresh episodes of the policy
        (by the bolt's own DFA: the one its training reward comes from).
      key: the run's check key; the check after update ``u`` plays with
        ``jax.random.fold_in(key, u)``, so a resumed run checks as the run it resumes.
    """

    play: Callable[[Any, jax.Array], float]
    key: jax.Array

    def success(self, policy: Any, update: int) -> float:
        return float(self.play(policy, jax.random.fold_in(self.key, update)))


def check_success(policy: Callable[[], Any], chunks: list[dict[str, np.ndarray]], done: int,
                  check: TargetCheck) -> float:
    """``check``'s success of ``policy()`` (the params the run would return after ``done``
    updates): the one in the last row of ``chunks``' :data:`CHECK` column where it holds one
    (a resumed run's), else a new one, written there."""
    col = chunks[-1][CHECK]
    if not np.isfinite(col[-1]):
        col = np.array(col, np.float32)  # a copy: a loaded checkpoint's arrays may be read-only
        col[-1] = check.success(policy(), done)
        chunks[-1][CHECK] = col
    return float(col[-1])


def with_check_column(chunk: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """``chunk`` with a :data:`CHECK` column (NaN: no check ran) where it has none."""
    if CHECK in chunk:
        return chunk
    n = len(np.atleast_1d(chunk["env_steps"]))
    return {**chunk, CHECK: np.full(n, np.nan, np.float32)}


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
    check: TargetCheck | None = None,
) -> tuple[Any, dict[str, np.ndarray], str]:
    """Run up to ``num_updates`` updates of a learner's ``trainer`` (``init``, ``update``,
    ``policy``: :class:`rbil_jax.learners.ppo.Trainer`'s fields) in chunks of
    ``chunk_updates``, checkpointing the runner and the metrics so far after each chunk (one
    msgpack file, written atomically) and resuming from ``checkpoint`` when it exists. With a
    ``budget``, stop after the first chunk its rule says to (:meth:`Budget.stop`), a stop at
    the target only where ``check`` confirms it (:class:`TargetCheck`; its success is kept in
    the metrics' :data:`CHECK` column, NaN on the updates it did not follow). After each
    chunk the :class:`~rbil_jax.pipeline.monitor.Monitor` ``monitor`` gets the chunk's
    per-update metrics (as stage ``label``), the progress so far and the check's outcome.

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
        metrics = [with_check_column(saved) if check is not None else saved]
    done, t0 = int(runner.update), time.perf_counter()
    say = monitor.note if monitor is not None else None
    runner, why = next_reason(trainer, runner, metrics, done, n_total, budget, check, say)
    while why is None:
        n = min(chunk, run_end(trainer, runner, n_total) - done)
        runner, m = run(runner, n)
        m = {k: np.asarray(v) for k, v in jax.device_get(m).items()}
        m = with_check_column(m) if check is not None else m
        check_finite(m)
        metrics.append(m)
        done += n
        runner, why = next_reason(trainer, runner, metrics, done, n_total, budget, check, say)
        if checkpoint is not None:  # after the rule: the runner and its check are saved
            save_run(checkpoint, runner, concat(metrics))
        if monitor is not None:
            monitor.metrics(label, m)
            steps = int(m["env_steps"][-1])
            monitor.advance(steps, success=float(m["goal_success"][-1]),
                            ret=float(m["episode_return"][-1]),
                            steps_per_s=float(steps / max(time.perf_counter() - t0, 1e-9)))
    return trainer.policy(runner), concat(metrics), why


def stop_reason(chunks: list[dict[str, np.ndarray]], done: int, n_total: int,
                budget: Budget | None, polish_from: int | None = None,
                polish_updates: int = 0, reach: bool = True) -> str | None:
    """Why training stops after ``done`` of ``n_total`` updates whose metrics are ``chunks``
    (``"budget"`` at ``n_total``, else ``budget``'s rule: :meth:`Budget.stop`), or ``None``
    to go on.

    A run whose polishing phase began at update ``polish_from`` (of ``polish_updates``
    updates) ends when the phase does (``"plateau"`` if that is before ``n_total``: the
    phase was started by the plateau rule) or on reaching the target; the plateau rule does
    not stop a polish. With ``reach`` false the target does not stop it (:meth:`Budget.stop`)."""
    end = n_total if polish_from is None else min(n_total, polish_from + polish_updates)
    if done >= end:
        return "budget" if end >= n_total else "plateau"
    if budget is None or not chunks:
        return None
    why = budget.stop(concat(chunks)["goal_success"], n_total, reach)
    return None if why == "plateau" and polish_from is not None else why


def run_end(trainer: Any, runner: Any, n_total: int) -> int:
    """The update at which a run ends at the latest: ``n_total``, or the end of a polishing
    phase begun early (:func:`next_reason`)."""
    start = trainer.polish_from(runner) if getattr(trainer, "polish", None) else None
    return n_total if start is None else min(n_total, start + trainer.polish_updates)


def next_reason(trainer: Any, runner: Any, chunks: list[dict[str, np.ndarray]], done: int,
                n_total: int, budget: Budget | None, check: TargetCheck | None = None,
                say: Callable[[str], None] | None = None) -> tuple[Any, str | None]:
    """``(runner, why)``: :func:`stop_reason` for one runner (no seed axis), except that a
    ``"target"`` stop stands only where ``check`` confirms it (:func:`check_success`, its
    outcome told to ``say``; else the other rules decide), and that where the plateau rule
    would stop a trainer that has a polishing phase not yet begun (``trainer.polish``), the
    phase starts now instead (the returned runner) and training goes on."""
    can = getattr(trainer, "polish", None) is not None
    start = trainer.polish_from(runner) if can else None
    rule = (chunks, done, n_total, budget, start, trainer.polish_updates if can else 0)
    why = stop_reason(*rule)
    if why == "target" and check is not None:
        success = check_success(lambda: trainer.policy(runner), chunks, done, check)
        if success < budget.target:
            why = stop_reason(*rule, reach=False)
        if say is not None:
            verdict = "stop" if why == "target" else "the target does not stop it"
            say(f"target check after {int(chunks[-1]['env_steps'][-1]):,} env steps: fresh "
                f"episodes of the current policy succeed {success:.3f} (target "
                f"{budget.target}): {verdict}")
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


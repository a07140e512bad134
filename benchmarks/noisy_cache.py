"""The noisy-learning benchmark's trace sets: the pipeline's own expert episodes, cached as JSON.

For one game and seed, :func:`collected` runs the pipeline's stages 1-2 as ``rbil run GAME``
does (the game's default config: :func:`rbil_jax.pipeline.stages.train_expert` with key 0 of
the run's six, :func:`~rbil_jax.pipeline.stages.collect_traces` with key 2, the held-out
random play with key 3) and stores the episodes' symbols, the held-out alphabet and the
expert's figures in ``<cache>/<game>_<seed>[_quick].json``, so reruns do not retrain experts;
an entry records the digest of the config that collected it, and one collected under other
defaults (a game's changed since) is collected again.
:func:`episodes_of` turns a cached entry back into the pipeline's
:class:`~rbil_jax.pipeline.rollout.Episodes`.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np

#: bumped when the cached format or what produces it changes (older files are recollected)
CACHE_VERSION = 1


def config(game: str, seed: int, quick: bool, **fields: Any) -> Any:
    """The game's default :class:`~rbil_jax.pipeline.ImitationConfig` for ``seed`` (quick
    budgets with ``quick``), with ``fields`` on top."""
    from rbil_jax.pipeline.run import resolve_config

    return resolve_config(game, {"seed": int(seed), "quick": bool(quick), **fields})


def _symbols(fluents: np.ndarray, lengths: np.ndarray) -> list[list[int]]:
    """``bool[N, T, k]`` episodes -> per episode its first ``lengths[i]`` steps as ints
    (bit ``j`` is fluent ``j``)."""
    weights = (1 << np.arange(fluents.shape[2])).astype(np.int64)
    packed = fluents.astype(np.int64) @ weights
    return [packed[i, : int(n)].tolist() for i, n in enumerate(lengths)]


def episodes_of(entry: dict[str, Any]) -> Any:
    """The cached episodes as :class:`~rbil_jax.pipeline.rollout.Episodes` (``bool[N, T, k]``
    with ``T`` the longest episode, ``returns`` zeros)."""
    from rbil_jax.pipeline.rollout import Episodes

    words, k = entry["symbols"], len(entry["fluents"])
    lengths = np.array([len(w) for w in words], np.int32)
    t = max(int(lengths.max(initial=0)), 1)
    packed = np.zeros((len(words), t), np.int64)
    for i, w in enumerate(words):
        packed[i, : len(w)] = w
    fluents = (packed[:, :, None] >> np.arange(k)) & 1
    return Episodes(fluents.astype(bool), lengths, np.zeros(len(words), np.float32))


def collect(game: str, seed: int, quick: bool) -> dict[str, Any]:
    """Stages 1-2 of ``rbil run GAME --seed SEED`` and the held-out alphabet: a JSON entry."""
    import jax

    from rbil_jax.pipeline import stages

    cfg = config(game, seed, quick)
    task, true = stages.true_task(cfg)
    keys = jax.random.split(jax.random.PRNGKey(cfg.seed), 6)
    t0 = time.perf_counter()
    expert = stages.train_expert(cfg, true, keys[0])
    ev = stages.verdict(cfg, expert, true, keys[1])
    t1 = time.perf_counter()
    col = stages.collect_traces(cfg, expert, true, keys[2])
    t2 = time.perf_counter()
    held = stages.heldout_traces(cfg, true, keys[3])
    ep = col.episodes
    return {
        "version": CACHE_VERSION, "config": cfg.digest(), "game": game, "seed": int(seed),
        "quick": bool(quick), "task": task.name, "fluents": list(col.traces.fluents),
        "symbols": _symbols(np.asarray(ep.fluents), np.asarray(ep.lengths)),
        "heldout_alphabet": sorted(int(s) for s in held.alphabet()),
        "stats": col.stats, "expert_env_steps": int(expert.env_steps),
        "expert_stop_reason": expert.stop_reason,
        "expert_success": float(ev["success_rate"]),
        "expert_s": t1 - t0, "collect_s": t2 - t1,
    }


def collected(game: str, seed: int, quick: bool, cache: Path) -> dict[str, Any]:
    """The cached entry of ``game`` / ``seed`` in ``cache``, collected (and written) first
    when absent, of an older :data:`CACHE_VERSION` or of another config than the game's
    default now (its ``config`` digest)."""
    from rbil_jax.io import atomic_write_json, read_json

    path = Path(cache) / f"{game}_{int(seed)}{'_quick' if quick else ''}.json"
    if path.exists():
        entry = read_json(path)
        current = config(game, seed, quick).digest()
        if entry.get("version") == CACHE_VERSION and entry.get("config") == current:
            return entry
    entry = collect(game, seed, quick)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_json(path, entry, indent=None)
    return entry


if __name__ == "__main__":  # python -m benchmarks.noisy_cache CACHE GAME SEED [SEED ...]
    import sys

    for s in sys.argv[3:]:
        t = time.perf_counter()
        e = collected(sys.argv[2], int(s), False, Path(sys.argv[1]))
        print(sys.argv[2], s, e["stats"], f"{time.perf_counter() - t:.0f} s", flush=True)

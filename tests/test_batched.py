"""Seeds vmapped inside a stage (rbil_jax.pipeline.batched): each seed of a batch stops where
its own budget stops it, exactly as ``train_chunked`` would stop it alone, frozen meanwhile; a
killed batch resumes to the same result; the seed axis is sharded over the devices (two forced
host devices, in a subprocess); and a sweep with ``batch_seeds`` trains its cells' stages in
batches and writes what their own runs would (checkpoints, metrics), reports included.

The exactness tests use a toy trainer of integer arithmetic, so a vmapped run is bit-identical
to a single one; a real learner's vmapped run differs at float rounding.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rbil_jax.pipeline import batched
from rbil_jax.pipeline import sweep as sw
from rbil_jax.pipeline.training import Budget, train_chunked

ROOT = Path(__file__).resolve().parents[1]


class Runner(NamedTuple):
    update: jax.Array
    level: jax.Array  # success rises by `rate` per update, up to `cap`
    rate: jax.Array
    cap: jax.Array


class ToyTrainer(NamedTuple):
    """A trainer whose goal success climbs at a rate (0, 0.05, 0.1 or 0.2) up to a cap (0.5 or
    1), both drawn from its key: it reaches the target, plateaus, or never succeeds."""

    @staticmethod
    def init(key: jax.Array) -> Runner:
        k1, k2 = jax.random.split(key)
        rate = jnp.asarray([0.0, 0.05, 0.1, 0.2])[jax.random.randint(k1, (), 0, 4)]
        cap = jnp.where(jax.random.bernoulli(k2), 1.0, 0.5)
        return Runner(jnp.int32(0), jnp.float32(0.0), rate, cap)

    @staticmethod
    def update(r: Runner):
        level = jnp.minimum(r.level + r.rate, r.cap)
        m = {"goal_success": level, "env_steps": (r.update + 1) * 100,
             "episode_return": level * 10, "nonfinite": jnp.bool_(False)}
        return Runner(r.update + 1, level, r.rate, r.cap), m

    @staticmethod
    def policy(r: Runner) -> jax.Array:
        return r.level


BUDGET = Budget(target=0.97, window=0.05, patience=0.3)


def test_a_stray_success_does_not_start_the_plateau_clock():
    """A run at 0 but for one lucky episode (a windowed mean under ``min_delta``) has not
    succeeded yet: it trains on to the maximum; one that reached ``min_delta`` and stalled
    there stops on the plateau rule."""
    n_total, n = 100, 60  # window 5 updates, patience 30
    stray = np.zeros(n)
    stray[3] = 0.02  # one success in 50 episodes of one update: a window mean of 0.004
    assert BUDGET.stop(stray, n_total) is None
    stalled = np.zeros(n)
    stalled[:10] = 0.05  # a window mean of 0.05, then no gain for 50 updates
    assert BUDGET.stop(stalled, n_total) == "plateau"


def alone(key: jax.Array, n: int = 60, chunk: int = 4):
    runner_params, metrics, reason = train_chunked(ToyTrainer(), n, key, chunk_updates=chunk,
                                                   budget=BUDGET)
    return float(runner_params), metrics, reason


def keys(n: int) -> jax.Array:
    return jax.random.split(jax.random.PRNGKey(0), n)


def test_each_seed_stops_where_it_would_alone_and_is_frozen_meanwhile():
    ks = keys(8)
    runs = batched.train_seeds(ToyTrainer(), 60, ks, chunk_updates=4, budget=BUDGET)
    reasons = set()
    for k, run in zip(ks, runs, strict=True):
        level, metrics, reason = alone(k)
        assert run.reason == reason
        assert float(run.runner.level) == level  # frozen at its stop, not trained on
        assert int(run.runner.update) == len(metrics["env_steps"])
        assert metrics.keys() == run.metrics.keys()
        for name in metrics:
            np.testing.assert_array_equal(run.metrics[name], metrics[name])
        reasons.add(reason)
    assert reasons == {"target", "plateau", "budget"}  # the seeds stopped at different updates
    assert len({len(r.metrics["env_steps"]) for r in runs}) > 1


class PolishRunner(NamedTuple):
    toy: Runner
    polish_at: jax.Array  # the update its polishing phase began at; -1 before

    @property
    def update(self) -> jax.Array:
        return self.toy.update


class PolishingToyTrainer(NamedTuple):
    """The toy trainer with a polishing phase of 10 updates: from its start, success climbs at
    ``polish_rate`` up to 1."""

    polish_rate: float
    polish_updates: int = 10

    def init(self, key: jax.Array) -> PolishRunner:
        return PolishRunner(ToyTrainer.init(key), jnp.int32(-1))

    def update(self, r: PolishRunner):
        toy, m = ToyTrainer.update(r.toy)
        return PolishRunner(toy, r.polish_at), m

    def policy(self, r: PolishRunner) -> jax.Array:
        return r.toy.level

    def polish(self, r: PolishRunner) -> PolishRunner:
        toy = r.toy._replace(rate=jnp.float32(self.polish_rate), cap=jnp.float32(1.0))
        return PolishRunner(toy, r.toy.update)

    def polish_from(self, r: PolishRunner) -> int | None:
        return None if int(r.polish_at) < 0 else int(r.polish_at)


@pytest.mark.parametrize("rate, ends", [(0.0, "plateau"), (0.02, "plateau"), (0.2, "target")])
def test_a_plateau_starts_the_polish_which_runs_to_its_end_or_the_target(rate, ends):
    """Where the plateau rule stops the toy at update u, a trainer with a polish starts it
    there instead: the run ends at u + 10 (the plateau rule does not stop a polish, even one
    without any gain) or earlier at the target; a batch stops each seed as it would alone."""
    ks, trainer = keys(8), PolishingToyTrainer(rate)
    runs = batched.train_seeds(trainer, 60, ks, chunk_updates=4, budget=BUDGET)
    polished = 0
    for k, run in zip(ks, runs, strict=True):
        _, plain, plain_reason = alone(k)
        level, metrics, reason = train_chunked(trainer, 60, k, chunk_updates=4, budget=BUDGET)
        assert run.reason == reason and float(run.runner.toy.level) == float(level)
        np.testing.assert_array_equal(run.metrics["goal_success"], metrics["goal_success"])
        if plain_reason != "plateau":  # no plateau, no polish: the same run as the plain toy
            assert reason == plain_reason and int(run.runner.polish_at) == -1
            np.testing.assert_array_equal(metrics["goal_success"], plain["goal_success"])
            continue
        polished += 1
        u = len(plain["env_steps"])
        assert int(run.runner.polish_at) == u and reason == ends
        n = len(metrics["env_steps"])
        assert n == u + 10 if ends == "plateau" else u < n < u + 10
        np.testing.assert_array_equal(metrics["goal_success"][:u], plain["goal_success"])
        np.testing.assert_allclose(np.diff(metrics["goal_success"][u - 1:]),
                                   np.minimum(rate, 1.0 - metrics["goal_success"][u - 1:-1]),
                                   atol=1e-6)
    assert polished >= 2


def test_a_killed_batch_resumes_to_the_same_result(tmp_path):
    ks, ckpt = keys(4), tmp_path / "batch.msgpack"
    whole = batched.train_seeds(ToyTrainer(), 60, ks, chunk_updates=4, budget=BUDGET)
    lines = []

    def kill_after_two(line):
        lines.append(line)
        if len(lines) == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        batched.train_seeds(ToyTrainer(), 60, ks, ckpt, 4, BUDGET, kill_after_two)
    assert ckpt.exists()
    resumed = batched.train_seeds(ToyTrainer(), 60, ks, ckpt, 4, BUDGET)
    for a, b in zip(whole, resumed, strict=True):
        assert a.reason == b.reason and float(a.runner.level) == float(b.runner.level)
        np.testing.assert_array_equal(a.metrics["goal_success"], b.metrics["goal_success"])


def test_a_batch_checkpoint_of_another_batch_is_refused(tmp_path):
    ckpt = tmp_path / "batch.msgpack"
    batched.train_seeds(ToyTrainer(), 8, keys(3), ckpt, 4, None, None)  # no budget: all 8
    with pytest.raises(ValueError, match="does not match"):
        batched.train_seeds(ToyTrainer(), 8, keys(2), ckpt, 4, None)
    ckpt.write_bytes(b"\x00garbage")
    with pytest.raises(ValueError, match="batch checkpoint"):
        batched.train_seeds(ToyTrainer(), 8, keys(3), ckpt, 4, None)


SHARDED = textwrap.dedent("""
    import json, jax
    import test_batched as t
    from rbil_jax.pipeline import batched
    sharding, padded = batched.seed_sharding(3)
    runs = batched.train_seeds(t.ToyTrainer(), 60, t.keys(3), chunk_updates=4, budget=t.BUDGET)
    print("RESULT " + json.dumps({"devices": len(jax.local_devices()),
                                  "sharded_over": len(sharding.device_set), "padded": padded,
                                  "levels": [float(r.runner.level) for r in runs],
                                  "reasons": [r.reason for r in runs]}))
""")


def test_the_seed_axis_is_sharded_over_two_host_devices():
    env = {**os.environ, "JAX_PLATFORMS": "cpu",
           "XLA_FLAGS": "--xla_force_host_platform_device_count=2",
           "PYTHONPATH": os.pathsep.join([str(ROOT), str(ROOT / "tests")])}
    out = subprocess.run([sys.executable, "-c", SHARDED], env=env, capture_output=True,
                         text=True, timeout=180)
    assert out.returncode == 0, out.stderr[-3000:]
    got = json.loads(out.stdout.split("RESULT ", 1)[1])
    assert got["devices"] == got["sharded_over"] == 2 and got["padded"] == 4  # 3 seeds, padded
    want = [alone(k) for k in keys(3)]
    assert got["levels"] == [w[0] for w in want] and got["reasons"] == [w[2] for w in want]


# --------------------------------------------------------------------------------------------
# a sweep's batches
# --------------------------------------------------------------------------------------------

LINE = {"quick": True, "algorithm": "rpni", "chunk_updates": 2, "eval_episodes": 32}


def _figures(report: dict, role: str) -> tuple:
    e = report[role]
    return (e["env_steps"], e["stop_reason"], len(e["curve"]["env_steps"]))


def test_a_batched_sweep_trains_its_stages_together(line_game, tmp_path, monkeypatch):
    single = sw.sweep(line_game, None, "0-1", out_dir=tmp_path / "single", config=LINE)
    assert not single.data["batches"]
    calls = []
    real = batched.train_seeds

    def spy(trainer, n, ks, *a, **k):
        calls.append(len(ks))
        return real(trainer, n, ks, *a, **k)

    monkeypatch.setattr(batched, "train_seeds", spy)
    res = sw.sweep(line_game, None, "0-1", out_dir=tmp_path / "b", config=LINE, batch_seeds=2)
    roles = [(b["role"], b["seeds"]) for b in res.data["batches"]]
    assert roles[0] == ("expert", [0, 1]) and calls == [2] * len(roles)
    assert res.data["batch_seeds"] == 2
    for row in res.rows:
        cell = tmp_path / "b" / row["dir"]
        report = json.loads((cell / "report.json").read_text())
        assert (cell / "checkpoints" / "expert.msgpack").exists()
        stages = {json.loads(line)["stage"] for line in (cell / "metrics.jsonl").open()}
        assert {"expert", "learner"} <= stages
        alone_report = json.loads((tmp_path / "single" / row["dir"] / "report.json").read_text())
        for role in ("expert", "learner"):  # the same budget decisions as the cell alone
            assert _figures(report, role) == _figures(alone_report, role)
    assert not list((tmp_path / "b").rglob(".batches/*.msgpack"))  # dropped once written
    assert "Trained with seeds vmapped" in (tmp_path / "b" / "sweep.md").read_text()


def test_which_cells_form_batches(line_game, tmp_path):
    plan = sw.prepare(line_game, None, "0-4", out_dir=tmp_path, config=LINE, batch_seeds=2)
    cells, dfa = plan.cells, sw.get_game(line_game).task(None).dfa()

    def seeds(members):
        return [b.seeds for b in sw._batches(plan, "learner", members, dfa)]

    assert seeds(cells) == [[0, 1], [2, 3]]  # a batch of one (seed 4) is left to its run
    own = tmp_path / cells[0].name / "checkpoints" / "learner.msgpack"
    own.parent.mkdir(parents=True)
    own.write_bytes(b"")  # seed 0 was killed in a run of its own: it resumes alone
    assert seeds(cells) == [[1, 2], [3, 4]] and seeds(cells[:2]) == []  # seed 1 alone: none
    killed = batched.batch_file(tmp_path / cells[0].task, "learner",
                                [c.config for c in cells[:2]], dfa)
    killed.parent.mkdir(parents=True)
    killed.write_bytes(b"")  # a killed batch of seeds 0-1: resumed whole, seed 0 included
    assert seeds(cells) == [[0, 1], [2, 3]]


def test_a_sweep_killed_inside_a_batch_resumes_it(line_game, tmp_path, monkeypatch):
    cfg = {**LINE, "chunk_updates": 1}
    whole = sw.sweep(line_game, None, "0-1", out_dir=tmp_path / "whole", config=cfg,
                     bolt="true", batch_seeds=2)
    real, lines = batched.train_seeds, []

    def killed(trainer, n, ks, ckpt, chunk, budget, progress, checks):
        def say(line):
            lines.append(line)
            if len(lines) == 2:
                raise KeyboardInterrupt
        return real(trainer, n, ks, ckpt, chunk, budget, say, checks)

    monkeypatch.setattr(batched, "train_seeds", killed)
    with pytest.raises(KeyboardInterrupt):
        sw.sweep(line_game, None, "0-1", out_dir=tmp_path / "k", config=cfg, bolt="true",
                 batch_seeds=2)
    assert len(list((tmp_path / "k").rglob(".batches/learner-*.msgpack"))) == 1
    monkeypatch.setattr(batched, "train_seeds", real)
    again = sw.sweep(line_game, None, "0-1", out_dir=tmp_path / "k", config=cfg, bolt="true",
                     batch_seeds=2)
    for a, b in zip(whole.rows, again.rows, strict=True):
        assert {k: v for k, v in a.items() if k != "wall_s"} == \
            {k: v for k, v in b.items() if k != "wall_s"}


def test_batch_seeds_is_checked(line_game, tmp_path):
    for bad in (0, -1, 1.5, True, "2"):
        with pytest.raises(ValueError, match="batch_seeds"):
            sw.prepare(line_game, None, "0-1", out_dir=tmp_path, batch_seeds=bad)
    assert not any(tmp_path.iterdir())

"""The target check (rbil_jax.pipeline.training.TargetCheck): a stop at the target stands only
where fresh episodes of the policy training would return reach it too. Checked on a toy trainer
whose training success reads the target before its returned policy does: training goes on past
a failed check, the checks' successes are kept in the metrics (and reused, not replayed, by a
resumed run), a batch of seeds checks each seed as its own run would, and the pipeline's check
plays the agent's bolted env."""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rbil_jax.pipeline import batched, stages
from rbil_jax.pipeline.config import ImitationConfig
from rbil_jax.pipeline.training import CHECK, Budget, TargetCheck, train_chunked

BUDGET = Budget(target=0.97, window=0.05, patience=0.3)  # 60 updates: a window of 5
U0 = 16  # the chunked run's first stop at the target, without a check (chunks of 4)


class Runner(NamedTuple):
    update: jax.Array
    level: jax.Array


class Climber(NamedTuple):
    """Training success rises by 0.1 an update to 1; the policy it returns is its update."""

    @staticmethod
    def init(key: jax.Array) -> Runner:
        return Runner(jnp.int32(0), jnp.float32(0.0))

    @staticmethod
    def update(r: Runner):
        level = jnp.minimum(r.level + 0.1, 1.0)
        m = {"goal_success": level, "env_steps": (r.update + 1) * 100,
             "episode_return": level, "nonfinite": jnp.bool_(False)}
        return Runner(r.update + 1, level), m

    @staticmethod
    def policy(r: Runner) -> jax.Array:
        return r.update


class Played:
    """A check's ``play``: fresh episodes succeed 0.9 until update ``U0 + 8``, then 1; it
    records the updates and keys it was called with."""

    def __init__(self):
        self.calls: list[tuple[int, tuple[int, ...]]] = []

    def __call__(self, policy, key) -> float:
        u = int(policy)
        self.calls.append((u, tuple(np.asarray(jax.random.key_data(key)
                                               if jnp.issubdtype(key.dtype, jax.dtypes.prng_key)
                                               else key).ravel().tolist())))
        return 1.0 if u >= U0 + 8 else 0.9


KEY = jax.random.PRNGKey(3)


def run(check=None, n=60, ckpt=None, monitor=None):
    return train_chunked(Climber(), n, KEY, ckpt, chunk_updates=4, monitor=monitor,
                         budget=BUDGET, check=check)


def test_a_failed_check_trains_on_until_one_passes():
    _, plain, why = run()
    assert why == "target" and len(plain["env_steps"]) == U0  # the window's mean >= 0.97
    assert CHECK not in plain  # no check, no column: the metrics train(key) gives
    play = Played()
    _, metrics, why = run(TargetCheck(play, KEY))
    checked = [u for u, _ in play.calls]
    assert why == "target" and checked == [U0, U0 + 4, U0 + 8]  # each chunk's end, to a pass
    assert len(metrics["env_steps"]) == U0 + 8
    col = metrics[CHECK]
    rows = np.flatnonzero(np.isfinite(col))
    np.testing.assert_array_equal(rows + 1, checked)  # the row of the update it followed
    np.testing.assert_allclose(col[rows], [0.9, 0.9, 1.0])
    np.testing.assert_array_equal(metrics["goal_success"][:U0], plain["goal_success"])


def test_each_check_plays_its_own_key_and_the_same_update_the_same_key():
    a, b = Played(), Played()
    run(TargetCheck(a, KEY))
    run(TargetCheck(b, KEY))
    assert a.calls == b.calls
    assert len({k for _, k in a.calls}) == len(a.calls)  # fold_in(key, update): all differ


def test_a_check_that_never_passes_leaves_the_other_rules_to_stop():
    _, metrics, why = run(TargetCheck(lambda p, k: 0.5, KEY))
    assert why == "plateau"  # the window sits at 1.0: no gain for 30% of the updates
    assert np.isfinite(metrics[CHECK]).sum() > 1


class Killer:
    """A monitor that interrupts the run after the chunk whose check ran ``after`` times."""

    def __init__(self, after: int):
        self.after, self.notes = after, []

    def metrics(self, label, m):
        pass

    def note(self, text):
        self.notes.append(text)

    def advance(self, steps, **figures):
        if len(self.notes) == self.after:
            raise KeyboardInterrupt


def test_a_resumed_run_reuses_the_checks_it_saved(tmp_path):
    whole_play = Played()
    _, whole, why = run(TargetCheck(whole_play, KEY))
    ckpt, first = tmp_path / "run.msgpack", Played()
    killer = Killer(after=2)
    with pytest.raises(KeyboardInterrupt):
        run(TargetCheck(first, KEY), ckpt=ckpt, monitor=killer)
    assert [u for u, _ in first.calls] == [U0, U0 + 4]
    assert "does not stop it" in killer.notes[0] and "0.900" in killer.notes[0]
    second = Played()
    _, resumed, why2 = run(TargetCheck(second, KEY), ckpt=ckpt)
    assert [u for u, _ in second.calls] == [U0 + 8]  # the first two read from the checkpoint
    assert why2 == why
    for k in whole:
        np.testing.assert_array_equal(resumed[k], whole[k])


def test_a_batch_checks_each_seed_as_its_own_run_would():
    ks = jax.random.split(KEY, 3)
    play = Played()
    checks = [TargetCheck(play, jax.random.fold_in(k, 1)) for k in ks]
    runs = batched.train_seeds(Climber(), 60, ks, chunk_updates=4, budget=BUDGET,
                               checks=checks)
    batch_calls = list(play.calls)
    for k, r, c in zip(ks, runs, checks, strict=True):
        alone = Played()
        _, metrics, why = train_chunked(Climber(), 60, k, chunk_updates=4, budget=BUDGET,
                                        check=dataclasses.replace(c, play=alone))
        assert r.reason == why == "target"
        for name in metrics:
            np.testing.assert_array_equal(r.metrics[name], metrics[name])
        assert all(call in batch_calls for call in alone.calls)


def test_target_check_episodes_is_validated_and_capped():
    with pytest.raises(ValueError, match="target_check_episodes"):
        ImitationConfig(game="sapientino", target_check_episodes=-1)
    assert ImitationConfig(game="sapientino", quick=True).target_check_episodes == 64
    assert ImitationConfig(game="sapientino").target_check_episodes == 500


def test_the_pipeline_check_plays_the_agents_bolted_env():
    """stages.target_check: ``n`` fresh episodes of the agent's sampled actions judged by its
    bolt's DFA; the same key, the same figure; none with 0 episodes."""
    from rbil_jax.pipeline import rollout as ro

    cfg = ImitationConfig(game="sapientino", quick=True, target_check_episodes=48)
    _, dfa = stages.true_task(cfg)
    b = stages.bolted_trainer(cfg, "expert", dfa)
    key = jax.random.PRNGKey(0)
    check = stages.target_check(cfg, b, dfa, key)
    policy = b.trainer.policy(jax.jit(b.trainer.init)(key))
    k = jax.random.PRNGKey(5)
    got = check.play(policy, k)
    eps = ro.rollout(b.benv, b.params, b.trainer.actor(policy, False), k, 48)
    assert got == pytest.approx(float(ro.judge(eps, dfa, b.benv.fluent_names).mean()))
    assert check.play(policy, k) == got
    assert stages.target_check(dataclasses.replace(cfg, target_check_episodes=0), b, dfa,
                               key) is None


def test_budget_without_reach_never_stops_at_the_target():
    done = np.ones(20)
    assert BUDGET.stop(done, 100) == "target"
    assert BUDGET.stop(done, 100, reach=False) is None
    assert BUDGET.stop(np.ones(60), 100, reach=False) == "plateau"


def test_a_run_reports_its_checks(line_game, tmp_path):
    """The toy line game's expert reaches the target well before its budget: the stop follows
    a passed check, which the report's curve and metrics.jsonl hold on its update only."""
    import json

    from rbil_jax.pipeline import imitate

    cfg = {"algorithm": "rpni", "eval_episodes": 64, "n_episodes": 128, "heldout_episodes": 64,
           "refine_rounds": 0, "target_check_episodes": 100}
    report = imitate(line_game, cfg, out_dir=tmp_path / "run", progress=None)
    e = report["expert"]
    assert e["stop_reason"] == "target" and e["env_steps"] < e["max_env_steps"]
    checks = e["curve"][CHECK]
    assert len(checks) == len(e["curve"]["env_steps"])
    assert checks[-1] >= 0.97 and all(c is None or c < 0.97 for c in checks[:-1])
    rows = [json.loads(line) for line in (tmp_path / "run" / "metrics.jsonl").open()]
    logged = [r["values"][CHECK] for r in rows if r.get("stage") == "expert"
              and r["kind"] == "metrics"]
    assert logged == checks


def test_a_check_writes_into_a_read_only_column():
    """A checkpoint's arrays may come back read-only: the check's success is written into a
    copy that replaces the column."""
    from rbil_jax.pipeline.training import check_success

    col = np.full(3, np.nan, np.float32)
    col.setflags(write=False)
    chunk = {"env_steps": np.arange(3), CHECK: col}
    got = check_success(lambda: 7, [chunk], 3, TargetCheck(lambda p, k: 0.25, KEY))
    assert got == 0.25 and chunk[CHECK][-1] == 0.25 and np.isnan(col[-1])

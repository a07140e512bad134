"""The imitation pipeline: expert -> labelled fluent traces -> learned DFA -> learner -> verdict.

Per game (De Giacomo, Favorito, Iocchi, Patrizi, ICAPS 2020):

1. **expert**: PPO on variant A with the *true* task bolt;
2. **traces**: the expert rolled out in one jitted, vmapped call with exploration noise (an
   ``epsilon`` share of random actions, plus a ``random_share`` of random-policy episodes), each
   episode stopping when the true bolt accepts or fails; each episode projected onto the
   fluents (empty steps dropped) and labelled by the true DFA (whole episodes, or with
   ``prefixes`` every prefix too);
3. **dfa**: :func:`rbil_jax.learn_dfa` on those traces (the paper's configuration is
   ``algorithm="lstar", oracle="open"``);
4. **learner**: PPO on variant B with the **learned** DFA as bolt;
5. **verdict**: learner episodes judged by the **true** DFA, and the learned DFA compared with
   the true one (equivalence, held-out accuracy on traces of random variant-B play).

Each stage is a function of its inputs (``train_expert``, ``collect_traces``, ``learn``,
``train_learner``, ``verdict``), so a user can start from their own :class:`TraceSet` or DFA.
:func:`imitate` runs them all, writing artifacts atomically into ``out_dir`` and resuming from
them with ``resume=True``.
"""

from __future__ import annotations

import dataclasses
import hashlib
import importlib
import json
import platform
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from rbil_jax.automata.dfa import DFA, equivalent, stop_at_accept
from rbil_jax.automata.traces import TraceSet
from rbil_jax.io import atomic_write_bytes, atomic_write_json, atomic_write_text, read_json

ALGORITHMS = ("rpni", "edsm", "sat", "lstar")
ORACLES = ("open", "closed", "hybrid")
TRACE_STOPS = ("accept", "recover", "accept_or_fail")


# --------------------------------------------------------------------------------------------
# games
# --------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Game:
    """A game of the paper: expert variant A, learner variant B, the module with its TASKS."""

    name: str
    expert_env: str
    learner_env: str
    module: str
    #: the game's own defaults for :data:`LEARNING_DEFAULTS` fields (chosen from the
    #: configuration table of ``benchmarks/pipeline.py``; README and docs/continuous.md say why)
    defaults: dict = dataclasses.field(default_factory=dict)

    def tasks(self) -> dict[str, Any]:
        return importlib.import_module(self.module).TASKS

    def default_task(self) -> str:
        return importlib.import_module(self.module).DEFAULT_TASK

    def task_env_overrides(self, task: str) -> dict[str, Any]:
        """``make`` overrides a task needs (Minecraft's craft tasks: ``map="craft"``, the map
        whose items are their fluents); ``{}`` for the others."""
        maps = getattr(importlib.import_module(self.module), "TASK_MAPS", {})
        m = maps.get(task, "default")
        return {} if m == "default" else {"map": m}

    def task_learner_ppo(self, task: str) -> dict[str, Any]:
        """``PPOConfig`` overrides the learner of ``task`` needs on top of the variant-B preset
        (the module's ``TASK_LEARNER_PPO``, e.g. a longer budget for a longer task); ``{}``
        for most tasks."""
        table = getattr(importlib.import_module(self.module), "TASK_LEARNER_PPO", {})
        return dict(table.get(task, {}))


GAMES: dict[str, Game] = {
    g.name: g
    for g in (
        # every passive learner leaves sapientino a loophole after a wrong first beep (e.g.
        # "blue; green; blue" accepted: a robot learner finds it); L* with the closed oracle on
        # "recover" traces learns the task exactly up to acceptance (measured, 3 seeds)
        Game("sapientino", "sapientino-omni", "sapientino-diff", "rbil_jax.envs.sapientino",
             defaults={"algorithm": "lstar", "oracle": "closed", "trace_stop": "recover"}),
        Game("minecraft", "minecraft-teleport", "minecraft-diff", "rbil_jax.envs.minecraft"),
        Game("breakout", "breakout-bullets", "breakout-ball", "rbil_jax.envs.breakout"),
    )
}


# --------------------------------------------------------------------------------------------
# configuration
# --------------------------------------------------------------------------------------------

#: the defaults of the :class:`ImitationConfig` fields a game may choose (``Game.defaults``);
#: RPNI with prefix labelling on episodes that run on after a failure: on Minecraft the passive
#: learners are exact where L* with the closed oracle grows past 300 states
LEARNING_DEFAULTS = {"algorithm": "rpni", "oracle": "open", "trace_stop": "accept"}

#: learner kinds (``ImitationConfig.learner``)
LEARNERS = ("grid", "continuous")


@dataclasses.dataclass(frozen=True)
class ImitationConfig:
    """Everything that determines a run (with the seed, the same config gives the same report).

    Attributes:
      game: a key of :data:`GAMES`.
      task: a task name of the game (``None``: its default).
      seed: the run's seed (expert, traces, learner and evaluation keys derive from it).
      algorithm, oracle, passive: the DFA learner (see :func:`rbil_jax.learn_dfa`);
        ``algorithm``, ``oracle`` and ``trace_stop`` left ``None`` take the game's default
        (:attr:`Game.defaults`, else :data:`LEARNING_DEFAULTS`): RPNI with prefixes on
        episodes that run on after a failure, and for Sapientino L* with the closed oracle on
        ``"recover"`` episodes.
      prefixes: label every prefix of each episode too.
      n_episodes: expert episodes collected for traces.
      epsilon: share of random actions in the expert's episodes.
      random_share: share of episodes played by a uniformly random policy.
      goal_reward: the bolt's reward on acceptance (expert and learner).
      shaping: the bolt's shaping (``"progress"``, ``"potential"`` or ``"none"``; see
        :mod:`rbil_jax.bolt`), expert and learner.
      fail_reward: the bolt's reward on entering a rejecting sink.
      terminate_on: the training bolts' termination (``"accept"``: a failed episode runs on in
        the sink until the horizon, so failing is never a shortcut out of the step costs).
        Evaluation always stops at acceptance or failure.
      trace_stop: where the collected (and held-out) episodes stop: ``"accept"`` (default
        except Sapientino:
        at the goal or the horizon; they run on after a failure, so the
        negatives show what follows a wrong step: without them nothing in the data tells
        "green; blue" apart from "red; green; blue", RPNI merges the two and the learner takes
        the shortcut, measured), ``"recover"`` (as ``"accept"``, but the expert's bolt
        ignores a failing step (:func:`rbil_jax.automata.dfa.ignore_failures`), so after a
        wrong step the expert goes on with the task: the negatives then include "a wrong step,
        then the whole task", which tells a failure apart from an idle step; the labels are
        still the true DFA's) or ``"accept_or_fail"`` (also at the first failure).
      eval_episodes: learner episodes judged by the true DFA.
      heldout_episodes: random variant-B episodes for the learned DFA's held-out accuracy.
      expert_ppo, learner_ppo: ``PPOConfig`` field overrides on the env's preset
        (``learner_ppo`` also over the task's own, :func:`learner_overrides`).
      env_overrides: ``make`` overrides for both variants (e.g. breakout ``cols``), on top of
        what the task needs (:attr:`env_kwargs`: Minecraft's craft tasks get ``map="craft"``).
      quick: tiny budgets (for tests, notebooks and smoke runs).
      chunk_updates: PPO updates between checkpoints.
      learner: ``"grid"`` (the game's variant B, our PPO) or ``"continuous"`` (sapientino
        only: the brax robot ``sapientino-continuous`` trained with brax's PPO, preset
        :data:`rbil_jax.continuous_train.PRESETS_BRAX` ``"rgb"``; the expert is then the omni
        grid player and the learner's run is one brax call, redone on ``--resume``).
    """

    game: str = "sapientino"
    task: str | None = None
    seed: int = 0
    algorithm: str | None = None
    oracle: str | None = None
    passive: str = "rpni"
    prefixes: bool = True
    n_episodes: int = 2000
    epsilon: float = 0.3
    random_share: float = 0.2
    goal_reward: float = 30.0
    shaping: str = "progress"
    fail_reward: float = 0.0
    terminate_on: str = "accept"
    trace_stop: str | None = None
    eval_episodes: int = 1000
    heldout_episodes: int = 1000
    expert_ppo: dict = dataclasses.field(default_factory=dict)
    learner_ppo: dict = dataclasses.field(default_factory=dict)
    env_overrides: dict = dataclasses.field(default_factory=dict)
    quick: bool = False
    chunk_updates: int = 20
    learner: str = "grid"

    def __post_init__(self):
        if self.game not in GAMES:
            raise ValueError(f"unknown game {self.game!r}; valid: {sorted(GAMES)}")
        for name, value in LEARNING_DEFAULTS.items():  # None: the game's default
            if getattr(self, name) is None:
                object.__setattr__(self, name, GAMES[self.game].defaults.get(name, value))
        tasks = GAMES[self.game].tasks()
        if self.task is not None and self.task not in tasks:
            raise ValueError(
                f"unknown task {self.task!r} for {self.game}; valid: {sorted(tasks)}"
            )
        if self.algorithm not in ALGORITHMS:
            raise ValueError(f"unknown algorithm {self.algorithm!r}; valid: {list(ALGORITHMS)}")
        if self.oracle not in ORACLES:
            raise ValueError(f"unknown oracle {self.oracle!r}; valid: {list(ORACLES)}")
        if self.shaping not in ("progress", "potential", "none"):
            raise ValueError(f"unknown shaping {self.shaping!r}; valid: progress, potential, none")
        if self.trace_stop not in TRACE_STOPS:
            raise ValueError(
                f"unknown trace_stop {self.trace_stop!r}; valid: {', '.join(TRACE_STOPS)}"
            )
        if self.terminate_on not in ("accept", "accept_or_fail"):
            raise ValueError(
                f"unknown terminate_on {self.terminate_on!r}; valid: accept, accept_or_fail"
            )
        if self.learner not in LEARNERS:
            raise ValueError(f"unknown learner {self.learner!r}; valid: {list(LEARNERS)}")
        if self.learner == "continuous" and self.game != "sapientino":
            raise ValueError(
                f"learner 'continuous' exists for sapientino only, not {self.game!r}"
            )
        if self.passive not in ("rpni", "edsm", "sat"):
            raise ValueError(f"unknown passive learner {self.passive!r}; valid: rpni, edsm, sat")
        for name in ("n_episodes", "eval_episodes", "heldout_episodes", "chunk_updates"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        for name in ("epsilon", "random_share"):
            if not 0.0 <= float(getattr(self, name)) <= 1.0:
                raise ValueError(f"{name} must be in [0, 1], got {getattr(self, name)}")

    @property
    def task_name(self) -> str:
        return self.task or GAMES[self.game].default_task()

    @property
    def env_kwargs(self) -> dict[str, Any]:
        """``make`` overrides of both variants: what the task needs (e.g. ``map="craft"``
        for Minecraft's craft tasks), then ``env_overrides`` (which win)."""
        return {**GAMES[self.game].task_env_overrides(self.task_name), **self.env_overrides}

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    def digest(self) -> str:
        """A short hash of the config (resume refuses a run directory of another config)."""
        return hashlib.sha256(json.dumps(self.to_dict(), sort_keys=True).encode()).hexdigest()[:16]


# quick budgets: whole pipeline in well under a minute (tests, notebooks)
QUICK = dict(n_episodes=128, eval_episodes=64, heldout_episodes=64)
QUICK_PPO = dict(total_timesteps=16 * 32 * 6, num_envs=16, num_steps=32, num_minibatches=4)


def ppo_config(env_name: str, overrides: dict, quick: bool):
    """The preset PPOConfig of ``env_name`` with ``overrides`` (and quick budgets)."""
    from rbil_jax.ppo import PRESETS, PPOConfig

    base = PRESETS.get(env_name, PRESETS["default"])
    if quick:
        base = base.replace(**QUICK_PPO)
    fields = {f.name for f in dataclasses.fields(PPOConfig)}
    bad = sorted(set(overrides) - fields)
    if bad:
        raise ValueError(f"unknown PPO option(s) {bad}; valid: {sorted(fields)}")
    ov = dict(overrides)
    if "hidden_sizes" in ov:
        ov["hidden_sizes"] = tuple(ov["hidden_sizes"])
    return base.replace(**ov)


# --------------------------------------------------------------------------------------------
# stage helpers
# --------------------------------------------------------------------------------------------


def true_task(cfg: ImitationConfig):
    """``(Task, DFA)``: the task and its true DFA (compiled from the formula)."""
    task = GAMES[cfg.game].tasks()[cfg.task_name]
    return task, task.dfa()


def make_env(name: str, overrides: dict):
    from rbil_jax.envs.base import make

    return make(name, **overrides)


def seen_symbols(*trace_sets: TraceSet | None) -> set[int]:
    """The symbols (valuations) that occur in ``trace_sets`` (``None`` entries skipped), plus
    the empty valuation 0: what the games produce, over which DFAs that differ only on symbols
    no episode can contain count as equivalent for the bolt."""
    seen = {0}
    for t in trace_sets:
        if t is not None:
            seen |= set(t.alphabet())
    return seen


def trace_env(env, true_dfa: DFA, cfg: ImitationConfig, gamma: float):
    """``env`` with the bolt that stops collected (and held-out) episodes as
    ``cfg.trace_stop`` says: on the true DFA, or for ``"recover"`` on
    :func:`~rbil_jax.automata.dfa.ignore_failures` of it (same states, so the expert's
    observation keeps its size), stopping at acceptance."""
    if cfg.trace_stop == "recover":
        from rbil_jax.automata.dfa import ignore_failures

        return bolted(env, ignore_failures(true_dfa), cfg, gamma, terminate_on="accept")
    return bolted(env, true_dfa, cfg, gamma, terminate_on=cfg.trace_stop)


def bolted(env, dfa: DFA, cfg: ImitationConfig, gamma: float, terminate_on: str | None = None):
    """``env`` with a one-goal restraining bolt on ``dfa`` (reward, shaping, termination;
    ``terminate_on`` defaults to ``cfg.terminate_on``)."""
    from rbil_jax.bolt import BoltWrapper, RestrainingBolt

    missing = sorted(set(dfa.fluents) - set(env.fluent_names))
    if missing:
        raise ValueError(
            f"the DFA is over fluents {list(dfa.fluents)}, but the env has {list(env.fluent_names)}"
            f" (missing: {missing})"
        )
    bolt = RestrainingBolt(
        goals=[(dfa, cfg.goal_reward)], shaping=cfg.shaping,
        terminate_on=terminate_on or cfg.terminate_on, gamma=gamma, fail_reward=cfg.fail_reward,
    )
    return BoltWrapper(env, bolt)


def train_ppo(
    env,
    params,
    config,
    key: jax.Array,
    checkpoint: Path | None = None,
    chunk_updates: int = 20,
    progress: Callable[[str], None] | None = None,
    label: str = "",
):
    """Train PPO in chunks of ``chunk_updates`` updates, checkpointing after each chunk (and
    resuming from ``checkpoint`` if it exists). Returns ``(policy_params, metrics)`` with
    metrics as numpy arrays (one row per update), the same as ``make_train(config, env,
    params)(key)`` gives in one call.

    With ``config.candidates > 1`` the first ``config.candidate_updates`` updates run every
    candidate (checkpointed with a leading candidate axis, their metrics ``[candidates, n]``
    in the ``.metrics.json``); then the best is kept (:class:`rbil_jax.ppo.PPOConfig`) and
    the checkpoint holds that learner alone."""
    from rbil_jax.ppo import check_finite, load_checkpoint, make_train, save_checkpoint

    train = make_train(config, env, params)
    n_total, n_cand = config.num_updates, config.candidate_updates
    chunk = max(1, min(chunk_updates, n_total))
    run = jax.jit(train.run, static_argnums=1)
    run_c = jax.jit(train.run_candidates, static_argnums=1)
    runner = runners = None
    metrics: list[dict[str, np.ndarray]] = []  # the kept learner's rows
    cand: list[dict[str, np.ndarray]] = []  # the candidate phase's rows, [candidates, n]
    mpath = checkpoint.with_suffix(".metrics.json") if checkpoint else None
    resume = checkpoint is not None and checkpoint.exists() and mpath.exists()
    saved = {k: np.asarray(v) for k, v in read_json(mpath).items()} if resume else {}
    if n_cand and (not saved or saved["episode_return"].ndim == 2):
        runners = jax.jit(train.init_candidates)(key)
        if saved:
            runners = load_checkpoint(checkpoint, runners)
            cand = [saved]
        done = int(runners.update[0])
    else:
        runner = jax.jit(train.init)(key)
        if saved:
            runner = load_checkpoint(checkpoint, runner)
            metrics = [saved]
        done = int(runner.update)

    def keep(m: dict[str, np.ndarray], best: int) -> dict[str, np.ndarray]:
        return {**m, "candidate": np.full(len(m["episode_return"]), best, np.int32)}

    best = int(saved["candidate"][0]) if "candidate" in saved else 0
    t0 = time.perf_counter()
    while done < n_total:
        if runners is not None:
            n = min(chunk, n_cand - done)
            runners, m = run_c(runners, n)
            m = {k: np.asarray(v) for k, v in jax.device_get(m).items()}
            check_finite(m)
            cand.append(m)
            last = {k: _finite_max(v[:, -1]) for k, v in m.items()}
            who = f"best of {config.candidates} candidates"
        else:
            n = min(chunk, n_total - done)
            runner, m = run(runner, n)
            m = {k: np.asarray(v) for k, v in jax.device_get(m).items()}
            check_finite(m)
            metrics.append(keep(m, best) if n_cand else m)
            last = {k: float(v[-1]) for k, v in m.items()}
            who = ""
        done += n
        if runners is not None and done == n_cand:
            rows = _concat(cand, axis=1)
            runner, b = jax.jit(train.select)(runners, rows)
            best, runners = int(b), None
            metrics = [keep({k: v[best] for k, v in rows.items()}, best)]
            who = f"kept candidate {best}"
        if checkpoint is not None:
            if runners is not None:
                save_checkpoint(checkpoint, runners)
                merged = _concat(cand, axis=1)
            else:
                save_checkpoint(checkpoint, runner)
                merged = _concat(metrics)
            atomic_write_json(mpath, {k: v.tolist() for k, v in merged.items()}, indent=None)
        if progress is not None:
            el = time.perf_counter() - t0
            progress(
                f"  {label} update {done}/{n_total}  steps {int(last['env_steps']):,}  "
                f"success {last.get('goal_success', float('nan')):.3f}  "
                f"return {last.get('episode_return', float('nan')):.3f}  [{el:.0f} s]"
                + (f"  ({who})" if who else "")
            )
    return runner.train_state.params, _concat(metrics)


def _finite_max(x: np.ndarray) -> float:
    """The largest finite value of ``x`` (NaN if none: no candidate ended an episode)."""
    x = np.asarray(x, np.float64)
    x = x[np.isfinite(x)]
    return float(x.max()) if x.size else float("nan")


def _concat(chunks: list[dict[str, np.ndarray]], axis: int = 0) -> dict[str, np.ndarray]:
    if not chunks:
        return {}
    return {k: np.concatenate([np.atleast_1d(c[k]) for c in chunks], axis=axis)
            for k in chunks[0]}


def rollout_fluents(
    env,
    params,
    act: Callable[[jax.Array, jax.Array, jax.Array], jax.Array],
    key: jax.Array,
    n_episodes: int,
    max_steps: int,
    epsilon: jax.Array,
) -> tuple[np.ndarray, np.ndarray]:
    """Roll out ``n_episodes`` single episodes in one jitted, vmapped scan (no auto-reset).

    ``act(key, obs float32[N, D], epsilon float32[N]) -> int32[N]``. Returns
    ``(fluents bool[N, T, k], lengths int32[N])``: the fluents of each transition, up to and
    including the one that ended the episode (terminated or truncated).
    """
    n = int(n_episodes)
    v_reset = jax.vmap(env.reset_env, in_axes=(0, None))
    v_step = jax.vmap(env.step_env, in_axes=(0, 0, 0, None))
    v_trunc = jax.vmap(env.is_truncated, in_axes=(0, None))
    v_fluents = jax.vmap(env.fluents)

    @jax.jit
    def run(key, epsilon):
        key, k0 = jax.random.split(key)
        obs, state = v_reset(jax.random.split(k0, n), params)

        def body(carry, _):
            obs, state, done, key = carry
            key, k_act, k_step = jax.random.split(key, 3)
            action = act(k_act, obs, epsilon)
            obs2, state2, _, term, _ = v_step(jax.random.split(k_step, n), state, action, params)
            fl = v_fluents(state2)
            active = jnp.logical_not(done)
            ended = jnp.logical_or(jnp.asarray(term, bool), v_trunc(state2, params))

            def keep(new, old):
                m = active.reshape(active.shape + (1,) * (new.ndim - 1))
                return jnp.where(m, new, old)

            obs = keep(obs2, obs)
            state = jax.tree.map(keep, state2, state)
            out = (jnp.logical_and(fl, active[:, None]), active)
            return (obs, state, jnp.logical_or(done, ended), key), out

        carry = (obs, state, jnp.zeros(n, bool), key)
        _, (fl, active) = jax.lax.scan(body, carry, None, length=max_steps)
        return jnp.swapaxes(fl, 0, 1), active.sum(0).astype(jnp.int32)

    fl, lengths = jax.device_get(run(key, jnp.asarray(epsilon, jnp.float32)))
    return np.asarray(fl, bool), np.asarray(lengths, np.int32)


def policy_actor(network, policy_params, greedy: bool = False):
    """``act(key, obs, epsilon)``: the policy's action (sampled, or argmax with ``greedy``),
    replaced by a uniform random action with probability ``epsilon`` (per env)."""

    def act(key, obs, epsilon):
        k_pol, k_eps, k_rand = jax.random.split(key, 3)
        logits, _ = network.apply(policy_params, obs)
        a = jnp.argmax(logits, -1) if greedy else jax.random.categorical(k_pol, logits)
        rand = jax.random.randint(k_rand, a.shape, 0, logits.shape[-1])
        explore = jax.random.uniform(k_eps, a.shape) < epsilon
        return jnp.where(explore, rand, a).astype(jnp.int32)

    return act


def random_actor(n_actions: int):
    def act(key, obs, epsilon):
        del epsilon
        return jax.random.randint(key, (obs.shape[0],), 0, n_actions).astype(jnp.int32)

    return act


def horizon(params) -> int:
    return int(getattr(params, "max_steps_in_episode", 200))


# --------------------------------------------------------------------------------------------
# stages
# --------------------------------------------------------------------------------------------


def train_expert(cfg: ImitationConfig, true_dfa: DFA, key, checkpoint=None, progress=None):
    """Stage 1: PPO on variant A with the true task bolt. Returns ``(env, params, ppo_cfg,
    policy_params, metrics)``."""
    game = GAMES[cfg.game]
    return train_with_bolt(
        cfg, game.expert_env, cfg.expert_ppo, true_dfa, key, checkpoint, progress, "expert"
    )


def train_with_bolt(cfg, env_name, ppo_overrides, dfa, key, checkpoint, progress, label):
    """PPO on ``env_name`` with a bolt on ``dfa``: ``(bolted env, params, ppo_cfg,
    policy_params, metrics)``."""
    env, params = make_env(env_name, cfg.env_kwargs)
    pcfg = ppo_config(env_name, ppo_overrides, cfg.quick)
    benv = bolted(env, dfa, cfg, pcfg.gamma)
    pp, metrics = train_ppo(benv, params, pcfg, key, checkpoint, cfg.chunk_updates, progress,
                            label)
    return benv, params, pcfg, pp, metrics


def collect_traces(
    cfg: ImitationConfig, benv, params, pcfg, policy_params, true_dfa: DFA, key
) -> tuple[TraceSet, dict, tuple[np.ndarray, np.ndarray]]:
    """Stage 2: expert episodes with exploration noise, labelled by the true DFA.

    Returns ``(traces, stats, (fluents bool[N, T, k], lengths int32[N]))``: the labelled traces
    (with every prefix if ``cfg.prefixes``), their statistics and the raw episodes."""
    from rbil_jax.ppo import make_network

    n = int(cfg.n_episodes)
    n_random = int(round(cfg.random_share * n))
    eps = np.full(n, cfg.epsilon, np.float32)
    eps[n - n_random :] = 1.0  # the last share plays uniformly at random
    network = make_network(pcfg, int(benv.action_space(params).n), benv)
    act = policy_actor(network, policy_params)
    # each episode stops at the goal or the horizon (or at the first failure: trace_stop)
    cenv = trace_env(benv.env, true_dfa, cfg, pcfg.gamma)
    fl, lengths = rollout_fluents(cenv, params, act, key, n, horizon(params), eps)
    traces = TraceSet.from_episodes(
        fl, true_dfa, benv.fluent_names, prefixes=cfg.prefixes, drop_empty=True, lengths=lengths
    )
    episodes = TraceSet.from_episodes(
        fl, true_dfa, benv.fluent_names, prefixes=False, drop_empty=True, lengths=lengths
    )
    stats = {
        "episodes": n,
        "random_episodes": n_random,
        "episode_success_rate": len(episodes.positive) / n,
        **traces.summary(),
    }
    return traces, stats, (fl, lengths)


def learn(cfg: ImitationConfig, traces: TraceSet) -> tuple[DFA, dict]:
    """Stage 3: learn the bolt's DFA from the labelled traces."""
    from rbil_jax.automata.learn import learn_dfa

    dfa, info = learn_dfa(
        traces, algorithm=cfg.algorithm, oracle=cfg.oracle, passive=cfg.passive, return_info=True
    )
    return dfa, info


def heldout_traces(cfg: ImitationConfig, true_dfa: DFA, key) -> TraceSet:
    """Traces of random variant-B play (each episode stopped by the true bolt as
    ``cfg.trace_stop`` says), labelled by the true DFA, with every prefix: the learned DFA's
    held-out test set."""
    game = GAMES[cfg.game]
    env, params = make_env(game.learner_env, cfg.env_kwargs)
    benv = trace_env(env, true_dfa, cfg, 0.99)
    n = int(cfg.heldout_episodes)
    fl, lengths = rollout_fluents(
        benv, params, random_actor(int(benv.action_space(params).n)), key, n, horizon(params),
        np.ones(n, np.float32),
    )
    return TraceSet.from_episodes(
        fl, true_dfa, benv.fluent_names, prefixes=True, drop_empty=True, lengths=lengths
    )


def train_learner(cfg: ImitationConfig, learned: DFA, key, checkpoint=None, progress=None):
    """Stage 4: PPO on variant B with the learned DFA as bolt. Returns ``(env, params,
    ppo_cfg, policy_params, metrics)``.

    Raises:
      ValueError: the DFA is over fluents the learner's env lacks.
    """
    game = GAMES[cfg.game]
    return train_with_bolt(
        cfg, game.learner_env, learner_overrides(cfg), learned, key, checkpoint, progress,
        "learner",
    )


def learner_overrides(cfg: ImitationConfig) -> dict[str, Any]:
    """The learner's ``PPOConfig`` overrides: the task's own (:meth:`Game.task_learner_ppo`;
    not with ``cfg.quick``, whose tiny budget wins), then ``cfg.learner_ppo`` over them."""
    task = {} if cfg.quick else GAMES[cfg.game].task_learner_ppo(cfg.task_name)
    return {**task, **cfg.learner_ppo}


def train_continuous_learner(cfg: ImitationConfig, learned: DFA, progress=None):
    """Stage 4 with ``learner="continuous"``: brax PPO on ``sapientino-continuous`` with the
    learned DFA as bolt (preset ``"rgb"``, ``"smoke"`` with ``cfg.quick``; ``cfg.learner_ppo``
    overrides its entries). Returns a :class:`~rbil_jax.continuous_train.ContinuousResult`."""
    from rbil_jax.continuous_train import train_continuous

    say = progress or (lambda s: None)

    def show(step: int, m: dict) -> None:
        say(f"  continuous learner  steps {step:,}  accepted "
            f"{m.get('eval/episode_bolt_accepted', float('nan')):.3f}  return "
            f"{m.get('eval/episode_reward', float('nan')):.3f}")

    preset = "smoke" if cfg.quick else "rgb"
    return train_continuous(learned, preset, seed=cfg.seed, progress=show, **cfg.learner_ppo)


def deterministic_episode(result) -> list[str]:
    """The fluents of one episode of a :class:`~rbil_jax.continuous_train.ContinuousResult`'s
    deterministic policy from the fixed start, in order (``"-"`` joins the fluents of one
    step; steps without any are left out), e.g. ``["red", "green", "blue"]``."""
    from rbil_jax.continuous_train import record_episode

    env = result.eval_env
    out = []
    for st in record_episode(result)[1:]:
        on = [f for f, b in zip(env.fluent_names, np.asarray(env.fluents(st)).tolist(),
                                strict=True) if b]
        if on:
            out.append("-".join(on))
    return out


def continuous_verdict(cfg: ImitationConfig, result, true_dfa: DFA, learned: DFA) -> dict:
    """Stage 5 with ``learner="continuous"``: ``cfg.eval_episodes`` episodes of the sampled
    policy (``success_rate``) and of the deterministic one (``success_rate_greedy``; env and
    start are deterministic, so that is one episode), judged by the **true** DFA; also the
    sampled episodes judged by the learned DFA, and the fluents of the deterministic episode
    (``deterministic_episode``, e.g. ``["red", "green", "blue"]``). The report entry for
    ``data["learner"]``."""
    from rbil_jax.continuous_train import evaluate_continuous

    n = int(cfg.eval_episodes)
    sampled = evaluate_continuous(result, true_dfa, n_episodes=n, seed=cfg.seed + 1,
                                  deterministic=False)
    greedy = evaluate_continuous(result, true_dfa, n_episodes=n, seed=cfg.seed + 1)
    by_learned = evaluate_continuous(result, learned, n_episodes=n, seed=cfg.seed + 1,
                                     deterministic=False)
    episode = deterministic_episode(result)
    hist = result.history
    curve = {
        "env_steps": [s for s, _ in hist],
        "goal_success": [m.get("eval/episode_bolt_accepted", float("nan")) for _, m in hist],
        "episode_return": [m.get("eval/episode_reward", float("nan")) for _, m in hist],
    } if hist else {}
    return {
        "env": "sapientino-continuous",
        "trainer": "brax.training.agents.ppo",
        "brax_ppo": result.config,
        "env_steps": int(result.steps),
        "train_wall_s": float(result.wall_s),
        "success_rate": sampled["success_rate"],
        "success_rate_greedy": greedy["success_rate"],
        "success_rate_learned_dfa": by_learned["success_rate"],
        "deterministic_episode": episode,
        "judged_by": "true DFA",
        "evaluation": {
            **sampled, "mean_steps_to_success": sampled["mean_steps_success"],
            "greedy": greedy,
        },
        "curve": curve,
    }


def verdict(cfg, benv, params, pcfg, policy_params, true_dfa, key, learned_dfa=None) -> dict:
    """Stage 5: ``cfg.eval_episodes`` episodes of the policy as trained (sampled actions) judged
    by the **true** DFA (``success_rate``); with ``learned_dfa`` the same episodes are also
    judged by it (``success_rate_learned_dfa``: a gap shows a shortcut exploited);
    ``success_rate_greedy``: argmax actions (a greedy policy can loop where the sampled one
    gets out, or avoid the rare wrong action the sampled one takes)."""
    from rbil_jax.ppo import evaluate

    n = cfg.eval_episodes
    also = {"learned_dfa": learned_dfa} if learned_dfa is not None else None
    ev = evaluate(benv, params, policy_params, pcfg, key, num_episodes=n, judge=true_dfa,
                  greedy=False, also_judge=also)
    greedy = evaluate(benv, params, policy_params, pcfg, key, num_episodes=n, judge=true_dfa,
                      greedy=True)
    return {**ev, "policy": "sampled", "success_rate_greedy": greedy["success_rate"]}


# --------------------------------------------------------------------------------------------
# the whole run
# --------------------------------------------------------------------------------------------


@dataclasses.dataclass
class Report:
    """The result of :func:`imitate`: ``data`` is what ``report.json`` holds; the DFAs and
    the trained policies are kept for further use."""

    data: dict
    true_dfa: DFA
    learned_dfa: DFA
    traces: TraceSet
    expert_params: Any = None
    learner_params: Any = None
    out_dir: Path | None = None
    episodes: tuple[np.ndarray, np.ndarray] | None = None  # raw expert episodes (fluents, lengths)

    def __getitem__(self, dotted: str) -> Any:
        """``report["learner.success_rate"]``: a value by dotted key."""
        node: Any = self.data
        for part in dotted.split("."):
            node = node[part]
        return node


def _versions() -> dict:
    import flax
    import optax

    import rbil_jax

    return {
        "rbil_jax": rbil_jax.__version__,
        "jax": jax.__version__,
        "flax": flax.__version__,
        "optax": optax.__version__,
        "numpy": np.__version__,
        "python": sys.version.split()[0],
        "platform": platform.platform(),
        "backend": jax.default_backend(),
    }


def _trained(env_name: str, pcfg, ev: dict, metrics: dict) -> dict:
    """The report entry of a trained policy: env, PPO config, budget, evaluation, curve."""
    return {
        "env": env_name,
        "ppo": dataclasses.asdict(pcfg),
        "env_steps": int(pcfg.env_steps),
        "success_rate": ev["success_rate"],
        "evaluation": ev,
        "curve": _curve(metrics),
    }


def _curve(metrics: dict) -> dict:
    """The report's learning curve: PPO's own ``env_steps`` (every candidate's steps count)
    and the per-update success and return."""
    if not metrics:
        return {}
    keep = ("env_steps", "episode_return", "goal_success", "dfa_failure", "episode_length")
    return {k: np.asarray(metrics[k]).tolist() for k in keep if k in metrics}


def imitate(
    game: str | ImitationConfig = "sapientino",
    config: ImitationConfig | dict | None = None,
    out_dir: str | Path | None = None,
    resume: bool = False,
    progress: Callable[[str], None] | None = None,
    traces: TraceSet | None = None,
    learned_dfa: DFA | None = None,
    artifacts: bool = True,
) -> Report:
    """Run the whole pipeline for ``game`` and return its :class:`Report`.

    Args:
      game: a game name (or a full :class:`ImitationConfig`).
      config: an ``ImitationConfig`` or a dict of its fields (``game`` taken from ``game``).
      out_dir: where artifacts go (None: nothing written).
      resume: reuse the stages already written in ``out_dir`` (same config required).
      progress: a function receiving progress lines (e.g. ``print``).
      traces: use these labelled traces instead of collecting them (the expert is skipped).
      learned_dfa: use this DFA as the bolt instead of learning one (skips expert and traces).
      artifacts: also write the DOT/SVG picture, curves.png and learner.gif.

    Raises:
      ValueError: a bad config, a resume over another config, or traces/DFA over fluents other
        than the game's.
    """
    if isinstance(game, ImitationConfig):
        cfg = game
    elif isinstance(config, ImitationConfig):
        cfg = dataclasses.replace(config, game=game)
    else:
        cfg = ImitationConfig(game=game, **(config or {}))
    if cfg.quick:
        cfg = dataclasses.replace(
            cfg, **{k: min(v, getattr(cfg, k)) for k, v in QUICK.items()}
        )
    say = progress or (lambda s: None)
    out = Path(out_dir) if out_dir is not None else None
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        _check_resume(out, cfg, resume)
        if not resume:  # a fresh run never picks up a stale checkpoint
            import shutil

            shutil.rmtree(out / "checkpoints", ignore_errors=True)
        atomic_write_json(out / "config.json", {"config": cfg.to_dict(), "digest": cfg.digest()})
    keys = jax.random.split(jax.random.PRNGKey(cfg.seed), 6)
    timings: dict[str, float] = {}
    task, true_dfa = true_task(cfg)
    game_spec = GAMES[cfg.game]
    say(f"[rbil] {cfg.game}: task {task.name!r} ({task.logic}) -> true DFA "
        f"{true_dfa.n_states} states over {list(true_dfa.fluents)}")
    if out is not None:
        true_dfa.to_json(str(out / "true_dfa.json"), indent=2)
    data: dict[str, Any] = {
        "game": cfg.game,
        "task": {"name": task.name, "formula": task.formula, "logic": task.logic,
                 "fluents": list(task.fluents)},
        "config": cfg.to_dict(),
        "seed": cfg.seed,
        "versions": _versions(),
    }

    def ckpt(name):
        return None if out is None else out / "checkpoints" / f"{name}.msgpack"

    # 1-2. expert and traces
    expert_params = None
    episodes = None
    if learned_dfa is None and traces is None:
        tpath = None if out is None else out / "traces.json"
        if resume and tpath is not None and tpath.exists() and (out / "expert.json").exists():
            traces = TraceSet.load(str(tpath))
            saved = read_json(out / "expert.json")
            data["expert"], data["traces"] = saved["expert"], saved["traces"]
            timings.update(saved["timings_s"])
            say("[rbil] expert and traces: resumed from disk")
        else:
            t0 = time.perf_counter()
            say(f"[rbil] stage 1/5: expert PPO on {game_spec.expert_env} with the true bolt")
            benv, params, pcfg, expert_params, em = train_expert(
                cfg, true_dfa, keys[0], ckpt("expert"), say
            )
            ev = verdict(cfg, benv, params, pcfg, expert_params, true_dfa, keys[1])
            timings["expert"] = time.perf_counter() - t0
            data["expert"] = _trained(game_spec.expert_env, pcfg, ev, em)
            say(f"[rbil]   expert success (true DFA): {ev['success_rate']:.3f}")
            t0 = time.perf_counter()
            say(f"[rbil] stage 2/5: {cfg.n_episodes} expert episodes (epsilon {cfg.epsilon}, "
                f"random share {cfg.random_share}) -> labelled traces")
            traces, tstats, episodes = collect_traces(
                cfg, benv, params, pcfg, expert_params, true_dfa, keys[2]
            )
            timings["traces"] = time.perf_counter() - t0
            data["traces"] = tstats
            if out is not None:
                traces.save(str(tpath))
                atomic_write_json(out / "expert.json", {
                    "expert": data["expert"], "traces": data["traces"],
                    "timings_s": {k: timings[k] for k in ("expert", "traces")},
                })
    elif traces is not None:
        _check_fluents("traces", traces.fluents, true_dfa.fluents)
        data["expert"] = None
        data["traces"] = {"source": "user", **traces.summary()}
        if out is not None:
            traces.save(str(out / "traces.json"))
    else:
        data["expert"] = None
        data["traces"] = None
    if data.get("traces"):
        t = data["traces"]
        data["traces"]["n_positive"] = t.get("n_positive", len(traces.positive))
        data["traces"]["n_negative"] = t.get("n_negative", len(traces.negative))
        say(f"[rbil]   traces: {data['traces']['n_positive']} positive, "
            f"{data['traces']['n_negative']} negative")

    # 3. learned DFA
    if learned_dfa is None:
        dpath = None if out is None else out / "learned_dfa.json"
        if resume and dpath is not None and dpath.exists() and (out / "dfa_info.json").exists():
            learned_dfa = DFA.from_json(str(dpath))
            info = read_json(out / "dfa_info.json")
            timings["dfa"] = info.pop("_time_s")
            say("[rbil] learned DFA: resumed from disk")
        else:
            t0 = time.perf_counter()
            say(f"[rbil] stage 3/5: learning the DFA ({cfg.algorithm}"
                f"{', oracle ' + cfg.oracle if cfg.algorithm == 'lstar' else ''})")
            learned_dfa, info = learn(cfg, traces)
            timings["dfa"] = time.perf_counter() - t0
            if out is not None:
                learned_dfa.to_json(str(dpath), indent=2)
                atomic_write_json(out / "dfa_info.json", {**info, "_time_s": timings["dfa"]})
        source = "learned"
    else:
        _check_fluents("DFA", learned_dfa.fluents, true_dfa.fluents)
        info = {"algorithm": "user"}
        source = "user"
        if out is not None:
            learned_dfa.to_json(str(out / "learned_dfa.json"), indent=2)
    t0 = time.perf_counter()
    held = heldout_traces(cfg, true_dfa, keys[3])
    from rbil_jax.automata.learn import dfa_report

    rep = dfa_report(learned_dfa, true_dfa, held, info)
    # equivalence over the valuations the games produce (the traces' alphabet): DFAs that differ
    # only on symbols no episode can contain are equivalent for the bolt
    seen = seen_symbols(held, traces)
    eq_seen, cex_seen = equivalent(learned_dfa, true_dfa, symbols=seen)
    # and judged at the first acceptance, where the learner's bolt ends the episode
    eq_stop, cex_stop = equivalent(stop_at_accept(learned_dfa), stop_at_accept(true_dfa),
                                   symbols=seen)
    timings["heldout"] = time.perf_counter() - t0
    data["dfa"] = {
        "source": source,
        "algorithm": info.get("algorithm", cfg.algorithm),
        "oracle": cfg.oracle if cfg.algorithm == "lstar" else None,
        "n_states": int(learned_dfa.n_states),
        "equivalent": rep["equivalent"],
        "counterexample": rep["counterexample"],
        "equivalent_on_seen_symbols": bool(eq_seen),
        "counterexample_on_seen_symbols": None if cex_seen is None else [
            sorted(v) for v in cex_seen],
        "seen_symbols": sorted(seen),
        "equivalent_until_accept": bool(eq_stop),
        "counterexample_until_accept": None if cex_stop is None else [
            sorted(v) for v in cex_stop],
        "heldout_accuracy": rep["accuracy"],
        "heldout_bcr": rep["bcr"],
        "report": rep,
        "info": info,
    }
    say(f"[rbil]   learned DFA: {learned_dfa.n_states} states, equivalent to the true DFA: "
        f"{rep['equivalent']} (up to the first acceptance, on the game's symbols: {eq_stop}), "
        f"held-out accuracy {rep['accuracy']:.3f}")

    # 4. learner
    t0 = time.perf_counter()
    if cfg.learner == "continuous":
        say("[rbil] stage 4/5: continuous learner (brax PPO) on sapientino-continuous with "
            "the learned bolt")
        cres = train_continuous_learner(cfg, learned_dfa, say)
        timings["learner"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        say(f"[rbil] stage 5/5: {cfg.eval_episodes} learner episodes judged by the true DFA")
        data["learner"] = continuous_verdict(cfg, cres, true_dfa, learned_dfa)
        timings["verdict"] = time.perf_counter() - t0
        learner_params = cres.params
        lenv = lparams = lpcfg = None
    else:
        cres = None
        say(f"[rbil] stage 4/5: learner PPO on {game_spec.learner_env} with the learned bolt")
        lenv, lparams, lpcfg, learner_params, lm = train_learner(
            cfg, learned_dfa, keys[4], ckpt("learner"), say
        )
        timings["learner"] = time.perf_counter() - t0

        # 5. verdict
        t0 = time.perf_counter()
        say(f"[rbil] stage 5/5: {cfg.eval_episodes} learner episodes judged by the true DFA")
        ev = verdict(cfg, lenv, lparams, lpcfg, learner_params, true_dfa, keys[5], learned_dfa)
        timings["verdict"] = time.perf_counter() - t0
        data["learner"] = {
            **_trained(game_spec.learner_env, lpcfg, ev, lm),
            "judged_by": "true DFA",
            "success_rate_learned_dfa": ev["success_rate_learned_dfa"],
            "success_rate_greedy": ev["success_rate_greedy"],
        }
    timings["total"] = float(sum(timings.values()))
    data["timings_s"] = timings
    report = Report(data, true_dfa, learned_dfa, traces, expert_params, learner_params, out,
                    episodes)
    if out is not None:
        atomic_write_json(out / "report.json", data)
        if artifacts:
            write_artifacts(report, lenv, lparams, lpcfg, keys[5], continuous=cres)
    say(summary(report))
    return report


def _check_fluents(what: str, got, want) -> None:
    if set(got) != set(want):
        raise ValueError(
            f"the {what} is over fluents {list(got)}, but the game's are {list(want)}"
        )


def _check_resume(out: Path, cfg: ImitationConfig, resume: bool) -> None:
    path = out / "config.json"
    if not path.exists():
        return
    saved = read_json(path)
    if resume and saved.get("digest") != cfg.digest():
        raise ValueError(
            f"{out} holds a run of another configuration; resume it with the same options "
            "or choose another --out"
        )
    if not resume and (out / "report.json").exists():
        raise ValueError(f"{out} already holds a finished run; use --resume or another --out")


# --------------------------------------------------------------------------------------------
# artifacts and summary
# --------------------------------------------------------------------------------------------


def write_artifacts(report: Report, lenv, lparams, lpcfg, key, continuous=None) -> None:
    """learned_dfa.dot (+ .svg with Graphviz), curves.png, learner.gif in ``report.out_dir``
    (``continuous``: the :class:`~rbil_jax.continuous_train.ContinuousResult` of a continuous
    learner, whose GIF is one episode of its deterministic policy)."""
    import shutil
    import subprocess

    out = report.out_dir
    dot = report.learned_dfa.to_dot("learned")
    atomic_write_text(out / "learned_dfa.dot", dot)
    if shutil.which("dot"):
        svg = subprocess.run(["dot", "-Tsvg"], input=dot.encode(), capture_output=True)
        if svg.returncode == 0:
            atomic_write_bytes(out / "learned_dfa.svg", svg.stdout)
    plot_curves(report.data, out / "curves.png")
    if continuous is not None:
        from rbil_jax.continuous_train import record_episode, save_gif

        save_gif(continuous.eval_env, record_episode(continuous), str(out / "learner.gif"))
        return
    try:
        write_gif(lenv, lparams, lpcfg, report.learner_params, key, out / "learner.gif")
    except NotImplementedError:
        pass


def plot_curves(data: dict, path: Path) -> None:
    """Expert and learner success and return vs env steps."""
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    for who in ("expert", "learner"):
        part = data.get(who) or {}
        c = part.get("curve") or {}
        if not c:
            continue
        axes[0].plot(c["env_steps"], c["goal_success"], label=f"{who} ({part['env']})")
        axes[1].plot(c["env_steps"], c["episode_return"], label=f"{who} ({part['env']})")
    axes[0].set_title("goal success (training bolt)")
    axes[1].set_title("episode return")
    for ax in axes:
        ax.set_xlabel("env steps")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(f"{data['game']} / {data['task']['name']}")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90)
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())


def write_gif(benv, params, pcfg, policy_params, key, path: Path, episodes: int = 3) -> None:
    """Render a few learner episodes (policy sampled) into an animated GIF."""
    import io

    import imageio.v2 as imageio

    from rbil_jax.ppo import make_network

    network = make_network(pcfg, int(benv.action_space(params).n), benv)
    reset = jax.jit(benv.reset_env)
    step = jax.jit(benv.step_env)
    apply = jax.jit(network.apply)
    frames = []
    for _ in range(episodes):
        key, k = jax.random.split(key)
        obs, state = reset(k, params)
        frames.append(np.asarray(benv.render(state, params)))
        for _t in range(horizon(params)):
            key, ka, ks = jax.random.split(key, 3)
            logits, _ = apply(policy_params, obs)
            action = jax.random.categorical(ka, logits)
            obs, state, _, term, _ = step(ks, state, action, params)
            frames.append(np.asarray(benv.render(state, params)))
            if bool(term) or bool(benv.is_truncated(state, params)):
                break
        frames.extend([frames[-1]] * 4)
    buf = io.BytesIO()
    imageio.mimsave(buf, frames, format="GIF", duration=0.12, loop=0)
    atomic_write_bytes(path, buf.getvalue())


def summary(report: Report) -> str:
    """A one-screen summary table of a run."""
    d = report.data
    t = d["timings_s"]
    ex = d.get("expert") or {}
    tr = d.get("traces") or {}
    rows = [
        ("game / task", f"{d['game']} / {d['task']['name']}"),
        ("expert success (true DFA)", _fmt(ex.get("success_rate"))),
        ("traces positive / negative",
         f"{tr.get('n_positive', '-')} / {tr.get('n_negative', '-')}"),
        ("DFA learner", f"{d['dfa']['algorithm']}" + (f" ({d['dfa']['oracle']} oracle)"
                                                      if d["dfa"]["oracle"] else "")),
        ("learned DFA states", f"{d['dfa']['n_states']} (true: {report.true_dfa.n_states})"),
        ("equivalent to true DFA", f"{d['dfa']['equivalent']} (on the symbols the game "
                                   f"produces: {d['dfa']['equivalent_on_seen_symbols']}; "
                                   "and up to the first acceptance: "
                                   f"{d['dfa'].get('equivalent_until_accept')})"),
        ("held-out accuracy", _fmt(d["dfa"]["heldout_accuracy"])),
        ("learner success (true DFA)", _fmt(d["learner"]["success_rate"])
         + f"  (greedy {_fmt(d['learner'].get('success_rate_greedy'))}, by the learned DFA "
         f"{_fmt(d['learner'].get('success_rate_learned_dfa'))})"),
        ("learner mean steps to success",
         _fmt(d["learner"]["evaluation"].get("mean_steps_to_success"))),
        ("wall time per stage (s)", ", ".join(f"{k} {v:.1f}" for k, v in t.items())),
    ]
    width = max(len(k) for k, _ in rows)
    lines = ["", "=" * (width + 40)]
    lines += [f"{k.ljust(width)}  {v}" for k, v in rows]
    lines.append("=" * (width + 40))
    return "\n".join(lines)


def _fmt(x) -> str:
    if x is None:
        return "-"
    if isinstance(x, float):
        return f"{x:.3f}"
    return str(x)

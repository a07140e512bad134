"""The five stages of the pipeline, each a function of named results.

Per game (De Giacomo, Favorito, Iocchi, Patrizi, ICAPS 2020):

1. :func:`train_expert`: the expert's learner (``cfg.expert_algo``, PPO by default) on
   variant A with the *true* task bolt -> :class:`Trained`;
2. :func:`collect_traces`: the expert's episodes, with exploration noise, projected onto the
   fluents and labelled by the true DFA -> :class:`Traces`;
3. :func:`learn`: a DFA consistent with the traces -> :class:`Learned`; :func:`judge_dfa`
   compares it with the true DFA (equivalence, held-out accuracy);
4. :func:`train_learner`: the learner's learner (``cfg.learner_algo``) on variant B with the
   **learned** DFA as bolt -> :class:`Trained`;
5. :func:`verdict`: the learner's episodes judged by the **true** DFA.

A user can enter at any stage with their own :class:`TraceSet` or DFA.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from rbil_jax.automata.dfa import DFA, equivalent, ignore_failures, stop_at_accept
from rbil_jax.automata.traces import TraceSet
from rbil_jax.bolt import BoltWrapper, RestrainingBolt
from rbil_jax.envs.base import Task
from rbil_jax.pipeline import rollout as ro
from rbil_jax.pipeline.config import ImitationConfig, agent_config
from rbil_jax.pipeline.games import get_game
from rbil_jax.pipeline.monitor import Monitor
from rbil_jax.pipeline.training import TargetCheck, train_chunked

#: a :class:`~rbil_jax.pipeline.monitor.Monitor`, a function of lines (e.g. ``print``) or None
Progress = Any
#: what :func:`target_check` folds into an agent's training key for its checks' key
CHECK_SALT = 0x7A26


@dataclasses.dataclass(frozen=True)
class Trained:
    """A policy trained behind a bolt.

    Attributes:
      env_name: the variant's :func:`rbil_jax.make` name.
      env: the bolted env it was trained on (gymnax-style; for the brax learner its
        :class:`~rbil_jax.learners.brax_ppo.BraxAsEnv` view).
      base_env: the env without the bolt.
      params: env params.
      trainer: the learner (:data:`rbil_jax.learners.registry.ALGOS`, or ``"brax_ppo"``);
        config: its configuration.
      policy_params: the trained parameters.
      metrics: per-update (or per-eval) training figures, host arrays.
      actor: ``actor(greedy) -> act(key, obs) -> actions`` (:data:`rollout.Actor`).
      env_steps: env steps trained.
      max_env_steps: the budget's maximum; stop_reason: why training stopped (``"target"``,
        ``"plateau"``, ``"budget"``: :class:`~rbil_jax.pipeline.training.Budget`).
    """

    env_name: str
    env: Any
    base_env: Any
    params: Any
    trainer: str
    config: Any
    policy_params: Any
    metrics: dict[str, np.ndarray]
    actor: Callable[[bool], ro.Actor]
    env_steps: int
    max_env_steps: int
    stop_reason: str


@dataclasses.dataclass(frozen=True)
class Traces:
    """Collected traces: the labelled :class:`TraceSet` (every prefix with
    ``cfg.prefixes``), its statistics, and the raw expert episodes."""

    traces: TraceSet
    stats: dict[str, Any]
    episodes: ro.Episodes


@dataclasses.dataclass(frozen=True)
class Learned:
    """A learned (or given) DFA and what its learner reported."""

    dfa: DFA
    info: dict[str, Any]


def true_task(cfg: ImitationConfig) -> tuple[Task, DFA]:
    """The run's task and its true DFA (compiled from the formula)."""
    task = cfg.task_spec
    return task, task.dfa()


def bolted(env: Any, dfa: DFA, cfg: ImitationConfig, gamma: float,
           terminate_on: str | None = None) -> BoltWrapper:
    """``env`` with a one-goal restraining bolt on ``dfa`` (the config's goal reward,
    shaping and fail reward; ``terminate_on`` defaults to ``cfg.terminate_on``).

    Raises:
      ValueError: the DFA is over a fluent the env lacks.
    """
    check_fluents("DFA", dfa.fluents, env.fluent_names, subset=True)
    bolt = RestrainingBolt(
        goals=[(dfa, cfg.goal_reward)], shaping=cfg.shaping,
        terminate_on=terminate_on or cfg.terminate_on, gamma=gamma, fail_reward=cfg.fail_reward,
    )
    return BoltWrapper(env, bolt)


def trace_env(env: Any, true_dfa: DFA, cfg: ImitationConfig, gamma: float) -> BoltWrapper:
    """``env`` with the bolt that stops collected (and held-out) episodes as
    ``cfg.trace_stop`` says: on the true DFA, or for ``"recover"`` on
    :func:`~rbil_jax.automata.dfa.ignore_failures` of it (same states, so the expert's
    observation keeps its size), stopping at acceptance."""
    if cfg.trace_stop == "recover":
        return bolted(env, ignore_failures(true_dfa), cfg, gamma, terminate_on="accept")
    return bolted(env, true_dfa, cfg, gamma, terminate_on=cfg.trace_stop)


def check_fluents(what: str, got: Any, want: Any, subset: bool = False) -> None:
    """Raise ``ValueError`` unless ``got`` are the fluents ``want`` (or, with ``subset``, some
    of them)."""
    got, want = tuple(got), tuple(want)
    ok = set(got) <= set(want) if subset else set(got) == set(want)
    if not ok:
        missing = sorted(set(got) - set(want))
        raise ValueError(f"the {what} is over fluents {list(got)}, but the env's are "
                         f"{list(want)}" + (f" (missing: {missing})" if missing else ""))


def role_algo(cfg: ImitationConfig, role: str) -> str:
    """The learner of the ``role`` agent (``"expert"`` or ``"learner"``): ``cfg.expert_algo``
    or ``cfg.learner_algo``."""
    return cfg.expert_algo if role == "expert" else cfg.learner_algo


def role_config(cfg: ImitationConfig, role: str, overrides: dict | None = None,
                algo: str | None = None) -> Any:
    """The ``role`` agent's learner config (``algo``'s, default :func:`role_algo`): its env's
    preset, quick under ``cfg.quick``, with ``overrides`` (default: the config's
    ``expert_ppo`` / ``learner_ppo``)."""
    if overrides is None:
        overrides = cfg.expert_ppo if role == "expert" else cfg.learner_ppo
    return agent_config(algo or role_algo(cfg, role), get_game(cfg.game).env_name(role),
                        overrides, cfg.quick)


@dataclasses.dataclass(frozen=True)
class BoltedTrainer:
    """The ``role`` agent's learner set up behind a bolt (:func:`bolted_trainer`).

    Attributes:
      algo: its learner (:func:`role_algo`); env_name: the env's :func:`rbil_jax.make` name.
      env, params: the env without the bolt and its params; benv: the bolted env.
      config: the learner's config (:func:`role_config`); trainer: its trainer
        (``init``, ``update``, ``policy``, ``actor``).
    """

    algo: str
    env_name: str
    env: Any
    params: Any
    benv: BoltWrapper
    config: Any
    trainer: Any

    def trained(self, policy: Any, metrics: dict[str, np.ndarray], reason: str) -> Trained:
        """The :class:`Trained` of ``policy`` after training with ``metrics``."""
        return Trained(self.env_name, self.benv, self.env, self.params, self.algo, self.config,
                       policy, metrics, lambda greedy: self.trainer.actor(policy, greedy),
                       int(metrics["env_steps"][-1]), self.config.env_steps, reason)


def bolted_trainer(cfg: ImitationConfig, role: str, dfa: DFA,
                   overrides: dict | None = None, algo: str | None = None) -> BoltedTrainer:
    """The ``role`` agent's learner (``algo``, default :func:`role_algo`) on the game's
    ``role`` env (``"expert"`` or ``"learner"``) behind a bolt on ``dfa``: the env's preset
    for that learner with ``overrides`` (:func:`role_config`).

    Raises:
      ValueError: a tabular learner on an env without the tabular protocol, a bad override,
        a DFA over fluents the env lacks.
    """
    from rbil_jax.learners.registry import check_env, make_train

    algo = algo or role_algo(cfg, role)
    game = get_game(cfg.game)
    env, params = game.make_env(role, cfg.env_kwargs)
    env_name = game.env_name(role)
    check_env(algo, env, env_name)
    acfg = role_config(cfg, role, overrides, algo)
    benv = bolted(env, dfa, cfg, acfg.gamma)
    return BoltedTrainer(algo, env_name, env, params, benv, acfg,
                         make_train(algo, acfg, benv, params))


def train_bolted(cfg: ImitationConfig, role: str, dfa: DFA, key: jax.Array,
                 overrides: dict | None = None, checkpoint: Path | None = None,
                 progress: Progress = None, algo: str | None = None,
                 label: str | None = None) -> Trained:
    """The ``role`` agent's learner (``algo``, default :func:`role_algo`) behind a bolt on
    ``dfa`` (:func:`bolted_trainer`), trained in checkpointed chunks until the config's budget
    stops it; its metrics go to ``progress`` as stage ``label`` (default ``role``).

    Raises:
      ValueError: see :func:`bolted_trainer`.
    """
    b = bolted_trainer(cfg, role, dfa, overrides, algo)
    policy, metrics, reason = train_chunked(b.trainer, b.config.num_updates, key, checkpoint,
                                            cfg.chunk_updates, Monitor.of(progress),
                                            label or role, cfg.budget,
                                            target_check(cfg, b, dfa, key))
    return b.trained(policy, metrics, reason)


def target_check(cfg: ImitationConfig, b: BoltedTrainer, dfa: DFA,
                 key: jax.Array) -> TargetCheck | None:
    """The :class:`~rbil_jax.pipeline.training.TargetCheck` of the agent ``b`` trained with
    ``key`` behind a bolt on ``dfa``: ``cfg.target_check_episodes`` fresh episodes of its
    sampled actions on the bolted env, judged by ``dfa`` (one compiled rollout for every
    check), with a key drawn from ``key``; ``None`` with 0 episodes."""
    n = int(cfg.target_check_episodes)
    if n == 0:
        return None
    run = ro.rollout_fn(b.benv, b.params, lambda p, k, obs: b.trainer.actor(p, False)(k, obs), n)
    names = b.benv.fluent_names

    def play(policy: Any, k: jax.Array) -> float:
        return float(ro.judge(run(k, policy), dfa, names).mean())

    return TargetCheck(play, check_key(key))


def check_key(key: jax.Array) -> jax.Array:
    """The key of the target checks of an agent trained with ``key``."""
    return jax.random.fold_in(key, CHECK_SALT)


def train_probe_agent(cfg: ImitationConfig, dfa: DFA, key: jax.Array,
                      progress: Progress = None) -> Trained:
    """A refinement round's probe agent: ``cfg.refine_algo`` at its preset for the game's
    learner env (none of the learner's overrides), behind a bolt on ``dfa``, trained until the
    config's budget stops it (no checkpoint)."""
    return train_bolted(cfg, "learner", dfa, key, {}, None, progress, cfg.refine_algo, "probe")


def train_expert(cfg: ImitationConfig, true_dfa: DFA, key: jax.Array,
                 checkpoint: Path | None = None, progress: Progress = None) -> Trained:
    """Stage 1: the expert's learner (``cfg.expert_algo``) on the game's variant A with the
    true task bolt."""
    return train_bolted(cfg, "expert", true_dfa, key, checkpoint=checkpoint, progress=progress)


def collect_traces(cfg: ImitationConfig, expert: Trained, true_dfa: DFA,
                   key: jax.Array) -> Traces:
    """Stage 2: ``cfg.n_episodes`` expert episodes, a ``cfg.epsilon`` share of random actions
    (the last ``cfg.random_share`` of the episodes fully random), each stopped as
    ``cfg.trace_stop`` says, projected onto the fluents (empty steps dropped) and labelled by
    the true DFA; with ``cfg.fluent_noise`` the stored steps' fluents are flipped (the labels
    stay the true episodes'), with ``cfg.label_noise`` the labels."""
    n = int(cfg.n_episodes)
    n_random = int(round(cfg.random_share * n))
    eps = np.full(n, cfg.epsilon, np.float32)
    eps[n - n_random:] = 1.0
    n_actions = int(expert.env.action_space(expert.params).n)
    act = ro.explore(expert.actor(False), eps, n_actions)
    cenv = trace_env(expert.base_env, true_dfa, cfg, expert.config.gamma)
    episodes = ro.rollout(cenv, expert.params, act, key, n)
    whole = _label(episodes, true_dfa, cenv.fluent_names, False)
    traces = _noisy_traces(cfg, episodes, true_dfa, cenv.fluent_names)
    stats = {"episodes": n, "random_episodes": n_random,
             "episode_success_rate": len(whole.positive) / n, **traces.summary()}
    return Traces(traces, stats, episodes)


def _noisy_traces(cfg: ImitationConfig, episodes: ro.Episodes, dfa: DFA,
                  names: tuple[str, ...], salt: int = 0) -> TraceSet:
    """The labelled traces of ``episodes``, with the config's fluent and label noise (drawn
    from the run's seed and ``salt``: 0 for the expert's episodes)."""
    from rbil_jax.automata.traces import flip_fluents, flip_labels

    if not (cfg.fluent_noise or cfg.label_noise):
        return _label(episodes, dfa, names, cfg.prefixes)
    seed = cfg.seed + 7919 * salt
    observed = None
    if cfg.fluent_noise:
        observed = flip_fluents(episodes.fluents, cfg.fluent_noise, seed=seed + 1000,
                                lengths=episodes.lengths)
    traces = TraceSet.from_episodes(episodes.fluents, dfa, names, prefixes=cfg.prefixes,
                                    drop_empty=True, lengths=episodes.lengths,
                                    observed=observed, conflicts="keep")
    if cfg.label_noise:
        traces = flip_labels(traces, cfg.label_noise, seed=seed + 2000)
    return traces


def _label(episodes: ro.Episodes, dfa: DFA, names: tuple[str, ...], prefixes: bool) -> TraceSet:
    return TraceSet.from_episodes(episodes.fluents, dfa, names, prefixes=prefixes,
                                  drop_empty=True, lengths=episodes.lengths)


def learn(cfg: ImitationConfig, traces: TraceSet) -> Learned:
    """Stage 3: the bolt's DFA learned from the labelled traces."""
    from rbil_jax.automata.learn import learn_dfa

    dfa, info = learn_dfa(traces, **learner_options(cfg), return_info=True)
    return Learned(dfa, info)


def learner_options(cfg: ImitationConfig) -> dict[str, Any]:
    """The :func:`rbil_jax.learn_dfa` options of the config's DFA learner (with its
    ``dfa_options``)."""
    if cfg.algorithm == "lstar":
        return {"algorithm": "lstar", "oracle": cfg.oracle, "passive": cfg.passive,
                **cfg.dfa_options}
    return {"algorithm": cfg.algorithm, **cfg.dfa_options}


def confidence(cfg: ImitationConfig, traces: TraceSet) -> dict[str, Any]:
    """The learned DFA's confidence figures (:func:`rbil_jax.automata.confidence
    .dfa_confidence` with the config's learner and seed; 3 folds and 5 bootstrap resamples,
    so that it costs about eight times the learning), for the report. DFAs are compared up to
    their first acceptance, as the report judges the learned DFA."""
    from rbil_jax.automata.confidence import dfa_confidence

    opts = learner_options(cfg)
    return dfa_confidence(traces, opts.pop("algorithm"), seed=cfg.seed, folds=3, resamples=5,
                          until_accept=True, **opts)


def heldout_traces(cfg: ImitationConfig, true_dfa: DFA, key: jax.Array) -> TraceSet:
    """Traces of random variant-B play (stopped as ``cfg.trace_stop`` says), labelled by the
    true DFA with every prefix: the learned DFA's held-out test set."""
    env, params = get_game(cfg.game).make_env("learner", cfg.env_kwargs)
    benv = trace_env(env, true_dfa, cfg, 0.99)
    act = ro.random_actor(int(benv.action_space(params).n))
    return _label(ro.rollout(benv, params, act, key, int(cfg.heldout_episodes)), true_dfa,
                  benv.fluent_names, True)


def judge_dfa(cfg: ImitationConfig, learned: Learned, true_dfa: DFA, traces: TraceSet | None,
              key: jax.Array) -> dict[str, Any]:
    """The learned DFA against the true one: equivalence (over all symbols, over those the
    game produces, and up to the first acceptance, where the learner's bolt ends an episode)
    and the held-out accuracy on random variant-B play; with ``cfg.confidence`` and traces,
    the confidence figures a user can read without the true DFA (:func:`confidence`). The
    report's ``dfa`` entry."""
    from rbil_jax.automata.learn import dfa_report

    held = heldout_traces(cfg, true_dfa, key)
    rep = dfa_report(learned.dfa, true_dfa, held, learned.info)
    seen = seen_symbols(held, traces)
    eq_seen, cex_seen = equivalent(learned.dfa, true_dfa, symbols=seen)
    eq_stop, cex_stop = equivalent(stop_at_accept(learned.dfa), stop_at_accept(true_dfa),
                                   symbols=seen)
    return {
        "algorithm": learned.info.get("algorithm", cfg.algorithm),
        "oracle": cfg.oracle if cfg.algorithm == "lstar" else None,
        "n_states": int(learned.dfa.n_states),
        "equivalent": rep["equivalent"], "counterexample": rep["counterexample"],
        "equivalent_on_seen_symbols": bool(eq_seen),
        "counterexample_on_seen_symbols": _word(cex_seen), "seen_symbols": sorted(seen),
        "equivalent_until_accept": bool(eq_stop),
        "counterexample_until_accept": _word(cex_stop),
        "heldout_accuracy": rep["accuracy"], "heldout_bcr": rep["bcr"],
        "confidence": confidence(cfg, traces) if cfg.confidence and traces is not None
        else None,
        "report": rep, "info": learned.info,
    }


def _word(cex: Any) -> list[list[str]] | None:
    return None if cex is None else [sorted(v) for v in cex]


def seen_symbols(*trace_sets: TraceSet | None) -> set[int]:
    """The symbols that occur in ``trace_sets`` (``None`` skipped), plus the empty valuation
    0: DFAs that differ only on symbols no episode contains are equivalent for the bolt."""
    seen = {0}
    for t in trace_sets:
        if t is not None:
            seen |= set(t.alphabet())
    return seen


def train_learner(cfg: ImitationConfig, dfa: DFA, key: jax.Array,
                  checkpoint: Path | None = None, progress: Progress = None) -> Trained:
    """Stage 4: variant B with ``dfa`` (the learned one) as bolt: ``cfg.learner_algo`` on the
    game's learner env, or with ``cfg.learner == "continuous"`` brax's PPO on
    ``sapientino-continuous``.

    Raises:
      ValueError: the DFA is over fluents the learner's env lacks.
    """
    if cfg.learner == "continuous":
        return _train_continuous(cfg, dfa, progress)
    return train_bolted(cfg, "learner", dfa, key, checkpoint=checkpoint, progress=progress)


def _train_continuous(cfg: ImitationConfig, dfa: DFA, progress: Progress) -> Trained:
    """brax PPO, preset ``"rgb"`` (``"smoke"`` with ``cfg.quick``; ``cfg.learner_ppo``
    overrides its entries)."""
    from rbil_jax.learners.brax_ppo import BraxAsEnv, brax_actor, train_continuous

    monitor = Monitor.of(progress)

    def show(step: int, m: dict) -> None:
        monitor.advance(step, success=m.get("eval/episode_bolt_accepted", float("nan")),
                        ret=m.get("eval/episode_reward", float("nan")))

    res = train_continuous(dfa, "smoke" if cfg.quick else "rgb", seed=cfg.seed, progress=show,
                           **cfg.learner_ppo)
    env = BraxAsEnv(res.eval_env)
    hist = res.history
    metrics = {
        "env_steps": np.asarray([s for s, _ in hist]),
        "goal_success": np.asarray([m.get("eval/episode_bolt_accepted", np.nan) for _, m in hist]),
        "episode_return": np.asarray([m.get("eval/episode_reward", np.nan) for _, m in hist]),
    }
    monitor.metrics("learner", metrics)
    return Trained("sapientino-continuous", env, res.eval_env, env.default_params, "brax_ppo",
                   res.config, res.params, metrics,
                   lambda greedy: brax_actor(res, deterministic=greedy), int(res.steps),
                   int(res.steps), "budget")


def verdict(cfg: ImitationConfig, trained: Trained, true_dfa: DFA, key: jax.Array,
            learned_dfa: DFA | None = None) -> dict[str, Any]:
    """Stage 5: ``cfg.eval_episodes`` episodes of the policy as trained (sampled actions)
    judged by the **true** DFA (:func:`rollout.judged`); with ``learned_dfa`` the same episodes
    are also judged by it (``success_rate_learned_dfa``: a gap shows a shortcut exploited);
    ``success_rate_greedy``: as many episodes of argmax (deterministic) actions. Both sets are
    played in one rollout (the sampled first), so one program serves both."""
    n = int(cfg.eval_episodes)
    eps = play(cfg, trained, key)
    names = trained.env.fluent_names
    also = {"learned_dfa": learned_dfa} if learned_dfa is not None else None
    ev = ro.evaluated(eps.part(0, n), names, true_dfa, also)
    greedy = ro.judge(eps.part(n, 2 * n), true_dfa, names)
    return {**ev, "policy": "sampled", "success_rate_greedy": float(greedy.mean())}


def play(cfg: ImitationConfig, trained: Trained, key: jax.Array) -> ro.Episodes:
    """``2 * cfg.eval_episodes`` episodes of the policy on its bolted env, the first half with
    sampled actions, the second greedy, in one rollout (one program for the verdict and the
    probe)."""
    n = int(cfg.eval_episodes)
    sampled, greedy = trained.actor(False), trained.actor(True)

    def act(k: jax.Array, obs: jax.Array) -> jax.Array:
        k_sampled, k_greedy = jax.random.split(k)
        return jnp.concatenate([sampled(k_sampled, obs[:n]), greedy(k_greedy, obs[n:])])

    return ro.rollout(trained.env, trained.params, act, key, 2 * n)


@dataclasses.dataclass(frozen=True)
class Probe:
    """The learner's play labelled as the expert's episodes are: the learned DFA's
    counterexamples (:func:`probe`).

    Attributes:
      traces: the probe episodes' labelled traces (every prefix with ``cfg.prefixes``; the
        config's label and fluent noise), over the learner env's fluents.
      episodes: the number of probe episodes.
      false_accepts: the share of them that the learned DFA accepts and the labeller does not
        (a shortcut the learner found); false_rejects: the reverse.
      noise_share: the share of the learned DFA's accepted training traces that their labels
        reject (:func:`label_noise_share`: 0 for an exact learner; about the flip rate for a
        noise-tolerant one), the false accepts that label noise alone explains.
      refine: whether the false accepts beyond those, ``false_accepts - noise_share *
        (the share of probe episodes the learned DFA accepts)``, reach ``cfg.refine_share``.
    """

    traces: TraceSet
    episodes: int
    false_accepts: float
    false_rejects: float
    refine: bool
    noise_share: float = 0.0

    def entry(self) -> dict[str, Any]:
        """The report's figures of the probe (no traces)."""
        return {"episodes": self.episodes, "false_accepts": self.false_accepts,
                "false_rejects": self.false_rejects, "noise_share": self.noise_share,
                "refine": self.refine,
                "n_positive": len(self.traces.positive),
                "n_negative": len(self.traces.negative)}


def probe(cfg: ImitationConfig, trained: Trained, learned_dfa: DFA, true_dfa: DFA,
          key: jax.Array, salt: int = 1, noise_share: float = 0.0) -> Probe:
    """Play an agent trained on ``learned_dfa`` (:func:`play`, a key of its own), label its
    episodes with the task as the expert's are labelled (``true_dfa``, the config's noise
    seeded by ``salt``), and count the episodes on which the learned DFA and the labels
    disagree: the counterexamples an equivalence query would return, found where an agent
    rewarded by the learned DFA goes. ``noise_share`` (:func:`label_noise_share` of the
    training traces) discounts the false accepts that label noise explains."""
    from rbil_jax.automata.dfa import accepts_symbols

    eps = play(cfg, trained, key)
    names = trained.env.fluent_names
    whole = _noisy_traces(dataclasses.replace(cfg, prefixes=False), eps, true_dfa, names, salt)
    whole = whole.reordered(learned_dfa.fluents)
    d = learned_dfa.numpy()
    n = len(whole)
    fa = int(accepts_symbols(d, list(whole.negative)).sum()) if whole.negative else 0
    ta = int(accepts_symbols(d, list(whole.positive)).sum()) if whole.positive else 0
    fr = len(whole.positive) - ta
    traces = _noisy_traces(cfg, eps, true_dfa, names, salt)
    excess = (fa - noise_share * (fa + ta)) / n
    return Probe(traces, n, fa / n, fr / n, excess >= cfg.refine_share, float(noise_share))


def label_noise_share(traces: TraceSet, dfa: DFA) -> float:
    """The share of the traces ``dfa`` accepts that are labelled negative (0 when it accepts
    none): how often the labels reject what the learned DFA accepts on its own training data,
    the rate at which label noise alone makes a probe episode a false accept."""
    from rbil_jax.automata.dfa import accepts_symbols

    words, counts = traces.reordered(dfa.fluents).words_and_counts()  # each distinct trace once
    if not words:
        return 0.0
    pos, neg = counts[accepts_symbols(dfa.numpy(), words)].sum(axis=0)
    return float(neg / (neg + pos)) if neg + pos else 0.0


def greedy_episode(trained: Trained, key: jax.Array) -> list[str]:
    """The fluents of one episode of the greedy policy (:func:`rollout.episode_fluents`)."""
    return ro.episode_fluents(trained.env, trained.params, trained.actor(True), key)

"""The configuration of a pipeline run, and the learner configs it implies."""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import math
import numbers
from typing import Any

import numpy as np

from rbil_jax.automata.learn import (
    ALGORITHMS,
    NOISY,
    ORACLES,
    PASSIVE,
    check_options,
    learner_takes,
    noise_tolerant,
    tolerates_conflicts,
)
from rbil_jax.bolt import SHAPING_MODES
from rbil_jax.envs.base import LOGICS, Task
from rbil_jax.learners.ppo import PPOConfig
from rbil_jax.learners.presets import learner_preset, preset, with_overrides
from rbil_jax.learners.registry import TABULAR, check_algo, check_env, has_tabular
from rbil_jax.pipeline.games import get_game

#: the defaults of the :class:`ImitationConfig` fields a game may choose (``Game.defaults``):
#: RPNI with prefix labelling on episodes that run on after a failure, and training episodes
#: that run on in a failure too
LEARNING_DEFAULTS = {"algorithm": "rpni", "oracle": "open", "trace_stop": "accept",
                     "terminate_on": "accept"}
#: learner kinds (``ImitationConfig.learner``)
LEARNERS = ("grid", "continuous")
#: where collected episodes stop (``ImitationConfig.trace_stop``)
TRACE_STOPS = ("accept", "recover", "accept_or_fail")
#: the training bolts' terminations (``ImitationConfig.terminate_on``)
TERMINATIONS = ("accept", "accept_or_fail")
#: quick budgets (tests, notebooks, smoke runs): the whole pipeline in well under a minute
QUICK = dict(n_episodes=128, eval_episodes=64, heldout_episodes=64, target_check_episodes=64)
QUICK_PPO = dict(total_timesteps=16 * 32 * 6, num_envs=16, num_steps=32, num_minibatches=4)
#: the most episodes (``n_episodes``, ``eval_episodes``, ``heldout_episodes``) a run may ask for
MAX_EPISODES = 1_000_000
#: refinement rounds of a run that leaves ``ImitationConfig.refine_rounds`` ``None``, and the
#: most a run may ask for
REFINE_ROUNDS = 10
MAX_REFINE_ROUNDS = 50
_QUICK_TABLE = dict(total_timesteps=16 * 32 * 6, num_envs=16, num_steps=32)
#: the quick budgets of every learner (:data:`rbil_jax.learners.registry.ALGOS`)
QUICK_BY_ALGO = {"ppo": QUICK_PPO, "sarsa_lambda": _QUICK_TABLE, "q_crm": _QUICK_TABLE,
                 "dqn_crm": dict(_QUICK_TABLE, buffer_size=4096, learning_starts=256),
                 "rmax_crm": _QUICK_TABLE}


@dataclasses.dataclass(frozen=True)
class ImitationConfig:
    """Everything that determines a run: with the seed, the same config gives the same report.

    Attributes:
      game: a registered game (:func:`rbil_jax.pipeline.games.register_game`).
      task: a task name of the game (``None``: its default).
      formula, logic: a task given as a formula instead (``logic`` ``"ltlf"`` or ``"ldlf"``),
        over the game's fluents; ``task`` must then be ``None``.
      seed: the run's seed (expert, traces, learner and evaluation keys derive from it).
      algorithm, oracle, passive: the DFA learner (:func:`rbil_jax.learn_dfa`).
      dfa_options: the DFA learner's options (``learn_dfa``'s ``**options``), e.g.
        ``{"noise": 0.11}`` for L* with the vote oracle or for maxsat, ``{"time_limit": 60}``
        for maxsat; checked against the learner (algorithm and oracle) at once. The user's
        options go over the game's (``Game.defaults["dfa_options"]``), of which a learner gets
        those it takes (:func:`~rbil_jax.automata.learn.learner_takes`: e.g. ``sinks``
        goes to every learner but L*).
      prefixes: label every prefix of each episode too.
      label_noise: flip each collected trace's label with this probability (experiments with
        imperfect demonstrations: learn with a noise-tolerant ``algorithm``, ``"maxsat"`` or
        ``"edsm_noisy"``); fluent_noise: flip each fluent bit of each collected step with this
        probability (the labels stay the true episodes').
      confidence: store the learned DFA's confidence figures in the report
        (:func:`rbil_jax.automata.confidence.dfa_confidence`: cross-validated accuracy,
        bootstrap stability, the words resampled DFAs disagree on).
      n_episodes: expert episodes collected for traces.
      epsilon: share of random actions in the expert's episodes.
      random_share: share of episodes played by a uniformly random policy.
      goal_reward: the bolt's reward on acceptance (expert and learner).
      shaping: the bolt's shaping (:data:`rbil_jax.bolt.SHAPING_MODES`), expert and learner.
      fail_reward: the bolt's reward on entering a rejecting sink.
      terminate_on: the training bolts' termination (:data:`TERMINATIONS`; with ``"accept"``
        a failed episode runs on in the sink until the horizon, with ``"accept_or_fail"`` it
        ends there). Evaluation always stops at acceptance or failure.
      trace_stop: where collected (and held-out) episodes stop (:data:`TRACE_STOPS`):
        ``"accept"`` at the goal or the horizon, so they run on after a failure and the
        negatives show what follows a wrong step; ``"recover"`` as ``"accept"``, but the
        expert's bolt ignores a failing step, so after a wrong step the expert goes on with
        the task and the negatives include "a wrong step, then the whole task" (the labels are
        still the true DFA's); ``"accept_or_fail"`` also at the first failure.
      refine_rounds: the most refinement rounds before the learner trains. A round trains a
        probe agent (``refine_algo``) on the learner's env behind the learned bolt, labels
        its play with the task as the expert's episodes are labelled, and where the learned
        DFA accepts a ``refine_share`` of those episodes that the labels reject (a shortcut
        the expert's traces did not rule out) adds them to the traces and relearns the DFA
        (0: never; ``None``: :data:`REFINE_ROUNDS`, or 0 with ``quick``, where a probe agent
        on a tiny budget finds nothing).
      refine_share: the share of probe episodes accepted by the learned DFA and rejected by
        the labels, beyond those that label noise explains (the learned DFA's own rate of
        such traces in its training set, :func:`~rbil_jax.pipeline.stages.label_noise_share`),
        at which a round refines, in ``(0, 1]``.
      refine_algo: the probe agent's learner (:data:`rbil_jax.learners.registry.ALGOS`;
        ``None``: ``"q_crm"`` where the learner's env has the tabular protocol, else
        ``learner_algo``), at its preset for the learner's env.
      eval_episodes: learner episodes judged by the true DFA (and the probe's episodes).
      heldout_episodes: random variant-B episodes for the learned DFA's held-out accuracy.
      expert_algo, learner_algo: each agent's learner (:data:`rbil_jax.learners.registry
        .ALGOS`): ``"ppo"``, ``"sarsa_lambda"``, ``"q_crm"``, ``"dqn_crm"`` or
        ``"rmax_crm"``; the tabular ones need the game's env to have the tabular protocol.
      expert_ppo, learner_ppo: overrides on the env's preset of the agent's learner (a
        ``PPOConfig`` for PPO, else that learner's config:
        :func:`rbil_jax.learners.presets.learner_preset`, :func:`~rbil_jax.learners.presets
        .with_overrides`), over the game's own (``Game.defaults``).
      env_overrides: ``make`` overrides for both variants (e.g. breakout ``cols``), on top of
        what the task needs (:attr:`env_kwargs`).
      target_success, patience: when expert and learner stop training before their preset's
        maximum (:class:`rbil_jax.pipeline.training.Budget`): the training goal success over
        the last window of updates reaches ``target_success``, or it has not risen for a
        ``patience`` share of the maximum updates.
      target_check_episodes: before a stop at ``target_success``, this many fresh episodes of
        the policy training would return, judged by the agent's own bolt, must reach it too
        (:class:`~rbil_jax.pipeline.training.TargetCheck`), else training goes on; 0: no check
        (the training success alone stops it).
      quick: tiny budgets (:data:`QUICK`, :data:`QUICK_PPO`), for tests and smoke runs.
      chunk_updates: PPO updates between checkpoints.
      learner: ``"grid"`` (the game's variant B, PPO) or ``"continuous"`` (sapientino only:
        the brax robot ``sapientino-continuous`` trained with brax's PPO).

    ``algorithm``, ``oracle``, ``trace_stop`` and ``terminate_on`` left ``None`` take the game's
    default (``Game.defaults``, else :data:`LEARNING_DEFAULTS`); with ``quick`` the episode
    counts are capped by :data:`QUICK`. The resolved values are what :meth:`to_dict` and
    :meth:`digest` record.

    Raises:
      ValueError: a value of the wrong type (an ``int`` field given a float or a bool, NaN or
        infinity for a number), an unknown game, task or choice (the valid ones named), a
        formula that does not parse or is over fluents the game lacks, a count outside
        ``[1, MAX_EPISODES]``, a share outside ``[0, 1]``, a bad ``expert_ppo`` /
        ``learner_ppo`` override (:func:`ppo_config`).
    """

    game: str = "sapientino"
    task: str | None = None
    formula: str | None = None
    logic: str = "ltlf"
    seed: int = 0
    algorithm: str | None = None
    oracle: str | None = None
    passive: str = "rpni"
    dfa_options: dict = dataclasses.field(default_factory=dict)
    prefixes: bool = True
    label_noise: float = 0.0
    fluent_noise: float = 0.0
    confidence: bool = True
    n_episodes: int = 2000
    epsilon: float = 0.3
    random_share: float = 0.2
    goal_reward: float = 30.0
    shaping: str = "progress"
    fail_reward: float = 0.0
    terminate_on: str | None = None
    trace_stop: str | None = None
    refine_rounds: int | None = None
    refine_share: float = 0.05
    refine_algo: str | None = None
    eval_episodes: int = 1000
    heldout_episodes: int = 1000
    expert_algo: str = "ppo"
    learner_algo: str = "ppo"
    expert_ppo: dict = dataclasses.field(default_factory=dict)
    learner_ppo: dict = dataclasses.field(default_factory=dict)
    env_overrides: dict = dataclasses.field(default_factory=dict)
    target_success: float = 0.97
    patience: float = 0.3
    target_check_episodes: int = 500
    quick: bool = False
    chunk_updates: int = 20
    learner: str = "grid"

    def __post_init__(self):
        _check_types(self)
        game = get_game(self.game)
        for name, value in LEARNING_DEFAULTS.items():  # None: the game's default
            if getattr(self, name) is None:
                object.__setattr__(self, name, game.defaults.get(name, value))
        for name in ("expert_ppo", "learner_ppo"):  # the user's over the game's
            object.__setattr__(self, name, {**game.defaults.get(name, {}), **getattr(self, name)})
        object.__setattr__(self, "dfa_options", {**self._game_dfa_options(game),
                                                 **self.dfa_options})
        if self.quick:
            for name, cap in QUICK.items():
                object.__setattr__(self, name, min(cap, getattr(self, name)))
        if self.formula is not None and self.task is not None:
            raise ValueError("give a task name or a formula, not both")
        if self.logic not in LOGICS:
            raise ValueError(f"unknown logic {self.logic!r}; valid: {list(LOGICS)}")
        self.task_spec.dfa()  # an unknown task, a bad formula, unknown fluents: ValueError
        for name, valid in (("algorithm", ALGORITHMS), ("oracle", ORACLES),
                            ("passive", PASSIVE), ("shaping", SHAPING_MODES),
                            ("trace_stop", TRACE_STOPS), ("terminate_on", TERMINATIONS),
                            ("learner", LEARNERS)):
            if getattr(self, name) not in valid:
                raise ValueError(f"unknown {name} {getattr(self, name)!r}; valid: {list(valid)}")
        if self.learner == "continuous" and self.game != "sapientino":
            raise ValueError(f"learner 'continuous' exists for sapientino only, not {self.game!r}")
        if self.refine_rounds is None:
            object.__setattr__(self, "refine_rounds", 0 if self.quick else REFINE_ROUNDS)
        self._check_algos(game)
        for role in ("expert", "learner"):  # a bad override fails now, not at its stage
            if role == "expert" or self.learner == "grid":
                agent_config(getattr(self, f"{role}_algo"), game.env_name(role),
                             getattr(self, f"{role}_ppo"), self.quick)
        for name, lo in (("n_episodes", 1), ("eval_episodes", 1), ("heldout_episodes", 1),
                         ("chunk_updates", 1), ("target_check_episodes", 0)):
            if not lo <= int(getattr(self, name)) <= MAX_EPISODES:
                raise ValueError(f"{name} must be in [{lo}, {MAX_EPISODES}], got "
                                 f"{getattr(self, name)}")
        check_options(self.algorithm, self.oracle, self.passive, self.dfa_options)
        if (self.label_noise or self.fluent_noise) and not tolerates_conflicts(self.algorithm,
                                                                              self.oracle):
            alg, oracle = noise_tolerant(self.algorithm, self.oracle)
            form = f"--algorithm {alg}" + (f" --oracle {oracle}" if alg == "lstar" else "")
            raise ValueError(f"label_noise / fluent_noise make conflicting traces: learn with a "
                             f"noise-tolerant algorithm ({', '.join(NOISY)}, or lstar with "
                             f"oracle 'vote'), not {self.algorithm!r}; {self.algorithm!r}'s "
                             f"noise-tolerant form is {form}")
        if not 0 <= int(self.refine_rounds) <= MAX_REFINE_ROUNDS:
            raise ValueError(f"refine_rounds must be in [0, {MAX_REFINE_ROUNDS}], got "
                             f"{self.refine_rounds}")
        if not 0.0 < float(self.refine_share) <= 1.0:
            raise ValueError(f"refine_share must be in (0, 1], got {self.refine_share}")
        for name in ("epsilon", "random_share", "target_success", "patience", "label_noise",
                     "fluent_noise"):
            if not 0.0 <= float(getattr(self, name)) <= 1.0:
                raise ValueError(f"{name} must be in [0, 1], got {getattr(self, name)}")

    def _game_dfa_options(self, game: Any) -> dict:
        """The game's ``dfa_options`` that the DFA learner takes (none for an unknown one,
        which the checks then name)."""
        if not (isinstance(self.algorithm, str) and self.algorithm in ALGORITHMS):
            return {}
        takes = learner_takes(self.algorithm, self.oracle, self.passive)
        return {k: v for k, v in game.defaults.get("dfa_options", {}).items() if k in takes}

    def _check_algos(self, game: Any) -> None:
        """Each agent's learner is known, and a tabular one has the tabular protocol."""
        for role in ("expert", "learner"):
            algo = getattr(self, f"{role}_algo")
            check_algo(algo, f"{role}_algo")
            if role == "learner" and self.learner == "continuous" and algo != "ppo":
                raise ValueError(f"learner 'continuous' trains with brax's PPO; learner_algo "
                                 f"must be 'ppo', not {algo!r}")
            if algo in TABULAR and not (role == "learner" and self.learner == "continuous"):
                env, _ = game.make_env(role, self.env_kwargs)
                check_env(algo, env, game.env_name(role))
        env, _ = game.make_env("learner", self.env_kwargs)  # the probe agents' env
        if self.refine_algo is None:  # the learners are checked: resolve, then check
            object.__setattr__(self, "refine_algo",
                               "q_crm" if has_tabular(env) else self.learner_algo)
        check_algo(self.refine_algo, "refine_algo")
        check_env(self.refine_algo, env, game.env_name("learner"))

    @functools.cached_property
    def task_spec(self) -> Task:
        """The run's task: the game's ``task`` (its default when ``None``), or ``formula``
        read over the fluents of the game's envs (under ``env_overrides``), named
        ``"formula"``.

        Raises:
          ValueError: an unknown task name.
        """
        game = get_game(self.game)
        if self.formula is None:
            return game.task(self.task)
        env, _ = game.make_env("expert", self.env_overrides)
        return Task(name="formula", formula=self.formula, logic=self.logic,
                    fluents=tuple(env.fluent_names), description="given as a formula")

    @property
    def task_name(self) -> str:
        return self.task_spec.name

    @property
    def env_kwargs(self) -> dict[str, Any]:
        """``make`` overrides of both variants: what the task needs (e.g. ``n_colors=4`` for
        Sapientino's ``seq4``), then ``env_overrides`` (which win)."""
        return {**self.task_spec.env_overrides, **self.env_overrides}

    @property
    def budget(self):
        """The :class:`~rbil_jax.pipeline.training.Budget` of expert and learner training."""
        from rbil_jax.pipeline.training import Budget

        return Budget(target=self.target_success, patience=self.patience)

    @classmethod
    def from_dict(cls, d: Any) -> ImitationConfig:
        """The config of a dict of its fields (e.g. ``config.json``'s ``"config"``).

        Raises:
          ValueError: not a dict, an unknown field (the valid ones named), or a bad value.
        """
        if not isinstance(d, dict):
            raise ValueError(f"a config must be a dict of fields, got {type(d).__name__}")
        names = [f.name for f in dataclasses.fields(cls)]
        unknown = sorted(str(k) for k in d if k not in names)
        if unknown:
            raise ValueError(f"unknown config field(s) {unknown}; valid: {names}")
        return cls(**d)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    def digest(self) -> str:
        """A short hash of the config (resume refuses a run directory of another config)."""
        return hashlib.sha256(json.dumps(self.to_dict(), sort_keys=True).encode()).hexdigest()[:16]


_KINDS = {  # a field's annotation -> (check, what it must be)
    "str": (lambda v: isinstance(v, str), "a string"),
    "str | None": (lambda v: v is None or isinstance(v, str), "a string or None"),
    "int | None": (lambda v: v is None or _KINDS["int"][0](v), "an integer (64-bit) or None"),
    "int": (lambda v: isinstance(v, numbers.Integral) and not isinstance(v, bool)
            and -(2 ** 63) <= v < 2 ** 63, "an integer (64-bit)"),
    "float": (lambda v: isinstance(v, numbers.Real) and not isinstance(v, bool)
              and math.isfinite(v), "a finite number"),
    "bool": (lambda v: isinstance(v, bool | np.bool_), "a boolean"),
    "dict": (lambda v: isinstance(v, dict) and all(isinstance(k, str) for k in v),
             "a dict with string keys"),
}


def _check_types(cfg: ImitationConfig) -> None:
    """Raise ``ValueError`` naming the first field of ``cfg`` whose value has the wrong type
    (NaN and infinity are no number here)."""
    for f in dataclasses.fields(cfg):
        check, what = _KINDS[f.type]
        value = getattr(cfg, f.name)
        if not check(value):
            raise ValueError(f"ImitationConfig.{f.name} must be {what}, got "
                             f"{type(value).__name__} {str(value)[:80]!r}")


def agent_config(algo: str, env_name: str, overrides: dict, quick: bool) -> Any:
    """The preset config of learner ``algo`` for ``env_name``
    (:func:`rbil_jax.learners.presets.learner_preset`), with its quick budget
    (:data:`QUICK_BY_ALGO`) under ``quick``, then ``overrides``.

    Raises:
      ValueError: an unknown learner, or an unknown or bad override.
    """
    check_algo(algo)
    base = learner_preset(algo, env_name)
    if quick:
        base = base.replace(**QUICK_BY_ALGO[algo])
    return with_overrides(base, overrides)


def ppo_config(env_name: str, overrides: dict, quick: bool) -> PPOConfig:
    """The preset ``PPOConfig`` of ``env_name`` (:func:`rbil_jax.learners.presets.preset`),
    with :data:`QUICK_PPO` under ``quick``, then ``overrides``.

    Raises:
      ValueError: an unknown or bad override.
    """
    base = preset(env_name)
    if quick:
        base = base.replace(**QUICK_PPO)
    return with_overrides(base, overrides)

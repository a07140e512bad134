"""``imitate``: the pipeline's stages in order, each written to the run folder and resumed
from it."""

from __future__ import annotations

import dataclasses
import platform
import shutil
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import jax
import numpy as np

from rbil_jax.automata.dfa import DFA
from rbil_jax.automata.traces import TraceSet
from rbil_jax.io import atomic_write_json, read_json, strict
from rbil_jax.pipeline import stages
from rbil_jax.pipeline.artifacts import dfa_png, write_artifacts
from rbil_jax.pipeline.config import ImitationConfig
from rbil_jax.pipeline.games import get_game
from rbil_jax.pipeline.loggers import make_loggers
from rbil_jax.pipeline.monitor import JsonlLogger, Monitor, report_figures
from rbil_jax.pipeline.rollout import Episodes
from rbil_jax.pipeline.training import CHECK


@dataclasses.dataclass
class Report:
    """The result of :func:`imitate`: ``data`` is what ``report.json`` holds; the DFAs, traces
    and trained policies are kept for further use (``None`` where a stage was resumed from
    disk or skipped)."""

    data: dict
    true_dfa: DFA
    learned_dfa: DFA
    traces: TraceSet | None
    expert: stages.Trained | None = None
    learner: stages.Trained | None = None
    out_dir: Path | None = None
    episodes: Episodes | None = None  # the raw expert episodes

    def __getitem__(self, dotted: str) -> Any:
        """``report["learner.success_rate"]``: a value by dotted key."""
        node: Any = self.data
        for part in dotted.split("."):
            node = node[part]
        return node


class RunDir:
    """A run's output folder (``None``: nothing is written): artifact paths and checks."""

    def __init__(self, out: str | Path | None, cfg: ImitationConfig, resume: bool):
        self.out = None if out is None else Path(out)
        self.resume = resume
        if self.out is None:
            return
        self.out.mkdir(parents=True, exist_ok=True)
        check_resume(self.out, cfg, resume)
        for tmp in self.out.rglob(".*.tmp"):  # an atomic write a killed run left half done
            tmp.unlink(missing_ok=True)
        if not resume:  # a fresh run never picks up a stale checkpoint
            shutil.rmtree(self.out / "checkpoints", ignore_errors=True)
        atomic_write_json(self.out / "config.json", {"config": cfg.to_dict(),
                                                     "digest": cfg.digest()})

    def path(self, name: str) -> Path | None:
        return None if self.out is None else self.out / name

    def checkpoint(self, name: str) -> Path | None:
        return None if self.out is None else self.out / "checkpoints" / f"{name}.msgpack"

    def resumable(self, *names: str) -> bool:
        """Whether a resumed run finds every one of ``names`` written."""
        return self.resume and self.out is not None and all(
            (self.out / n).exists() for n in names)

    def write_json(self, name: str, obj: Any) -> None:
        if self.out is not None:
            atomic_write_json(self.out / name, obj)

    def write_dfa(self, name: str, dfa: DFA) -> None:
        if self.out is not None:
            dfa.to_json(str(self.out / name), indent=2)


def check_resume(out: Path, cfg: ImitationConfig, resume: bool) -> None:
    """Refuse to resume a folder of another configuration, or to overwrite a finished run.

    Raises:
      ValueError: either case, naming the folder.
    """
    path = out / "config.json"
    if not path.exists():
        return
    saved = read_json(path)
    if not isinstance(saved, dict):
        raise ValueError(f"{path} is not a run's config (a JSON object)")
    if resume and saved.get("digest") != cfg.digest():
        raise ValueError(f"{out} holds a run of another configuration; resume it with the same "
                         "options or choose another --out")
    if not resume and (out / "report.json").exists():
        raise ValueError(f"{out} already holds a finished run; use --resume or another --out")


def resolve_config(game: str | ImitationConfig, config: ImitationConfig | dict | None
                   ) -> ImitationConfig:
    """The run's :class:`ImitationConfig` from :func:`imitate`'s first two arguments."""
    if isinstance(game, ImitationConfig):
        return game
    if isinstance(config, ImitationConfig):
        return dataclasses.replace(config, game=game)
    return ImitationConfig.from_dict({**(config or {}), "game": game})


def versions() -> dict[str, str]:
    import flax
    import optax

    import rbil_jax

    return {
        "rbil_jax": rbil_jax.__version__, "jax": jax.__version__, "flax": flax.__version__,
        "optax": optax.__version__, "numpy": np.__version__,
        "python": sys.version.split()[0], "platform": platform.platform(),
        "backend": jax.default_backend(),
    }


#: which of a run's keys (:func:`run_keys`) trains each agent
TRAIN_KEYS = {"expert": 0, "learner": 4}


def run_keys(cfg: ImitationConfig) -> jax.Array:
    """The run's six keys, from its seed: expert training, expert verdict, traces, held-out
    traces, learner training, learner verdict (and artifacts)."""
    return jax.random.split(jax.random.PRNGKey(cfg.seed), 6)


def train_key(cfg: ImitationConfig, role: str) -> jax.Array:
    """The key that trains the ``role`` agent (``"expert"`` or ``"learner"``)."""
    return run_keys(cfg)[TRAIN_KEYS[role]]


class _Clock:
    """Wall time per stage, in the order they ran."""

    def __init__(self):
        self.timings: dict[str, float] = {}
        self._t0 = 0.0

    def start(self) -> None:
        self._t0 = time.perf_counter()

    def stop(self, name: str) -> None:
        """Add the time since :meth:`start` to stage ``name`` (a stage may run in rounds)."""
        self.timings[name] = self.timings.get(name, 0.0) + time.perf_counter() - self._t0


def imitate(
    game: str | ImitationConfig = "sapientino",
    config: ImitationConfig | dict | None = None,
    out_dir: str | Path | None = None,
    resume: bool = False,
    progress: Any = None,
    traces: TraceSet | None = None,
    learned_dfa: DFA | None = None,
    artifacts: bool = True,
    loggers: Sequence[Any] = (),
) -> Report:
    """Run the whole pipeline for ``game`` and return its :class:`Report`.

    Args:
      game: a game name (or a full :class:`ImitationConfig`).
      config: an ``ImitationConfig`` or a dict of its fields (``game`` taken from ``game``).
      out_dir: where artifacts go (None: nothing written).
      resume: reuse the stages already written in ``out_dir`` (same config required).
      progress: where progress goes: a :class:`~rbil_jax.pipeline.monitor.Monitor` or
        display (e.g. progress bars), a function receiving lines (e.g. ``print``), or None.
      traces: use these labelled traces instead of collecting them (the expert is skipped).
      learned_dfa: use this DFA as the bolt instead of learning one (skips expert and traces).
      artifacts: also write the DOT/SVG picture, curves.png and learner.gif.
      loggers: more :class:`~rbil_jax.pipeline.monitor.Logger` s, or their names
        (``"tensorboard"``, ``"wandb"``, ``"csv"``: :func:`rbil_jax.pipeline.loggers
        .make_loggers`, written into ``out_dir``); with ``out_dir``, a
        :class:`~rbil_jax.pipeline.monitor.JsonlLogger` always writes ``metrics.jsonl``.

    Raises:
      ValueError: a bad config, a resume over another config, or traces/DFA over fluents other
        than the task's.
    """

    cfg = resolve_config(game, config)
    run = RunDir(out_dir, cfg, resume)
    extra = [JsonlLogger(run.path("metrics.jsonl"))] if run.out is not None else []
    if run.out is None and any(isinstance(lg, str) for lg in loggers):
        raise ValueError("loggers given by name write into the run folder: give out_dir")
    made = make_loggers(list(loggers), run.out) if run.out is not None else list(loggers)
    say = Monitor.of(progress, [*made, *extra])
    try:
        return _imitate(cfg, run, say, traces, learned_dfa, artifacts)
    finally:
        say.close()


@dataclasses.dataclass
class _Early:
    """What stages 1-3 (or the user's traces or DFA) leave for the rest of a run."""

    keys: jax.Array
    clock: _Clock
    true_dfa: DFA
    data: dict
    expert: stages.Trained | None
    collected: stages.Traces | None
    traces: TraceSet | None
    learned: stages.Learned
    #: the learner, when the last probe round's agent was it (:func:`_refined_dfa`)
    ready_learner: stages.Trained | None = None


def _first_stages(cfg: ImitationConfig, run: RunDir, say: Monitor, traces: TraceSet | None,
                  learned_dfa: DFA | None) -> _Early:
    """The task and its true DFA, then stages 1-3, each written to the run folder."""
    keys = run_keys(cfg)
    clock = _Clock()
    task, true_dfa = stages.true_task(cfg)
    say.stage("task", f"{cfg.game}: task {task.name!r} ({task.logic}) -> true DFA "
              f"{true_dfa.n_states} states over {list(true_dfa.fluents)}")
    run.write_dfa("true_dfa.json", true_dfa)
    data: dict[str, Any] = {
        "game": cfg.game,
        "task": {"name": task.name, "formula": task.formula, "logic": task.logic,
                 "fluents": list(task.fluents), "env_overrides": dict(task.env_overrides)},
        "config": cfg.to_dict(), "seed": cfg.seed, "versions": versions(),
    }
    expert, collected = _expert_and_traces(cfg, run, keys, true_dfa, traces, learned_dfa,
                                           data, clock, say)
    traces = collected.traces if collected is not None else traces
    learned = _learned_dfa(cfg, run, traces, learned_dfa, true_dfa, data, clock, say)
    return _Early(keys, clock, true_dfa, data, expert, collected, traces, learned)


def learn_bolt(game: str | ImitationConfig = "sapientino",
               config: ImitationConfig | dict | None = None, out_dir: str | Path | None = None,
               resume: bool = False, progress: Any = None) -> DFA:
    """Stages 1-3 of :func:`imitate` alone (the expert, its traces, the DFA learned from them)
    and the probe rounds after them, written into ``out_dir`` as ``imitate`` writes them;
    ``imitate(..., resume=True)`` on the same folder goes on from there. Arguments as
    :func:`imitate`'s.

    Returns:
      the learned DFA the learner trains on (after the probe rounds).

    Raises:
      ValueError: see :func:`imitate`.
    """
    cfg = resolve_config(game, config)
    run = RunDir(out_dir, cfg, resume)
    say = Monitor.of(progress, [JsonlLogger(run.path("metrics.jsonl"))]
                     if run.out is not None else [])
    try:
        return _refined_dfa(cfg, run, _first_stages(cfg, run, say, None, None), say)[0].dfa
    finally:
        say.close()


def _imitate(cfg: ImitationConfig, run: RunDir, say: Monitor, traces: TraceSet | None,
             learned_dfa: DFA | None, artifacts: bool) -> Report:
    early = _first_stages(cfg, run, say, traces, learned_dfa)
    keys, clock, true_dfa, data = early.keys, early.clock, early.true_dfa, early.data
    expert, collected = early.expert, early.collected
    learned, traces = _refined_dfa(cfg, run, early, say)
    clock.start()
    data["dfa"] = {"source": data.pop("_dfa_source"),
                   **stages.judge_dfa(cfg, learned, true_dfa, traces, keys[3])}
    clock.stop("heldout")
    _say_dfa(say, data["dfa"])
    say.figures("dfa", {k: v for k, v in data["dfa"].items()
                        if isinstance(v, bool | int | float | str) or v is None})
    if any(not isinstance(lg, JsonlLogger) for lg in say.loggers):  # a picture costs ~1 s
        say.image("learned_dfa", dfa_png(learned.dfa))
    learner = _learner(cfg, run, learned.dfa, early, say)
    clock.timings["total"] = float(sum(clock.timings.values()))
    data["timings_s"] = clock.timings
    data = strict(data)  # as report.json holds it: null where a figure is undefined
    report = Report(data, true_dfa, learned.dfa, traces, expert, learner, run.out,
                    collected.episodes if collected is not None else None)
    if run.out is not None:
        run.write_json("report.json", data)
        if artifacts:
            write_artifacts(report, keys[5])
    say.figures("report", report_figures(data))
    say.summary(report)
    return report


def _expert_and_traces(cfg, run: RunDir, keys, true_dfa: DFA, traces: TraceSet | None,
                       learned_dfa: DFA | None, data: dict, clock: _Clock, say):
    """Stages 1-2 (or the user's traces): ``(expert Trained | None, Traces | None)``; fills
    ``data["expert"]`` and ``data["traces"]``."""
    if learned_dfa is not None or traces is not None:
        data["expert"] = None
        data["traces"] = None
        if traces is not None:
            stages.check_fluents("traces", traces.fluents, true_dfa.fluents)
            data["traces"] = {"source": "user", **traces.summary()}
            if run.out is not None:
                traces.save(str(run.path("traces.json")))
        return None, None
    if run.resumable("traces.json", "expert.json"):
        saved = read_json(run.path("expert.json"))
        data["expert"], data["traces"] = saved["expert"], saved["traces"]
        clock.timings.update(saved["timings_s"])
        say.note("expert and traces: resumed from disk")
        loaded = TraceSet.load(str(run.path("traces.json")))
        return None, stages.Traces(loaded, data["traces"], None)
    clock.start()
    say.stage("expert", f"stage 1/5: expert {cfg.expert_algo} on "
              f"{get_game(cfg.game).env_name('expert')} with the true bolt",
              _max_steps(cfg, "expert"))
    expert = stages.train_expert(cfg, true_dfa, keys[TRAIN_KEYS["expert"]],
                                 run.checkpoint("expert"), say)
    ev = stages.verdict(cfg, expert, true_dfa, keys[1])
    clock.stop("expert")
    data["expert"] = trained_entry(expert, ev)
    say.note(f"expert success (true DFA): {ev['success_rate']:.3f} after "
             f"{expert.env_steps:,} env steps (stopped: {expert.stop_reason})")
    say.figures("expert", _scalars(data["expert"]))
    clock.start()
    say.stage("traces", f"stage 2/5: {cfg.n_episodes} expert episodes (epsilon {cfg.epsilon}, "
              f"random share {cfg.random_share}) -> labelled traces")
    collected = stages.collect_traces(cfg, expert, true_dfa, keys[2])
    clock.stop("traces")
    data["traces"] = collected.stats
    say.note(f"traces: {collected.stats['n_positive']} positive, "
             f"{collected.stats['n_negative']} negative")
    say.figures("traces", _scalars(collected.stats))
    if run.out is not None:
        collected.traces.save(str(run.path("traces.json")))
        run.write_json("expert.json", {
            "expert": data["expert"], "traces": data["traces"],
            "timings_s": {k: clock.timings[k] for k in ("expert", "traces")}})
    return expert, collected


def _learned_dfa(cfg, run: RunDir, traces: TraceSet | None, given: DFA | None, true_dfa: DFA,
                 data: dict, clock: _Clock, say) -> stages.Learned:
    """Stage 3 (or the user's DFA), resumed from ``learned_dfa.json`` + ``dfa_info.json``."""
    if given is not None:
        stages.check_fluents("DFA", given.fluents, true_dfa.fluents)
        data["_dfa_source"] = "user"
        run.write_dfa("learned_dfa.json", given)
        return stages.Learned(given, {"algorithm": "user"})
    data["_dfa_source"] = "learned"
    if run.resumable("learned_dfa.json", "dfa_info.json"):
        info = read_json(run.path("dfa_info.json"))
        clock.timings["dfa"] = info.pop("_time_s")
        say.note("learned DFA: resumed from disk")
        return stages.Learned(DFA.from_json(str(run.path("learned_dfa.json"))), info)
    clock.start()
    say.stage("dfa", f"stage 3/5: learning the DFA ({cfg.algorithm}"
              f"{', oracle ' + cfg.oracle if cfg.algorithm == 'lstar' else ''})")
    learned = stages.learn(cfg, traces)
    clock.stop("dfa")
    run.write_dfa("learned_dfa.json", learned.dfa)
    run.write_json("dfa_info.json", {**learned.info, "_time_s": clock.timings["dfa"]})
    return learned


def _say_dfa(say: Monitor, d: dict) -> None:
    say.note(f"learned DFA: {d['n_states']} states, equivalent to the true DFA: "
             f"{d['equivalent']} (up to the first acceptance, on the game's symbols: "
             f"{d['equivalent_until_accept']}), held-out accuracy {d['heldout_accuracy']:.3f}")


def _scalars(d: dict) -> dict[str, Any]:
    """The scalar entries of a report entry, nested ones by dotted key (no curves)."""
    return report_figures({k: v for k, v in d.items() if k != "curve"})


def _max_steps(cfg: ImitationConfig, role: str) -> int | None:
    """The env steps the ``role``'s training takes at most (the bar's length)."""
    if role == "learner" and cfg.learner == "continuous":
        return None
    return stages.role_config(cfg, role).env_steps


def _refined_dfa(cfg, run: RunDir, early: _Early, say) -> tuple[stages.Learned, TraceSet | None]:
    """Up to ``cfg.refine_rounds`` refinement rounds on stage 3's DFA: a probe agent trained
    behind the learned bolt (:func:`stages.train_probe_agent`), its play labelled by the task
    (:func:`stages.probe`) and, where the learned DFA accepts too many episodes the labels
    reject, those traces added (``probe_r<k>.json``) and the DFA relearned
    (``learned_dfa_r<k>.json``). Returns the last DFA and the traces it was learned from;
    ``data["refinement"]`` records each round."""
    learned, traces, data, clock = early.learned, early.traces, early.data, early.clock
    rounds: list[dict[str, Any]] = []
    data["refinement"] = {"max_rounds": cfg.refine_rounds, "share": cfg.refine_share,
                          "algo": cfg.refine_algo, "rounds": rounds}
    if traces is None or data["_dfa_source"] == "user":
        return learned, traces
    if run.resumable("refinement.json"):
        return _resumed_refinement(run, early, traces, say)
    key = jax.random.fold_in(early.keys[TRAIN_KEYS["learner"]], 1000)
    # a probe agent of the learner's own learner is the learner: its key, config and budget,
    # so that when the DFA stands it need not be trained again
    as_learner = cfg.refine_algo == cfg.learner_algo and cfg.learner == "grid"
    bar = stages.role_config(cfg, "learner", None if as_learner else {}, cfg.refine_algo)
    for r in range(1, cfg.refine_rounds + 1):
        clock.start()
        say.stage("probe", f"refinement {r}/{cfg.refine_rounds}: {cfg.refine_algo} probe agent "
                  f"on {get_game(cfg.game).env_name('learner')} with the learned bolt",
                  bar.env_steps)
        agent = (stages.train_learner(cfg, learned.dfa, early.keys[TRAIN_KEYS["learner"]],
                                      None, say) if as_learner else
                 stages.train_probe_agent(cfg, learned.dfa, jax.random.fold_in(key, r), say))
        pr = stages.probe(cfg, agent, learned.dfa, early.true_dfa,
                          jax.random.fold_in(key, 100 + r), salt=r,
                          noise_share=stages.label_noise_share(traces, learned.dfa))
        rounds.append({"round": r, **pr.entry(), "agent_env_steps": int(agent.env_steps),
                       "agent_success_learned_dfa": _last_success(agent.metrics),
                       "dfa_states_before": int(learned.dfa.n_states)})
        say.note(f"probe {r}: the learned DFA accepts {pr.false_accepts:.3f} of the probe "
                 f"agent's {pr.episodes} episodes that the task rejects (rejects "
                 f"{pr.false_rejects:.3f} it accepts)"
                 + (": relearning the DFA with them" if pr.refine else ""))
        clock.stop("probe")
        if not pr.refine:
            early.ready_learner = agent if as_learner else None
            break
        traces = traces.merged(pr.traces)
        if run.out is not None:
            pr.traces.save(str(run.path(f"probe_r{r}.json")))
        clock.start()
        learned = stages.learn(cfg, traces)
        clock.stop("dfa")
        run.write_dfa(f"learned_dfa_r{r}.json", learned.dfa)
        rounds[-1]["dfa_states_after"] = int(learned.dfa.n_states)
    run.write_json("refinement.json", {"refinement": data["refinement"], "dfa_info": learned.info,
                                       "probe_s": clock.timings.get("probe", 0.0)})
    return learned, traces


def _resumed_refinement(run: RunDir, early: _Early, traces: TraceSet, say
                        ) -> tuple[stages.Learned, TraceSet]:
    """The probe rounds of a resumed run, read back: ``refinement.json``, the probe traces
    and the last relearned DFA (stage 3's when no round relearned it)."""
    saved = read_json(run.path("refinement.json"))
    early.data["refinement"] = saved["refinement"]
    early.clock.timings["probe"] = saved["probe_s"]
    refined = [x["round"] for x in saved["refinement"]["rounds"] if x["refine"]]
    for r in refined:
        traces = traces.merged(TraceSet.load(str(run.path(f"probe_r{r}.json"))))
    say.note(f"probe rounds: resumed from disk ({len(refined)} relearned the DFA)")
    if not refined:
        return early.learned, traces
    dfa = DFA.from_json(str(run.path(f"learned_dfa_r{refined[-1]}.json")))
    return stages.Learned(dfa, saved["dfa_info"]), traces


def _last_success(metrics: dict[str, np.ndarray]) -> float | None:
    """The last finite per-update goal success of a training run (``None`` if none)."""
    s = np.asarray(metrics.get("goal_success", []), float)
    s = s[np.isfinite(s)]
    return float(s[-1]) if s.size else None


def _learner(cfg, run: RunDir, dfa: DFA, early: _Early, say) -> stages.Trained:
    """Stages 4-5: the learner with ``dfa`` as bolt, judged by the true DFA."""
    clock, keys = early.clock, early.keys
    clock.start()
    where = "sapientino-continuous (brax PPO)" if cfg.learner == "continuous" else (
        f"{get_game(cfg.game).env_name('learner')} ({cfg.learner_algo})")
    say.stage("learner", f"stage 4/5: learner on {where} with the learned bolt",
              _max_steps(cfg, "learner"))
    if early.ready_learner is not None:
        learner = early.ready_learner
        say.note("the last probe round's agent is the learner (same learner, key and DFA)")
    else:
        learner = stages.train_learner(cfg, dfa, keys[TRAIN_KEYS["learner"]],
                                       run.checkpoint("learner"), say)
    clock.stop("learner")
    clock.start()
    say.stage("verdict", f"stage 5/5: {cfg.eval_episodes} learner episodes judged by the "
              "true DFA")
    ev = stages.verdict(cfg, learner, early.true_dfa, keys[5], dfa)
    entry = {**trained_entry(learner, ev), "judged_by": "true DFA",
             "success_rate_learned_dfa": ev["success_rate_learned_dfa"],
             "success_rate_greedy": ev["success_rate_greedy"]}
    if cfg.learner == "continuous":
        entry["greedy_episode"] = stages.greedy_episode(learner, keys[5])
    clock.stop("verdict")
    early.data["learner"] = entry
    say.figures("learner", _scalars(entry))
    return learner


def trained_entry(trained: stages.Trained, ev: dict) -> dict[str, Any]:
    """The report entry of a trained policy: env, learner (``algorithm``; ``trainer`` too, and
    its config under that name), env steps trained and the budget's maximum, evaluation,
    curve."""
    config = trained.config
    if dataclasses.is_dataclass(config):
        config = dataclasses.asdict(config)
    return strict({
        "env": trained.env_name,
        "algorithm": trained.trainer,
        "trainer": trained.trainer,
        trained.trainer: config,
        "env_steps": int(trained.env_steps),
        "max_env_steps": int(trained.max_env_steps),
        "stop_reason": trained.stop_reason,
        "success_rate": ev["success_rate"],
        "evaluation": ev,
        "curve": curve(trained.metrics),
    })


def curve(metrics: dict[str, np.ndarray]) -> dict[str, list]:
    """The report's learning curve: env steps and per-update success, failure, return and
    episode length (NaN, ``null`` in the report, where no episode ended), and the target
    checks' successes (:data:`~rbil_jax.pipeline.training.CHECK`, ``null`` on the updates no
    check followed) where the run had them."""
    keep = ("env_steps", "episode_return", "goal_success", "failure", "episode_length", CHECK)
    return {k: np.asarray(metrics[k]).tolist() for k in keep if k in metrics}

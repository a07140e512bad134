"""The ``rbil`` command.

Subcommands:

- ``rbil run GAME [--out DIR] [--seed N] [--task NAME | --formula F [--logic ltlf|ldlf]]
  [--algorithm ...] [--oracle ...] [--passive ...] [--trace-stop ...] [--terminate-on ...]
  [--prefixes | --no-prefixes] [--learner grid|continuous] [--expert-algo A] [--learner-algo A]
  [--episodes N] [--chunk-updates N] [--quick] [--resume]
  [--traces FILE] [--dfa FILE] [--import MODULE] [--log tensorboard|wandb|csv] [--quiet]``:
  the whole imitation pipeline (:mod:`rbil_jax.pipeline`); ``--expert-algo`` /
  ``--learner-algo`` choose each agent's learner (ppo, sarsa_lambda, q_crm, dqn_crm, rmax_crm:
  :mod:`rbil_jax.learners.registry`); ``--import`` imports a module that
  registers games first; progress bars on a terminal, plain lines otherwise, nothing with
  ``--quiet``; ``--log`` also logs to TensorBoard, wandb (offline) or CSV in the run folder;
- ``rbil learn TRACES.json [--algorithm ...] [--oracle ...] [--passive ...] [--out FILE]``:
  learn a DFA from a trace file;
- ``rbil compile FORMULA --fluents a,b,c [--ldlf] [--dot FILE] [--json FILE] [--trace T]``;
- ``rbil show DFA.json [--dot]``.

Errors from bad input print one clear line and exit with code 2, writing nothing.

``rbil run`` and ``rbil sweep`` keep JAX's persistent compilation cache in
``~/.cache/rbil_jax/xla`` (``$RBIL_COMPILE_CACHE`` names another folder, ``off`` turns it off),
so a rerun, a resume or a sweep's later cells skip the compiles.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from typing import Any


class UsageError(Exception):
    """A user-input error: printed as one line, exit code 2, nothing written."""


def _print_dfa(dfa, out=None) -> None:
    import numpy as np

    out = sys.stdout if out is None else out  # looked up per call (pytest's capsys swaps it)
    from rbil_jax.automata.dfa import formula_of_symbols, is_sink

    t = np.asarray(dfa.transitions)
    sinks = is_sink(dfa)
    print(f"DFA over fluents {list(dfa.fluents)}: {dfa.n_states} states, "
          f"initial {int(dfa.initial)}, accepting "
          f"{np.flatnonzero(np.asarray(dfa.accepting)).tolist()}", file=out)
    for q in range(dfa.n_states):
        tag = " (accepting)" if dfa.accepting[q] else (" (sink)" if sinks[q] else "")
        print(f"  state {q}{tag}", file=out)
        targets: dict[int, list[int]] = {}
        for s, r in enumerate(t[q]):
            targets.setdefault(int(r), []).append(s)
        for r, syms in sorted(targets.items()):
            print(f"    --[{formula_of_symbols(syms, dfa.fluents)}]--> {r}", file=out)


def cmd_compile(args: argparse.Namespace) -> int:
    from rbil_jax.automata.logic import compile_ldlf, compile_ltlf

    fluents = tuple(f.strip() for f in args.fluents.split(",") if f.strip())
    if not fluents:
        raise UsageError("--fluents needs at least one fluent name")
    try:
        dfa = (compile_ldlf if args.ldlf else compile_ltlf)(args.formula, fluents)
    except ValueError as e:
        raise UsageError(str(e)) from e
    _print_dfa(dfa)
    if args.json:
        dfa.to_json(args.json, indent=2)
        print(f"wrote {args.json}")
    if args.dot:
        from rbil_jax.io import atomic_write_text

        atomic_write_text(args.dot, dfa.to_dot())
        print(f"wrote {args.dot}")
    for trace_text in args.trace or []:
        trace = [set(x for x in step.split("+") if x) for step in trace_text.split(",")]
        try:
            ok = dfa.accepts(trace)
        except ValueError as e:
            raise UsageError(str(e)) from e
        print(f"  trace {trace_text!r}: {'accepted' if ok else 'rejected'}")
    return 0


def cmd_show(args: argparse.Namespace) -> int:
    from rbil_jax.automata.dfa import DFA

    try:
        dfa = DFA.from_json(args.dfa)
    except ValueError as e:
        raise UsageError(str(e)) from e
    _print_dfa(dfa)
    if args.dot:
        print(dfa.to_dot())
    return 0


def _json_object(text: str, flag: str) -> dict:
    """``text`` parsed as a JSON object.

    Raises:
      ValueError: not valid JSON, or not an object (the message names ``flag``).
    """
    import json

    try:
        value = json.loads(text)
    except json.JSONDecodeError as e:
        raise ValueError(f"{flag} is not valid JSON: {e}") from e
    if not isinstance(value, dict):
        raise ValueError(f"{flag} must be a JSON object, got {type(value).__name__}")
    return value


def cmd_run(args: argparse.Namespace) -> int:
    import datetime
    from pathlib import Path

    from rbil_jax.automata.dfa import DFA
    from rbil_jax.automata.traces import TraceSet
    from rbil_jax.pipeline import ImitationConfig, imitate
    from rbil_jax.pipeline.display import display_for
    from rbil_jax.pipeline.loggers import make_loggers
    from rbil_jax.pipeline.run import check_resume
    from rbil_jax.pipeline.stages import check_fluents, true_task

    _import_modules(args.imports)
    options = {"seed": args.seed, "quick": args.quick}
    for name in ("label_noise", "fluent_noise"):
        if getattr(args, name):
            options[name] = getattr(args, name)
    for name in ("algorithm", "oracle", "passive", "trace_stop", "terminate_on", "learner",
                 "formula", "logic", "expert_algo", "learner_algo"):
        if getattr(args, name) is not None:
            options[name] = getattr(args, name)
    if args.prefixes is not None:
        options["prefixes"] = args.prefixes
    if args.task:
        options["task"] = args.task
    if args.episodes:
        options["n_episodes"] = args.episodes
    if args.chunk_updates is not None:
        options["chunk_updates"] = args.chunk_updates
    if args.refine_rounds is not None:
        options["refine_rounds"] = args.refine_rounds
    try:
        if args.dfa_options is not None:
            options["dfa_options"] = _json_object(args.dfa_options, "--dfa-options")
        cfg = ImitationConfig(game=args.game, **options)
        traces = TraceSet.load(args.traces) if args.traces else None
        dfa = DFA.from_json(args.dfa) if args.dfa else None
        out = Path(args.out) if args.out else Path("runs") / (
            f"{args.game}-{datetime.datetime.now().strftime('%Y%m%d-%H%M%S')}"
        )
        if args.resume and not (out / "config.json").exists():
            raise UsageError(f"--resume: {out} holds no run to resume")
        _, true_dfa = true_task(cfg)
        if traces is not None:
            check_fluents("traces", traces.fluents, true_dfa.fluents)
        if dfa is not None:
            check_fluents("DFA", dfa.fluents, true_dfa.fluents)
        if out.exists():
            check_resume(out, cfg, args.resume)
        loggers = make_loggers(args.log, out, config=cfg.to_dict())
    except ValueError as e:
        raise UsageError(str(e)) from e
    except OSError as e:
        raise _write_error(out, e) from e
    try:
        imitate(cfg, out_dir=out, resume=args.resume, progress=display_for(args.quiet),
                traces=traces, learned_dfa=dfa, loggers=loggers)
    except OSError as e:  # a full disk, a folder that refuses writes: earlier files are intact
        raise _write_error(out, e) from e
    print(f"wrote {out}/report.json")
    return 0


def cmd_sweep(args: argparse.Namespace) -> int:
    """``rbil sweep``: every input checked first (a bad one: exit code 2, nothing written)."""
    import datetime
    from pathlib import Path

    from rbil_jax.pipeline import sweep as sw

    runtime = (args.coordinator, args.num_processes, args.process_id)
    if any(v is not None for v in runtime):  # the runtime first: an --import may compute
        if args.out is None:
            raise UsageError("a multi-process sweep needs --out (the same folder on every "
                             "process)")
        try:
            sw.check_runtime(*runtime)
        except ValueError as e:
            raise UsageError(str(e)) from e
        sw.start_runtime(*runtime)
    _import_modules(args.imports)
    try:
        config = _json_object(args.config, "--config") if args.config is not None else {}
        config.update({"quick": True} if args.quick else {})
        if args.episodes is not None:
            config["n_episodes"] = args.episodes
        out = Path(args.out) if args.out else Path("runs") / (
            f"{args.game}-sweep-{datetime.datetime.now().strftime('%Y%m%d-%H%M%S')}")
        plan = sw.prepare(args.game, args.tasks, args.seeds, out_dir=out, config=config,
                          resume=not args.fresh, bolt=args.bolt, artifacts=args.artifacts,
                          batch_seeds=args.batch_seeds)
    except ValueError as e:
        raise UsageError(str(e)) from e
    result = sw.run_plan(plan, None if args.quiet else print)
    if not args.quiet:
        print(sw.markdown(result.data))
    print(f"wrote {out}/sweep.json")
    return 0


def _write_error(out, e: OSError) -> UsageError:
    """The error of a run whose folder ``out`` refused a write (every write is atomic, so the
    files written before are whole)."""
    again = "rerun with --resume" if (out / "config.json").exists() else "rerun"
    return UsageError(f"cannot write the run to {out}: {e.strerror or e} "
                      f"({e.filename or 'a file'}); the files written so far are intact, "
                      f"{again} once writes work")


def _import_modules(names: list[str] | None) -> None:
    """Import each module of ``--import`` (one that registers games)."""
    import importlib

    for name in names or []:
        try:
            importlib.import_module(name)
        except Exception as e:  # noqa: BLE001 - any failure to import is the user's input
            raise UsageError(f"--import {name}: {type(e).__name__}: {e}") from e


def cmd_learn(args: argparse.Namespace) -> int:
    import json

    from rbil_jax.automata.confidence import dfa_confidence
    from rbil_jax.automata.learn import learn_dfa
    from rbil_jax.automata.traces import TraceSet

    opts = {"oracle": args.oracle, "passive": args.passive} if args.algorithm == "lstar" else {}
    try:
        if args.options is not None:
            opts.update(_json_object(args.options, "--options"))
        traces = TraceSet.load(args.traces)
        dfa, info = learn_dfa(traces, algorithm=args.algorithm, return_info=True, **opts)
        conf = None if args.no_confidence else dfa_confidence(
            traces, args.algorithm, seed=args.seed, folds=args.folds,
            resamples=args.resamples, until_accept=args.until_accept, **opts)
    except ValueError as e:
        raise UsageError(str(e)) from e
    _print_dfa(dfa)
    shown = {k: v for k, v in info.items() if not isinstance(v, dict | list)}
    print(json.dumps(shown, default=str))
    if conf is not None:
        _print_confidence(conf, traces.fluents)
    if args.out:
        dfa.to_json(args.out, indent=2)
        print(f"wrote {args.out}")
    return 0


def _print_confidence(conf: dict, fluents: Sequence[str]) -> None:
    """The confidence figures of ``rbil learn``, for people."""
    cv = conf["cv_accuracy"]
    stab = conf["stability"]
    print(f"confidence ({conf['algorithm']}, seed {conf['seed']}): cross-validated accuracy "
          f"{'-' if cv is None else f'{cv:.3f}'}, {conf['n_overruled']} of "
          f"{conf['n_traces']} traces overruled, bootstrap stability "
          f"{'-' if stab is None else f'{stab:.2f}'} ({conf['n_distinct_dfas']} distinct DFAs"
          + (", up to the first acceptance)" if conf.get("until_accept") else ")"))
    for d in conf["disagreements"]:
        word = ", ".join("+".join(step) or "{}" for step in d["trace"])
        print(f"  resampled DFAs disagree on [{word}]: the learned DFA says "
              f"{'accept' if d['reference'] else 'reject'} (collect more data there)")


def build_parser() -> argparse.ArgumentParser:
    """The ``rbil`` parser: one subparser per subcommand, each built by its own function."""
    p = argparse.ArgumentParser(
        prog="rbil",
        description="Imitation learning over heterogeneous agents with restraining bolts.",
    )
    sub = p.add_subparsers(dest="command", required=True)
    _add_run(sub)
    _add_sweep(sub)
    _add_learn(sub)
    _add_compile(sub)
    _add_show(sub)
    return p


def _add_run(sub: Any) -> None:
    """``rbil run``'s options."""
    from rbil_jax.automata.learn import ALGORITHMS, ORACLES, PASSIVE
    from rbil_jax.learners.registry import ALGOS
    from rbil_jax.pipeline.config import (
        LEARNERS,
        LEARNING_DEFAULTS,
        TERMINATIONS,
        TRACE_STOPS,
        ImitationConfig,
    )
    from rbil_jax.pipeline.games import ENVS_EXTRA, OPTIONAL_GAMES, games

    GAMES = games()
    optional = sorted(set(OPTIONAL_GAMES) - set(GAMES))
    r = sub.add_parser("run", help="the whole pipeline: expert -> traces -> DFA -> learner")
    r.add_argument("game", help=f"a registered game ({', '.join(sorted(GAMES))}; "
                   f"{', '.join(optional)} with the envs extra, {ENVS_EXTRA}; or one that "
                   "--import registers)")
    r.add_argument("--out", help="output folder (default runs/<game>-<time>)")
    r.add_argument("--seed", type=int, default=0)
    defaults = ImitationConfig()
    per_game = "; ".join(
        f"{g}: " + ", ".join(f"{k} {v}" for k, v in GAMES[g].defaults.items())
        for g in GAMES if GAMES[g].defaults
    )
    r.add_argument("--algorithm", choices=ALGORITHMS,
                   help=f"the DFA learner (default {LEARNING_DEFAULTS['algorithm']}; "
                   f"{per_game})")
    r.add_argument("--oracle", choices=ORACLES,
                   help="L*'s oracle (with --algorithm lstar; default "
                   f"{LEARNING_DEFAULTS['oracle']}, the paper's; {per_game})")
    r.add_argument("--passive", choices=PASSIVE,
                   help=f"the passive model behind --oracle hybrid (default {defaults.passive})")
    r.add_argument("--dfa-options", dest="dfa_options", metavar="JSON",
                   help="the DFA learner's options as a JSON object, e.g. '{\"noise\": 0.11}' "
                   "(the vote oracle's or maxsat's flip-rate bound) or '{\"time_limit\": 60}' "
                   "(maxsat)")
    r.add_argument("--trace-stop", dest="trace_stop", choices=TRACE_STOPS,
                   help="where collected episodes stop: at the goal (accept), at the goal with "
                   "the expert going on after a wrong step as if it had not happened (recover), "
                   f"or also at the first failure (default {LEARNING_DEFAULTS['trace_stop']}; "
                   f"{per_game})")
    r.add_argument("--terminate-on", dest="terminate_on", choices=TERMINATIONS,
                   help="where training episodes end: at the goal, running on in a failure "
                   "until the horizon (accept), or also at the first failure (accept_or_fail; "
                   f"default {LEARNING_DEFAULTS['terminate_on']}; {per_game})")
    r.add_argument("--prefixes", dest="prefixes", action="store_true", default=None,
                   help="label every prefix of each episode too (default)")
    r.add_argument("--no-prefixes", dest="prefixes", action="store_false",
                   help="label whole episodes only")
    r.add_argument("--task", help="a task of the game (default: the game's)")
    r.add_argument("--formula", help="the task as a formula over the game's fluents")
    r.add_argument("--logic", choices=("ltlf", "ldlf"), help="the formula's logic (default ltlf)")
    r.add_argument("--import", dest="imports", action="append", metavar="MODULE",
                   help="import MODULE first (a module that registers games); repeatable")
    r.add_argument("--learner", choices=LEARNERS,
                   help="the learner: the game's variant B (grid, default) or, for sapientino, "
                        "the brax robot sapientino-continuous (continuous)")
    for role in ("expert", "learner"):
        r.add_argument(f"--{role}-algo", dest=f"{role}_algo", choices=ALGOS,
                       help=f"the {role}'s learner (default ppo; sarsa_lambda and q_crm are "
                       "tabular: the game's env needs tabular_index)")
    r.add_argument("--episodes", type=int, help="expert episodes for traces")
    r.add_argument("--chunk-updates", dest="chunk_updates", type=int,
                   help="PPO updates between training checkpoints (default "
                   f"{defaults.chunk_updates}); a killed run resumes from the last one")
    r.add_argument("--refine-rounds", dest="refine_rounds", type=int,
                   help="the most rounds in which a probe agent trained on the learned bolt "
                   "plays, its episodes are labelled by the task and, where the learned DFA "
                   "accepts what the task rejects, added to the traces and the DFA relearned, "
                   f"before the learner trains (default {defaults.refine_rounds}, 0 with "
                   "--quick; 0: never)")
    r.add_argument("--label-noise", dest="label_noise", type=float, default=0.0,
                   help="flip each collected trace's label with this probability (learn with "
                   "--algorithm maxsat or edsm_noisy, or lstar with --oracle vote)")
    r.add_argument("--fluent-noise", dest="fluent_noise", type=float, default=0.0,
                   help="flip each collected fluent bit per step with this probability")
    r.add_argument("--quick", action="store_true", help="tiny budgets (smoke runs)")
    r.add_argument("--resume", action="store_true", help="continue the run in --out")
    r.add_argument("--traces", help="learn from this TraceSet JSON instead of an expert")
    r.add_argument("--dfa", help="train the learner with this DFA JSON as the bolt")
    r.add_argument("--log", action="append", metavar="NAME",
                   help="also log to tensorboard, wandb (offline) or csv, in the run folder; "
                   "repeatable or comma-separated (tensorboard, wandb: pip install -e "
                   "\".[log]\")")
    r.add_argument("-q", "--quiet", action="store_true",
                   help="print nothing but errors and the final 'wrote' line")
    r.set_defaults(func=cmd_run)


def _add_sweep(sub: Any) -> None:
    """``rbil sweep``'s options."""
    w = sub.add_parser("sweep", help="a grid of (task, seed) pipeline runs of one game, "
                       "resumable, split over jax.distributed processes; one table")
    w.add_argument("game", help="a registered game (or one that --import registers)")
    w.add_argument("--tasks", help="comma-separated task names, or 'all' (default: the game's "
                   "default task)")
    w.add_argument("--seeds", default="0-7", help="a range '0-7' or a list '0,3,5-6' "
                   "(default 0-7)")
    w.add_argument("--out", help="the sweep's folder (default runs/<game>-sweep-<time>)")
    w.add_argument("--quick", action="store_true", help="tiny budgets (smoke runs)")
    w.add_argument("--episodes", type=int, help="expert episodes for traces")
    w.add_argument("--config", help="a JSON object of ImitationConfig fields for every cell, "
                   "e.g. '{\"algorithm\": \"edsm\"}'")
    w.add_argument("--bolt", choices=("learned", "true"), default="learned",
                   help="the learner's bolt: the DFA each cell learns (default) or the true DFA "
                   "(the learner stage alone)")
    w.add_argument("--artifacts", action="store_true",
                   help="also write each cell's DFA picture, curves and GIF")
    w.add_argument("--batch-seeds", dest="batch_seeds", type=int, default=1, metavar="N",
                   help="train up to N seeds of a task together, vmapped and sharded over the "
                   "devices (the experts; the learners whose DFAs are equal); memory grows "
                   "with N (default 1: each cell alone)")
    w.add_argument("--fresh", action="store_true",
                   help="refuse a folder that already holds cells (default: resume them)")
    w.add_argument("--import", dest="imports", action="append", metavar="MODULE",
                   help="import MODULE first (a module that registers games); repeatable")
    w.add_argument("--coordinator", metavar="HOST:PORT",
                   help="process 0's address for jax.distributed.initialize, with "
                   "--num-processes and --process-id")
    w.add_argument("--num-processes", dest="num_processes", type=int)
    w.add_argument("--process-id", dest="process_id", type=int)
    w.add_argument("-q", "--quiet", action="store_true", help="no progress lines, no table")
    w.set_defaults(func=cmd_sweep)


def _add_learn(sub: Any) -> None:
    """``rbil learn``'s options."""
    from rbil_jax.automata.learn import ALGORITHMS, ORACLES, PASSIVE

    le = sub.add_parser("learn", help="learn a DFA from a TraceSet JSON file")
    le.add_argument("traces")
    le.add_argument("--algorithm", choices=ALGORITHMS, default="rpni")
    le.add_argument("--oracle", choices=ORACLES, default="open")
    le.add_argument("--passive", choices=PASSIVE, default="rpni")
    le.add_argument("--options", metavar="JSON",
                    help="the learner's options as a JSON object, e.g. '{\"noise\": 0.11}' with "
                    "--oracle vote, '{\"time_limit\": 60}' with --algorithm maxsat")
    le.add_argument("--out", help="write the learned DFA JSON here")
    le.add_argument("--seed", type=int, default=0, help="the confidence figures' seed")
    le.add_argument("--folds", type=int, default=5, help="cross-validation folds (default 5)")
    le.add_argument("--resamples", type=int, default=10,
                    help="bootstrap resamples for the stability (default 10)")
    le.add_argument("--no-confidence", action="store_true",
                    help="skip the confidence figures (cross-validation, bootstrap)")
    le.add_argument("--until-accept", action="store_true",
                    help="compare the resampled DFAs up to their first acceptance (traces that "
                    "stop there, as `rbil run` collects them by default)")
    le.set_defaults(func=cmd_learn)


def _add_compile(sub: Any) -> None:
    """``rbil compile``'s options."""
    c = sub.add_parser("compile", help="compile an LTLf/LDLf formula to a minimal DFA")
    c.add_argument("formula")
    c.add_argument("--fluents", required=True, help="comma-separated fluent names, in bit order")
    c.add_argument("--ldlf", action="store_true", help="parse the formula as LDLf")
    c.add_argument("--json", help="write the DFA as JSON to this file")
    c.add_argument("--dot", help="write the DFA as Graphviz DOT to this file")
    c.add_argument("--trace", action="append",
                   help="a trace to test, steps separated by ',' and fluents by '+', e.g. 'a,,b+c'")
    c.set_defaults(func=cmd_compile)


def _add_show(sub: Any) -> None:
    """``rbil show``'s options."""
    s = sub.add_parser("show", help="print a DFA JSON file")
    s.add_argument("dfa")
    s.add_argument("--dot", action="store_true", help="also print its DOT text")
    s.set_defaults(func=cmd_show)


#: the compile cache's folder: ``$RBIL_COMPILE_CACHE`` (``off`` turns it off), else this under
#: ``$XDG_CACHE_HOME`` (default ``~/.cache``)
COMPILE_CACHE_ENV = "RBIL_COMPILE_CACHE"
COMPILE_CACHE_SUBDIR = ("rbil_jax", "xla")


def compile_cache_dir(environ: dict[str, str] | None = None) -> str | None:
    """The folder of the persistent compile cache of ``rbil run`` / ``rbil sweep``, from the
    environment (see :data:`COMPILE_CACHE_ENV`); ``None`` when turned off."""
    import os

    env = os.environ if environ is None else environ
    chosen = env.get(COMPILE_CACHE_ENV)
    if chosen is not None:
        return None if chosen.strip().lower() in ("", "off", "0", "none") else chosen
    base = env.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, *COMPILE_CACHE_SUBDIR)


def use_compile_cache() -> str | None:
    """Turn on JAX's persistent compilation cache (:func:`compile_cache_dir`), so a run
    compiles each program once per machine: a rerun, a resumed run or a sweep's later cells
    load them. A cache already chosen (``JAX_COMPILATION_CACHE_DIR``, or by the caller) is
    kept. Returns the folder in use, or ``None``."""
    import jax

    current = jax.config.jax_compilation_cache_dir
    if current:
        return current
    folder = compile_cache_dir()
    if folder is not None:
        jax.config.update("jax_compilation_cache_dir", folder)
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.2)
    return folder


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.func in (cmd_run, cmd_sweep):
        use_compile_cache()
    try:
        return args.func(args)
    except UsageError as e:
        print(f"rbil: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())

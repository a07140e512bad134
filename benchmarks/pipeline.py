"""The imitation pipeline end to end: wall time per game and stage, and the DFA-learning
configuration table (paper's L* with the open oracle, the original code's closed oracle, each
with and without prefix labelling, the passive learners and the hybrid oracle).

For each game, ``rbil_jax.imitate`` runs with its default config (what ``rbil run GAME`` does): that
run gives the wall time per stage (goals ``pipeline_<game>``, limits
``benchmarks.common.PIPELINE_LIMITS_S``; success goals ``success_<game>``,
``benchmarks.common.SUCCESS_GOALS``) and the expert's episodes. The configuration table then
relabels those same episodes (with / without prefixes), learns a DFA with every configuration,
reports states, equivalence with the true DFA and held-out accuracy, and trains a learner with each
*distinct* learned DFA (configurations that learn the same minimal DFA share one learner run),
judged by the true DFA. A learned DFA that is not equivalent to the true one has its shortest
counterexample shown; when the learner trained on it succeeds by the learned DFA but not by the true
one, it exploited a shortcut.

    python -m benchmarks.pipeline                    # all games, full configuration table
    python -m benchmarks.pipeline --quick            # sapientino only, quick budgets + table
                                                     # (its DFAs learned; no learner trained)
    python -m benchmarks.pipeline --smoke            # quick budgets (plumbing only)
    python -m benchmarks.pipeline --games minecraft --task make_axe
    # add entries to the existing results (same game and task: replaced), e.g. the craft tasks
    python -m benchmarks.pipeline --merge --games minecraft --tasks make_plank get_gem \
        --table-tasks get_gem

Each entry records the command that measured it (``command``), so merged results stay traceable.
"""

from __future__ import annotations

import dataclasses
import sys
import time
from typing import Any

from benchmarks.common import (
    LSTAR_MAX_STATES,
    PIPELINE_LIMITS_S,
    SUCCESS_GOALS,
    bench_parser,
    machine_info,
    md_table,
    pretty_command,
    refinement_figures,
    word,
    write_result,
)

NAME = "pipeline"
CONFIGS = [  # (label, algorithm, oracle, prefixes)
    ("L* open (paper)", "lstar", "open", False),
    ("L* open + prefixes", "lstar", "open", True),
    ("L* closed (original code)", "lstar", "closed", False),
    ("L* closed + prefixes", "lstar", "closed", True),
    ("L* hybrid (RPNI) + prefixes", "lstar", "hybrid", True),
    ("RPNI", "rpni", "open", False),
    ("RPNI + prefixes", "rpni", "open", True),
    ("EDSM + prefixes", "edsm", "open", True),
    ("SAT + prefixes", "sat", "open", True),
]


def _same(a, b) -> bool:
    from rbil_jax.automata.dfa import equivalent

    return equivalent(a, b)[0]


def _refined_cell(r: dict) -> str:
    ref = r.get("refinement")
    if ref is None:
        return "— (before refinement)"
    return f"{ref['refined']} of {ref['rounds']} ({ref['probe_env_steps']:,})"


def run_game(game: str, task: str | None, quick: bool, smoke: bool, table: bool) -> dict:
    from rbil_jax.automata.learn import dfa_report, learn_dfa
    from rbil_jax.automata.traces import TraceSet
    from rbil_jax.pipeline import ImitationConfig, imitate, stages

    cfg = ImitationConfig(game=game, task=task, quick=smoke or quick)
    t0 = time.perf_counter()
    report = imitate(cfg, progress=print, artifacts=False)
    wall = time.perf_counter() - t0
    d = report.data
    out: dict[str, Any] = {
        "command": "python -m benchmarks.pipeline " + " ".join(sys.argv[1:]),
        "game": game,
        "task": d["task"]["name"],
        "wall_s": wall,
        "timings_s": d["timings_s"],
        "expert_success": d["expert"]["success_rate"],
        "learner_success": d["learner"]["success_rate"],
        "dfa_states": d["dfa"]["n_states"],
        "dfa_equivalent": d["dfa"]["equivalent"],
        "env_steps": {"expert": d["expert"]["env_steps"], "learner": d["learner"]["env_steps"]},
        "stop_reason": {"expert": d["expert"]["stop_reason"],
                        "learner": d["learner"]["stop_reason"]},
        "traces": {k: d["traces"][k] for k in ("n_positive", "n_negative", "n_unique_positive",
                                              "n_unique_negative")},
        "refinement": refinement_figures(d["refinement"]),
    }
    if not table:
        return out
    true_dfa = report.true_dfa
    fl, lengths = report.episodes.fluents, report.episodes.lengths
    import jax

    held = stages.heldout_traces(cfg, true_dfa, jax.random.PRNGKey(cfg.seed + 101))
    trained: list[tuple[Any, dict]] = []  # (dfa, learner verdict)
    rows = []
    from rbil_jax.automata.dfa import equivalent, stop_at_accept

    for label, algorithm, oracle, prefixes in CONFIGS:
        if (algorithm, prefixes) == (cfg.algorithm, cfg.prefixes) and (
                algorithm != "lstar" or oracle == cfg.oracle):
            label += " (default)"
        traces = TraceSet.from_episodes(
            fl, true_dfa, true_dfa.fluents, prefixes=prefixes, drop_empty=True, lengths=lengths
        )
        t1 = time.perf_counter()
        opts = {"max_states": LSTAR_MAX_STATES} if algorithm == "lstar" else {}
        try:
            dfa, info = learn_dfa(traces, algorithm=algorithm, oracle=oracle, return_info=True,
                                  **opts)
        except Exception as e:  # noqa: BLE001 - a capped/failed learner is a table row
            rows.append({"config": label, "algorithm": algorithm, "oracle": oracle,
                         "prefixes": prefixes, "status": f"{type(e).__name__}: {e}"[:200],
                         "learn_s": time.perf_counter() - t1})
            print(f"  {label}: {rows[-1]['status']}", flush=True)
            continue
        t_learn = time.perf_counter() - t1
        rep = dfa_report(dfa, true_dfa, held, info)
        verdict = next((v for prev, v in trained if _same(prev, dfa)), None)
        if verdict is None and quick:  # sized for the quick harness: the DFAs, no learners
            verdict = {"success_true_dfa": None, "train_s": None, "success_learned_dfa": None}
        elif verdict is None:
            lcfg = dataclasses.replace(cfg, algorithm=algorithm, oracle=oracle, prefixes=prefixes)
            t2 = time.perf_counter()
            r2 = imitate(lcfg, learned_dfa=dfa, artifacts=False)
            verdict = {
                "success_true_dfa": r2.data["learner"]["success_rate"],
                "train_s": time.perf_counter() - t2,
                "success_learned_dfa": r2.data["learner"]["success_rate_learned_dfa"],
            }
            trained.append((dfa, verdict))
        rows.append({
            "config": label, "algorithm": algorithm, "oracle": oracle, "prefixes": prefixes,
            "states": dfa.n_states, "equivalent": rep["equivalent"],
            "equivalent_until_accept": equivalent(
                stop_at_accept(dfa), stop_at_accept(true_dfa),
                symbols=stages.seen_symbols(held, traces))[0],
            "counterexample": rep["counterexample"], "heldout_accuracy": rep["accuracy"],
            "heldout_bcr": rep["bcr"], "learn_s": t_learn,
            "queries": info.get("membership_queries"),
            **verdict,
        })
        print(f"  {label}: {dfa.n_states} states, equivalent {rep['equivalent']}, "
              f"learner success (true DFA) {_fmt(verdict['success_true_dfa'], '.3f')}",
              flush=True)
    out["configs"] = rows
    return out


def run(quick: bool, smoke: bool = False, games: list[str] | None = None,
        task: str | None = None, table: bool = True, table_games: list[str] | None = None,
        on_game: Any = None, tasks: list[str] | None = None,
        table_tasks: list[str] | None = None, previous: list[dict] | None = None) -> dict:
    """``on_game(partial_result)`` is called after each game (the CLI writes the results
    then, so a long run keeps what it measured). ``tasks``: several tasks per game (``task``
    is one); ``table_tasks``: the tasks that get the configuration table (default all);
    ``previous``: entries of an earlier result kept unless re-measured (same game and task)."""
    games = games or (["sapientino"] if (quick or smoke) else list(PIPELINE_LIMITS_S))
    todo = tasks or [task]
    results: list[dict] = []
    out: dict[str, Any] = {}
    for g in games:
        for t in todo:
            print(f"== {g}" + (f" / {t}" if t else ""), flush=True)
            with_table = (table and not smoke and (table_games is None or g in table_games)
                          and (table_tasks is None or t in table_tasks))
            results.append(run_game(g, t, quick, smoke, with_table)
                           | {"measured": machine_info()["date"]})
            merged = merge_entries(previous or [], results)
            runs = {r["game"]: {"seconds": r["wall_s"], "measured": r.get("measured")}
                    for r in merged if r["task"] == default_task(r)}
            out = {"quick": quick, "smoke": smoke, "games": merged, "runs": runs}
            if on_game is not None:
                on_game(out)
    return out


def merge_entries(previous: list[dict], new: list[dict]) -> list[dict]:
    """``previous`` with each (game, task) of ``new`` replaced or appended, in first-seen order."""
    key = lambda r: (r["game"], r["task"])  # noqa: E731
    fresh = {key(r): r for r in new}
    merged = [fresh.pop(key(r), r) for r in previous]
    return merged + [r for r in new if key(r) in fresh]


def load_previous(smoke: bool) -> list[dict]:
    """The ``games`` entries of the stored result (none if there is no file)."""
    from benchmarks.common import stored_result

    data = stored_result(NAME, smoke) or {}
    for r in data.get("games", []):  # entries from before per-entry commands
        r.setdefault("command", pretty_command(data.get("machine", {}).get("command", "?")))
    return list(data.get("games", []))


def default_task(r: dict) -> str:
    from rbil_jax.pipeline.games import get_game

    return get_game(r["game"]).default_task


def markdown(result: dict) -> str:
    lines = ["## Imitation pipeline (`rbil run GAME`)", ""]
    rows = []
    for r in result["games"]:
        t = r["timings_s"]
        limit = PIPELINE_LIMITS_S.get(r["game"])
        rows.append([
            f"{r['game']} / {r['task']}", f"{r['wall_s']:.0f}",
            " ".join(f"{k} {v:.0f}" for k, v in t.items() if k != "total"),
            f"{r['expert_success']:.3f}", f"{r['learner_success']:.3f}",
            f"{r['dfa_states']} ({'=' if r['dfa_equivalent'] else '≠'} true)",
            f"{r['env_steps']['expert']:,} / {r['env_steps']['learner']:,}",
            _refined_cell(r),
            "-" if limit is None else ("met" if r["wall_s"] <= limit else "not met")
            + f" (<= {limit:.0f} s)",
        ])
    lines.append(md_table(
        ["game / task", "wall s", "stages (s)", "expert success", "learner success (true DFA)",
         "learned DFA states", "env steps expert / learner",
         "DFA relearned in probe rounds (probe env steps)", "time goal"], rows))
    lines.append("")
    lines.append("Success rates are judged by the true DFA on 1000 episodes (quick/smoke: fewer); "
                 "the success goals (expert / learner) are "
                 + ", ".join(f"{g} >= {e:g} / {le:g}" for g, (e, le) in SUCCESS_GOALS.items())
                 + ". Before the learner trains, each probe round trains a probe agent "
                 "(q_crm where the learner's env has the tabular protocol) behind the learned "
                 "bolt, labels its play by the task as the expert's episodes are labelled, and "
                 "relearns the DFA with those traces where it accepts a shortcut "
                 "(`ImitationConfig.refine_rounds`, default 10); a row measured before that "
                 "existed says so.")
    commands = sorted({r.get("command", "") for r in result["games"]} - {""})
    if len(commands) > 1:
        lines += ["", "Entries measured by (one run each, merged with `--merge`):"]
        for c in commands:
            mine = [r for r in result["games"] if r.get("command") == c]
            dates = sorted({r["measured"] for r in mine if r.get("measured")})
            which = ", ".join(f"{r['game']} / {r['task']}" for r in mine)
            lines.append(f"- `{c}`" + (f" ({', '.join(dates)})" if dates else "") + f": {which}")
    for r in result["games"]:
        if "configs" not in r:
            continue
        lines += ["", f"### DFA-learning configurations: {r['game']} / {r['task']}", ""]
        rows = []
        for c in r["configs"]:
            if "status" in c:
                rows.append([c["config"], "-", "-", "-", c["status"], "-", "-", "-",
                             f"{c['learn_s']:.2f}", "-"])
                continue
            cex = c["counterexample"]
            rows.append([
                c["config"], c["states"], "yes" if c["equivalent"] else "no",
                {True: "yes", False: "no", None: "-"}[c.get("equivalent_until_accept")],
                "-" if c["equivalent"] else word(cex),
                "-" if c["heldout_accuracy"] is None else f"{c['heldout_accuracy']:.3f}",
                _fmt(c["success_true_dfa"], ".3f"), _fmt(c["success_learned_dfa"], ".3f"),
                f"{c['learn_s']:.2f}", _fmt(c["train_s"], ".0f"),
            ])
        lines.append(md_table(
            ["configuration", "states", "≡ true", "≡ true up to acceptance",
             "shortest counterexample",
             "held-out acc.", "learner success (true DFA)", "learner success (learned DFA)",
            "learn s", "learner s"], rows))
    return "\n".join(lines)


def _fmt(x: float | None, spec: str) -> str:
    """``x`` formatted, or ``-`` where undefined (a quick run trains no table learner)."""
    return "-" if x is None else format(x, spec)


def main() -> None:
    p = bench_parser(__doc__, NAME)
    p.add_argument("--games", nargs="*")
    p.add_argument("--task")
    p.add_argument("--no-table", action="store_true")
    p.add_argument("--table-games", nargs="*", help="games that get the configuration table")
    p.add_argument("--tasks", nargs="*", help="several tasks (each game), instead of --task")
    p.add_argument("--table-tasks", nargs="*", help="tasks that get the configuration table")
    p.add_argument("--merge", action="store_true",
                   help="keep the stored entries of other games/tasks (same ones: replaced)")
    a = p.parse_args()
    if a.task and a.tasks:
        p.error("give --task or --tasks, not both")

    def save(result):
        write_result(NAME, result, markdown(result), smoke=a.smoke)

    previous = load_previous(a.smoke) if a.merge else None
    result = run(a.quick, a.smoke, a.games, a.task, table=not a.no_table,
                 table_games=a.table_games, on_game=save, tasks=a.tasks,
                 table_tasks=a.table_tasks, previous=previous)
    print(markdown(result))


if __name__ == "__main__":
    main()

"""Learning the bolt from noisy labels: MaxSAT and noise-tolerant EDSM against the exact learners.

The trace sets are the pipeline's own: for each game and seed, the expert of ``rbil run GAME
--seed SEED`` (the game's default config: 2000 expert episodes, prefix labelling) and its
episodes, collected once and cached as JSON (:mod:`benchmarks.noisy_cache`; ``--cache DIR``,
default ``<results>/cache``). Each label is then flipped with probability ``p`` (0, 5, 10, 20%;
the pipeline's ``label_noise``, seeded by the run's seed), and every learner learns from the
same set:

* ``maxsat`` with ``noise=None`` (minimum description length; also with ``sinks``, Breakout's
  default) and with the noise bound ``noise = 1.1 p`` (a user who knows roughly how noisy the
  labels are), each with a time limit;
* ``edsm_noisy`` (the noise-tolerant merge test, default tolerance and alpha);
* L* with the vote oracle (``oracle="vote"``, the noise bound ``1.1 p``);
* the exact learners RPNI (also with ``sinks``), EDSM, SAT and L* (the game's default oracle),
  which refuse a set with conflicting labels: the table shows what each does (the error, or its
  states).

A learned DFA is judged as the pipeline judges it: equivalent to the true DFA up to the first
acceptance (:func:`rbil_jax.automata.dfa.stop_at_accept`) over the symbols the traces and the
held-out play contain; and, where the expert env declares which words its episodes can produce
(:func:`rbil_jax.bolt.feasible_words`), also on those words alone. For the noise-tolerant
learners the confidence figures a user can read without the true DFA
(:func:`rbil_jax.automata.confidence.dfa_confidence`, 3 folds, 5 bootstrap resamples, as ``rbil
learn`` and the report compute them) are recorded, and the confidence table compares bootstrap
stability of the equivalent and the non-equivalent DFAs.

The timing goal times MaxSAT (MDL) on 1000 traces of the Sapientino task: the whole episodes
(no prefixes) of the first 1000 expert episodes of seed 0, 10% label noise. With
``--learner-success``, ``rbil_jax.imitate`` trains the learner on the DFA learned from the
10%-noise traces of each seed of ``--seeds`` (each game), judged by the true DFA: the DFA of
the game's default learner in its noise-tolerant form (:func:`benchmarks.common.noisy_learner`,
which the equivalence goals judge too; ``--success-learner LABEL``: another noise-tolerant
learner's).
With ``--held-out``, MaxSAT's local-search incumbent also runs alone on random targets that its
effort was not chosen on (:data:`HELD_OUT`).

    python -m benchmarks.noisy_learning                       # 3 games x 3 seeds
    python -m benchmarks.noisy_learning --games sapientino --seeds 0 --merge
    python -m benchmarks.noisy_learning --learner-success --no-sets --merge --games breakout
    python -m benchmarks.noisy_learning --learners "lstar (vote)" --merge   # one learner
    python -m benchmarks.noisy_learning --no-sets --no-timing --held-out --merge
    python -m benchmarks.noisy_learning --quick               # as --smoke, XLA's full codegen
    python -m benchmarks.noisy_learning --smoke               # quick budgets, sapientino
"""

from __future__ import annotations

import statistics
import time
from pathlib import Path
from typing import Any

from benchmarks import noisy_cache
from benchmarks.common import (
    LSTAR_MAX_STATES,
    NOISY_LABELS,
    NOISY_TIMING_TRACES,
    UNNAMED_SUCCESS_LEARNER,
    bench_parser,
    load_result,
    md_table,
    noisy_learner,
    pretty_command,
    refinement_figures,
    results_dir,
    stored_result,
    word,
    write_combined,
    write_result,
)

NAME = "noisy_learning"
GAMES = ["sapientino", "minecraft", "breakout"]
NOISE = [0.0, 0.05, 0.1, 0.2]
NOISE_BOUND_FACTOR = 1.1  # maxsat's noise bound is this times the flip probability
MAXSAT_BUDGET_S = 30.0  # maxsat's search (returns its best DFA so far after it)
SAT_MAX_STATES = 30  # the exact SAT learner gives up beyond
CONFIDENCE = {"folds": 3, "resamples": 5, "until_accept": True}  # as the pipeline's report
TIMING_REPEATS = 3


#: the exact learners' labels but L*'s (``lstar (ORACLE)``, the game's oracle)
EXACT_LABELS = ("rpni", "rpni (sinks)", "edsm", "sat")


def known_labels() -> set[str]:
    """Every label :func:`learners` can give (L* with each oracle), for ``--learners``."""
    from rbil_jax.automata.learn import ORACLES

    return {*NOISY_LABELS, *EXACT_LABELS, *(f"lstar ({o})" for o in ORACLES)}


def learners(cfg: Any, p: float) -> list[tuple[str, str, dict[str, Any]]]:
    """``(label, algorithm, options)`` of every learner run on a set with flip rate ``p``."""
    lstar = {"oracle": cfg.oracle, "max_states": LSTAR_MAX_STATES}
    return [
        ("maxsat (MDL)", "maxsat", {"time_limit": MAXSAT_BUDGET_S}),
        ("maxsat (MDL, sinks)", "maxsat", {"time_limit": MAXSAT_BUDGET_S, "sinks": True}),
        ("maxsat (noise bound)", "maxsat",
         {"noise": round(NOISE_BOUND_FACTOR * p, 4), "time_limit": MAXSAT_BUDGET_S}),
        ("edsm_noisy", "edsm_noisy", {}),
        ("lstar (vote)", "lstar", {"oracle": "vote", "noise": round(NOISE_BOUND_FACTOR * p, 4),
                                   "max_states": LSTAR_MAX_STATES}),
        ("rpni", "rpni", {}),
        ("rpni (sinks)", "rpni", {"sinks": True}),
        ("edsm", "edsm", {}),
        ("sat", "sat", {"max_states": SAT_MAX_STATES}),
        (f"lstar ({cfg.oracle})", "lstar", lstar),
    ]


def judge(dfa: Any, true: Any, seen: set[int], feasible: Any = None) -> dict[str, Any]:
    """The pipeline's equivalence figures of ``dfa`` against ``true`` on the ``seen`` symbols,
    and (``feasible``: the expert env's :func:`rbil_jax.bolt.feasible_words`, else None) the
    same on the words the env can produce."""
    from rbil_jax.automata.dfa import equivalent, intersection, stop_at_accept

    a, b = stop_at_accept(dfa), stop_at_accept(true)
    eq, cex = equivalent(a, b, symbols=seen)
    eq_seen, _ = equivalent(dfa, true, symbols=seen)
    eq_feasible = None
    if feasible is not None:
        eq_feasible = bool(eq) or bool(equivalent(intersection(a, feasible),
                                                  intersection(b, feasible), symbols=seen)[0])
    return {"equivalent_until_accept": bool(eq), "equivalent_on_seen_symbols": bool(eq_seen),
            "counterexample_until_accept": None if cex is None else [sorted(v) for v in cex],
            "equivalent_feasible_until_accept": eq_feasible}


def run_learner(traces: Any, algorithm: str, options: dict[str, Any], true: Any,
                seen: set[int], with_confidence: bool, seed: int,
                feasible: Any = None) -> dict[str, Any]:
    """One learner on one trace set: its states, time, verdict, overruled traces, and
    (``with_confidence``) its confidence figures; an error is recorded, not raised."""
    from rbil_jax.automata.confidence import dfa_confidence
    from rbil_jax.automata.learn import learn_dfa

    t0 = time.perf_counter()
    try:
        dfa, info = learn_dfa(traces, algorithm, return_info=True, **options)
    except (ValueError, RuntimeError) as e:
        return {"status": f"{type(e).__name__}: {e}"[:160], "time_s": time.perf_counter() - t0}
    row = {"status": "ok", "time_s": time.perf_counter() - t0, "states": int(dfa.n_states),
           **judge(dfa, true, seen, feasible), "n_overruled": info.get("n_overruled"),
           "timed_out": info.get("timed_out"), "fallback": info.get("fallback"),
           "confidence": None}
    if with_confidence:
        conf = dfa_confidence(traces, algorithm, seed=seed, **CONFIDENCE, **options)
        conf["disagreements"] = conf["disagreements"][:3]
        row["confidence"] = conf
    return row


def trace_sets(entry: dict[str, Any], quick: bool, noise: list[float]):
    """``(cfg, true DFA, seen symbols, [(p, TraceSet)])``: the cached episodes labelled as the
    pipeline labels them with ``label_noise = p``."""
    from rbil_jax.pipeline import stages

    cfg = noisy_cache.config(entry["game"], entry["seed"], quick)
    _, true = stages.true_task(cfg)
    ep = noisy_cache.episodes_of(entry)
    names = tuple(entry["fluents"])
    sets = []
    for p in noise:
        c = noisy_cache.config(entry["game"], entry["seed"], quick, label_noise=p,
                               algorithm="maxsat")
        sets.append((p, stages._noisy_traces(c, ep, true, names)))
    seen = stages.seen_symbols(sets[0][1]) | set(entry["heldout_alphabet"])
    return cfg, true, seen, sets


def feasible_of(cfg: Any, true: Any) -> Any:
    """The words the expert env of ``cfg`` can produce (:func:`rbil_jax.bolt.feasible_words`
    over ``true``'s fluents), or None where the env declares nothing."""
    from rbil_jax.bolt import feasible_words
    from rbil_jax.pipeline.games import get_game

    env, _ = get_game(cfg.game).make_env("expert", cfg.env_kwargs)
    return feasible_words(env, true.fluents)


def run_game(entry: dict[str, Any], quick: bool, noise: list[float],
             log: Any = print, only: list[str] | None = None) -> list[dict[str, Any]]:
    """Every learner (or those labelled in ``only``) on every noise level of one cached
    (game, seed): the rows."""
    cfg, true, seen, sets = trace_sets(entry, quick, noise)
    feasible = feasible_of(cfg, true)
    rows = []
    for p, traces in sets:
        summ = traces.summary()
        for label, alg, opts in learners(cfg, p):
            if only is not None and label not in only:
                continue
            row = run_learner(traces, alg, opts, true, seen, label in NOISY_LABELS,
                              entry["seed"], feasible)
            rows.append({"game": entry["game"], "task": entry["task"], "seed": entry["seed"],
                         "noise": p, "learner": label, "algorithm": alg, "options": opts,
                         "true_states": int(true.n_states), "n_traces": len(traces),
                         "n_conflicting": len(traces.conflicting()),
                         "n_positive": summ["n_positive"], **row})
            log(_row_line(rows[-1]))
    return rows


def _row_line(r: dict[str, Any]) -> str:
    c = r.get("confidence") or {}
    return (f"{r['game']} s{r['seed']} p={r['noise']:.2f} {r['learner']}: "
            f"{r.get('states', r['status'][:70])} eq={r.get('equivalent_until_accept')} "
            f"{r['time_s']:.1f}s over={r.get('n_overruled')} stab={c.get('stability')}")


def timing(entry: dict[str, Any], repeats: int = TIMING_REPEATS) -> dict[str, Any]:
    """MaxSAT (MDL) on the whole-episode traces of the first :data:`NOISY_TIMING_TRACES` episodes
    of ``entry`` (Sapientino, seed 0) with 10% label noise: seconds per repeat."""
    import numpy as np

    from rbil_jax.automata.learn import learn_dfa
    from rbil_jax.automata.traces import TraceSet, flip_labels
    from rbil_jax.pipeline import stages

    cfg = noisy_cache.config(entry["game"], entry["seed"], entry["quick"])
    _, true = stages.true_task(cfg)
    ep = noisy_cache.episodes_of({**entry, "symbols": entry["symbols"][:NOISY_TIMING_TRACES]})
    clean = TraceSet.from_episodes(ep.fluents, true, tuple(entry["fluents"]), prefixes=False,
                                   drop_empty=True, lengths=ep.lengths, conflicts="keep")
    traces = flip_labels(clean, 0.1, seed=cfg.seed + 2000)
    seen = stages.seen_symbols(traces) | set(entry["heldout_alphabet"])
    times, out = [], {}
    for _ in range(repeats):
        t0 = time.perf_counter()
        dfa, info = learn_dfa(traces, "maxsat", return_info=True)
        times.append(time.perf_counter() - t0)
        out = {"states": int(dfa.n_states), "n_overruled": info["n_overruled"],
               "timed_out": info["timed_out"], **judge(dfa, true, seen)}
    return {"game": entry["game"], "seed": entry["seed"], "n_traces": len(traces),
            "n_distinct": len(set(traces.positive + traces.negative)),
            "n_positive": len(traces.positive), "noise": 0.1, "seconds": times,
            "median_s": float(np.median(times)), **out}


#: the local search's held-out check: random minimal targets (``min_states``..``max_states``
#: states before minimising, 2 fluents), ``traces`` balanced random words each, flipped at
#: ``noise``; ``quick``: a smaller version for the harness
HELD_OUT = {"targets": 12, "min_states": 4, "max_states": 6, "traces": 1000, "max_length": 12,
            "noise": 0.2}
HELD_OUT_QUICK = {"targets": 2, "min_states": 3, "max_states": 4, "traces": 200,
                  "max_length": 8, "noise": 0.2}


def held_out(spec: dict[str, Any], seed: int = 0) -> dict[str, Any]:
    """MaxSAT's local-search incumbent (:func:`rbil_jax.automata.local_search.mdl_local_search`,
    seed 0) on random targets, none of which its effort was chosen on: per target its states,
    the labels the target and the search's DFA overrule, both description lengths, equivalence
    and the search's time."""
    import numpy as np

    from rbil_jax.automata.dfa import (
        DFA,
        accepts_padded,
        equivalent,
        minimize,
        pad_symbols,
        random_dfa,
    )
    from rbil_jax.automata.local_search import mdl_local_search
    from rbil_jax.automata.maxsat import description_length
    from rbil_jax.automata.passive import build_apta_counts
    from rbil_jax.automata.traces import flip_labels, sample_traces

    fluents, rng, rows = ("a", "b"), np.random.default_rng(seed), []
    for i in range(spec["targets"]):
        size = int(rng.integers(spec["min_states"], spec["max_states"] + 1))
        target = minimize(random_dfa(rng, size, fluents))
        ts = flip_labels(sample_traces(target, spec["traces"], spec["max_length"], seed=i,
                                       balanced=True), spec["noise"], seed=i)
        words, counts = ts.words_and_counts()
        syms, lengths = pad_symbols(words)
        apta = build_apta_counts(syms, lengths, counts, 1 << len(fluents))
        t0 = time.perf_counter()
        fit = mdl_local_search(apta, seed=0)
        dt = time.perf_counter() - t0
        pred = accepts_padded(target, syms, lengths)
        truth = int(np.where(pred, counts[:, 1], counts[:, 0]).sum())
        total, m, n = int(counts.sum()), apta.n_symbols, int(fit.table.shape[0])
        found = minimize(DFA.create(fit.table, fit.accepting, 0, fluents))
        rows.append({"target": i, "target_states": int(target.n_states),
                     "apta_nodes": apta.n_nodes, "labels": total, "target_cost": truth,
                     "target_bits": description_length(int(target.n_states), m, truth, total),
                     "states": n, "cost": fit.cost,
                     "bits": description_length(n, m, fit.cost, total),
                     "equivalent": bool(equivalent(found, target)[0]), "time_s": dt})
    return {"spec": spec, "seed": seed, "rows": rows}


def learner_success(entry: dict[str, Any], quick: bool, p: float = 0.1,
                    label: str | None = None) -> dict[str, Any]:
    """``rbil_jax.imitate`` on the cached traces of ``entry`` with ``label_noise = p`` and the
    DFA learner ``label`` (of :func:`learners`, with its options but L*'s state cap, through
    ``dfa_options``; default: the game's, :func:`benchmarks.common.noisy_learner`): the learner
    trained on the learned DFA, judged by the true DFA."""
    from rbil_jax.pipeline.run import imitate

    label = label or noisy_learner(entry["game"])
    spec = noisy_cache.config(entry["game"], entry["seed"], quick)
    _, alg, opts = next(x for x in learners(spec, p) if x[0] == label)
    opts = {k: v for k, v in opts.items() if k != "max_states"}
    oracle = opts.pop("oracle", None)
    cfg = noisy_cache.config(entry["game"], entry["seed"], quick, label_noise=p,
                             algorithm=alg, confidence=False, dfa_options=opts,
                             **({"oracle": oracle} if oracle else {}))
    _, _, _, sets = trace_sets(entry, quick, [p])
    t0 = time.perf_counter()
    rep = imitate(cfg, traces=sets[0][1], artifacts=False).data
    d, le, ref = rep["dfa"], rep["learner"], refinement_figures(rep["refinement"])
    return {"game": entry["game"], "task": entry["task"], "seed": entry["seed"], "noise": p,
            "learner": label, "dfa_options": opts, "states": d["n_states"],
            "equivalent_until_accept": d["equivalent_until_accept"],
            "learner_success": le["success_rate"],
            "learner_success_learned_dfa": le["evaluation"].get("success_rate_learned_dfa"),
            "learner_env_steps": le["env_steps"],
            "probe_rounds": ref["rounds"], "probe_rounds_relearned": ref["refined"],
            "wall_s": time.perf_counter() - t0}


def stability_table(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Bootstrap stability, cross-validated accuracy and overruled share of the noise-tolerant
    learners' DFAs, grouped by equivalence with the true DFA (up to the first acceptance); only
    rows whose resampled DFAs were compared up to the first acceptance too."""
    out = []
    for eq in (True, False):
        group = [r for r in rows if (r.get("confidence") or {}).get("until_accept")
                 and r["equivalent_until_accept"] is eq]
        stab = [r["confidence"]["stability"] for r in group
                if r["confidence"]["stability"] is not None]
        cv = [r["confidence"]["cv_accuracy"] for r in group
              if r["confidence"]["cv_accuracy"] is not None]
        out.append({"equivalent": eq, "runs": len(group),
                    "stability_mean": statistics.fmean(stab) if stab else None,
                    "stability_min": min(stab) if stab else None,
                    "stability_max": max(stab) if stab else None,
                    "share_stability_1": (sum(s == 1.0 for s in stab) / len(stab)) if stab
                    else None,
                    "cv_accuracy_mean": statistics.fmean(cv) if cv else None})
    return out


# --------------------------------------------------------------------------------------------
# the run, the tables
# --------------------------------------------------------------------------------------------


def run(quick: bool, smoke: bool, games: list[str] | None = None,
        seeds: list[int] | None = None, cache: Path | None = None, success: bool = False,
        timing_on: bool = True, sets_on: bool = True,
        noise: list[float] | None = None, only: list[str] | None = None,
        success_learner: str | None = None, held_out_on: bool = False) -> dict[str, Any]:
    """The benchmark: rows for every (game, seed, noise, learner), the stability table, the
    timing run (when sapientino seed 0 is run) and (``success``) the learner-success runs
    on each seed of each game."""
    small = quick or smoke  # sized for the quick harness: sapientino's quick-budget traces
    games = games or (["sapientino"] if small else GAMES)
    seeds = seeds if seeds is not None else ([0] if quick or smoke else [0, 1, 2])
    noise = noise or ([0.0, 0.1] if small else NOISE)
    cache = Path(cache) if cache is not None else results_dir(smoke) / "cache"
    rows, sets, ls, cmd = [], [], [], pretty_command(_command())
    for g in games if sets_on else []:
        for s in seeds:
            entry = noisy_cache.collected(g, s, quick=small, cache=cache)
            sets.append({k: entry[k] for k in ("game", "seed", "task", "stats", "expert_success",
                                                "expert_env_steps", "expert_s", "collect_s")}
                        | {"command": cmd})
            rows += [r | {"command": cmd} for r in run_game(entry, small, noise, only=only)]
    result = {"quick": quick, "smoke": smoke, "noise_levels": noise, "rows": rows,
              "trace_sets": sets, "stability": stability_table(rows), "timing": None,
              "learner_success": ls, "held_out": None}
    if held_out_on:
        result["held_out"] = held_out(HELD_OUT_QUICK if small else HELD_OUT) | {"command": cmd}
    if timing_on and "sapientino" in games and 0 in seeds:
        entry = noisy_cache.collected("sapientino", 0, quick=small, cache=cache)
        result["timing"] = timing(entry, 1 if small else TIMING_REPEATS) | {"command": cmd}
    for g in games if success else []:
        for s in seeds:
            entry = noisy_cache.collected(g, s, quick=small, cache=cache)
            ls.append(learner_success(entry, small, label=success_learner) | {"command": cmd})
            print(ls[-1], flush=True)
    return result


def merge(new: dict[str, Any], old: dict[str, Any] | None) -> dict[str, Any]:
    """``new`` with the rows (by game, seed, noise level and learner), trace sets and
    learner-success runs (by game, seed and noise level) of ``old`` that ``new`` did not
    run, and ``old``'s timing when ``new`` has none (``--merge``)."""
    if not old:
        return new
    out = dict(new)
    for key in ("rows", "trace_sets", "learner_success"):
        def ident(x: dict[str, Any], key: str = key) -> tuple:
            who = {"rows": x.get("learner"),
                   "learner_success": x.get("learner", UNNAMED_SUCCESS_LEARNER)}.get(key)
            return (x["game"], x["seed"], x.get("noise"), who)

        done = {ident(x) for x in new[key]}
        out[key] = [x for x in old.get(key) or [] if ident(x) not in done] + new[key]
    out["rows"] = sorted(out["rows"], key=_row_order)
    out["trace_sets"] = sorted(out["trace_sets"], key=_row_order)
    out["timing"] = new["timing"] or old.get("timing")
    out["held_out"] = new.get("held_out") or old.get("held_out")
    out["noise_levels"] = sorted({*new["noise_levels"], *old.get("noise_levels", [])})
    out["stability"] = stability_table(out["rows"])
    return out


#: the tables' column order: the exact learners, then the noise-tolerant ones
COLUMNS = (*EXACT_LABELS, "lstar (the game's oracle)", *NOISY_LABELS)


def _row_order(x: dict[str, Any]) -> tuple:
    """Rows (and trace sets) by game as in :data:`GAMES`, seed, noise level, then learner as
    in :data:`COLUMNS`, whatever order the merged runs came in."""
    game = GAMES.index(x["game"]) if x["game"] in GAMES else len(GAMES)
    col = _column(x.get("learner", ""))
    return (game, x["game"], x["seed"], x.get("noise", -1.0),
            COLUMNS.index(col) if col in COLUMNS else len(COLUMNS), col)


def _command() -> str:
    from benchmarks.common import machine_info

    return machine_info()["command"]


def _fmt(x: Any, spec: str = ".2f") -> str:
    return "—" if x is None else format(x, spec)


def _cell(r: dict[str, Any]) -> str:
    """A learner's cell: ``5 ✓`` (states, equivalent up to acceptance), ``6 ✗``, or why not."""
    if r["status"] != "ok":
        s = r["status"]
        if "labelled both positive and negative" in s:
            return "refused (conflicts)"
        if "max_states" in s or "states" in s:
            return "gave up (> cap)"
        return s.split(":")[0]
    mark = "✓" if r["equivalent_until_accept"] else "✗"
    if not r["equivalent_until_accept"] and r.get("equivalent_feasible_until_accept"):
        mark += " (✓ on feasible words)"
    flag = " (time limit)" if r.get("timed_out") else ""
    return f"{r['states']} {mark}{flag}"


def _column(label: str) -> str:
    """The main table's column of a learner: one column for L* with the game's oracle,
    whichever it is."""
    if label.startswith("lstar") and label != "lstar (vote)":
        return "lstar (the game's oracle)"
    return label


def _main_table(rows: list[dict[str, Any]]) -> str:
    labels = list(dict.fromkeys(_column(r["learner"]) for r in rows))
    keyed = {(r["game"], r["seed"], r["noise"], _column(r["learner"])): r for r in rows}
    body = []
    for g, s, p in dict.fromkeys((r["game"], r["seed"], r["noise"]) for r in rows):
        first = next(r for r in rows if (r["game"], r["seed"], r["noise"]) == (g, s, p))
        body.append([g, s, f"{100 * p:.0f}%", f"{first['n_traces']:,}", first["n_conflicting"],
                     *[_cell(keyed[g, s, p, lab]) if (g, s, p, lab) in keyed else "—"
                       for lab in labels]])
    return md_table(["game", "seed", "noise", "traces", "conflicting", *labels], body)


def _noisy_table(rows: list[dict[str, Any]]) -> str:
    body = []
    for r in rows:
        if r["learner"] not in NOISY_LABELS:
            continue
        c = r.get("confidence") or {}
        ok = r["status"] == "ok"
        body.append([r["game"], r["seed"], f"{100 * r['noise']:.0f}%", r["learner"],
                     r.get("states", r["status"][:40]), r["true_states"],
                     r.get("equivalent_until_accept", "—") if ok else "—",
                     f"{r['time_s']:.2f}", r.get("n_overruled", "—"),
                     _fmt(c.get("stability")), _fmt(c.get("cv_accuracy"), ".4f"),
                     c.get("n_distinct_dfas", "—")])
    return md_table(["game", "seed", "noise", "learner", "states", "true", "equivalent",
                     "learn s", "overruled", "stability", "cv accuracy", "distinct DFAs"], body)


def _stability_md(table: list[dict[str, Any]]) -> str:
    return md_table(
        ["learned DFA", "runs", "stability mean", "min", "max", "share with stability 1",
         "cv accuracy mean"],
        [["equivalent" if t["equivalent"] else "not equivalent", t["runs"],
          _fmt(t["stability_mean"]), _fmt(t["stability_min"]), _fmt(t["stability_max"]),
          _fmt(t["share_stability_1"]), _fmt(t["cv_accuracy_mean"], ".4f")] for t in table])


def markdown(r: dict[str, Any]) -> str:
    """The RESULTS.md section."""
    from benchmarks.common import goal_lines

    rows = r["rows"]
    sets = r.get("trace_sets", [])
    lines = [
        "## Learning the bolt from noisy labels",
        "",
        "The pipeline's own trace sets (`rbil run GAME --seed S`'s expert, 2000 episodes, prefix "
        "labelling), each label flipped with probability p (the pipeline's `label_noise`). A cell "
        "is the learned DFA's states and ✓ when it is equivalent to the true DFA up to the first "
        "acceptance (on the symbols the traces and the held-out play contain), ✗ when not; "
        "\"refused (conflicts)\": the exact learner raises `ValueError` on conflicting labels. "
        f"maxsat's noise bound is {NOISE_BOUND_FACTOR:g} p; time limit {MAXSAT_BUDGET_S:g} s; SAT "
        f"capped at {SAT_MAX_STATES} states, L* at {LSTAR_MAX_STATES}. \"(time limit)\": the "
        "search stopped at its limit and returned its best DFA so far, so such a cell depends "
        "on the machine's load when it ran (each row's command is in the JSON). \"(✓ on "
        "feasible words)\": not equivalent, but equivalent on the words the expert env can "
        "produce (`rbil_jax.bolt.feasible_words`: on Breakout each column is emptied at most "
        "once), so every word telling the two apart is one no episode can give.",
        "",
        *goal_lines(NAME, r),
        *_feasible_lines(rows),
        "",
        "Trace sets (seeds per game: "
        + ", ".join(f"{g} {sorted({s['seed'] for s in sets if s['game'] == g})}"
                    for g in dict.fromkeys(s["game"] for s in sets)) + "):",
        "",
        md_table(["game", "task", "seed", "expert success", "positive", "negative",
                  "distinct positive", "distinct negative", "collected and learned by"],
                 [[s["game"], s["task"], s["seed"], _fmt(s["expert_success"], ".3f"),
                   s["stats"]["n_positive"], s["stats"]["n_negative"],
                   s["stats"]["n_unique_positive"], s["stats"]["n_unique_negative"],
                   f"`{s['command']}`" if s.get("command") else "—"]
                  for s in sets]),
        "",
        "The command is the last run that read the set. All rows of a set come from the same "
        "cached episodes: a cache recollected on another machine gives other expert episodes, "
        "so every row of such a set is rerun with it; a learner not run on a set shows as —.",
        "",
        "### Every learner on every set",
        "",
        _main_table(rows),
        "",
        "### The noise-tolerant learners: time, overruled traces, confidence",
        "",
        "Confidence figures as the report's (3-fold cross-validated accuracy; stability: the "
        "share of 5 bootstrap resamples whose learned DFA is equivalent to the full set's up to "
        "the first acceptance).",
        "",
        _noisy_table(rows),
        "",
        "### Bootstrap stability of equivalent vs non-equivalent DFAs",
        "",
        "Over every noise-tolerant run above:",
        "",
        _stability_md(r["stability"]),
    ]
    t = r.get("timing")
    if t:
        lines += ["", "### MaxSAT timing", "",
                  f"MaxSAT (MDL) on {t['n_traces']} traces ({t['n_distinct']} distinct, "
                  f"{t['n_positive']} labelled positive) of {t['game']} seed {t['seed']} "
                  f"(whole episodes of the first {NOISY_TIMING_TRACES} expert episodes, "
                  f"{100 * t['noise']:.0f}% label noise): "
                  + ", ".join(f"{x:.2f}" for x in t["seconds"])
                  + f" s (median {t['median_s']:.2f} s); {t['states']} states, "
                  f"{t['n_overruled']} overruled, equivalent up to acceptance: "
                  f"{t['equivalent_until_accept']}."]
    lines += _held_out_lines(r.get("held_out"))
    ls = r.get("learner_success") or []
    if ls:
        lines += ["", "### Learner trained on the noisy-learned DFA", "",
                  md_table(["game", "task", "seed", "noise", "DFA learner", "DFA states",
                            "equivalent",
                            "learner success (true DFA)", "by the learned DFA", "env steps",
                            "probe rounds that relearned the DFA", "wall s"],
                           [[x["game"], x["task"], x["seed"], f"{100 * x['noise']:.0f}%",
                             x.get("learner", UNNAMED_SUCCESS_LEARNER), x["states"],
                             x["equivalent_until_accept"],
                             _fmt(x["learner_success"], ".3f"),
                             _fmt(x["learner_success_learned_dfa"], ".3f"),
                             f"{x['learner_env_steps']:,}", _probe_cell(x),
                             f"{x['wall_s']:.0f}"] for x in ls])]
    cex = [x for x in rows if x["learner"] == noisy_learner(x["game"]) and x["status"] == "ok"
           and not x["equivalent_until_accept"]]
    if cex:
        lines += ["", "Shortest words where the goals' learner's (each game's default learner "
                  "in its noise-tolerant form) non-equivalent DFAs differ from the true one (up "
                  "to acceptance):", ""]
        lines += [f"- {x['game']} ({x['learner']}) seed {x['seed']}, {100 * x['noise']:.0f}%: "
                  f"{word(x['counterexample_until_accept'])}" for x in cex]
    return "\n".join(lines)


def _feasible_lines(rows: list[dict[str, Any]]) -> list[str]:
    """Per game where it differs from the plain verdict on some set, and per learner: the sets
    whose DFA is equivalent on the feasible words (up to the first acceptance), at <= 10% and
    at 20% noise."""
    out = []
    for g in dict.fromkeys(x["game"] for x in rows):
        mine = [x for x in rows if x["game"] == g and x.get("status") == "ok"
                and x.get("equivalent_feasible_until_accept") is not None]
        if all(x["equivalent_feasible_until_accept"] == x["equivalent_until_accept"]
               for x in mine):
            continue
        parts = []
        for lab in dict.fromkeys(x["learner"] for x in mine):
            cells = []
            for name, levels in (("<= 10%", (0.0, 0.05, 0.1)), ("20%", (0.2,))):
                xs = [x for x in mine if x["learner"] == lab and x["noise"] in levels]
                if xs:
                    ok = sum(bool(x["equivalent_feasible_until_accept"]) for x in xs)
                    cells.append(f"{ok}/{len(xs)} sets at {name}")
            parts.append(f"{lab} {', '.join(cells)}")
        out.append(f"- {g}: learned DFA equivalent to the true one on the words the env can "
                   f"produce, up to the first acceptance (not a goal): " + "; ".join(parts))
    return out


def _held_out_lines(h: dict[str, Any] | None) -> list[str]:
    """The held-out check of the local search (``--held-out``), or nothing."""
    if not h:
        return []
    rows, spec = h["rows"], h["spec"]
    shorter = sum(x["bits"] <= x["target_bits"] + 1e-9 for x in rows)
    times = sorted(x["time_s"] for x in rows)
    return ["", "### The local search on random targets (held out)", "",
            f"MaxSAT's incumbent alone (`mdl_local_search`, seed 0) on {len(rows)} random "
            f"minimal targets ({spec['min_states']}-{spec['max_states']} states before "
            f"minimising, 2 fluents; target seed {h['seed']}), each from {spec['traces']} "
            f"balanced random words of length <= {spec['max_length']} with "
            f"{100 * spec['noise']:.0f}% of the labels flipped. Its effort was chosen on two "
            f"Minecraft sets, none of these: description no longer than the target's on "
            f"{shorter}/{len(rows)}, equivalent to the target on "
            f"{sum(x['equivalent'] for x in rows)}/{len(rows)}, median time "
            f"{times[len(times) // 2]:.1f} s.", "",
            md_table(["target", "target states", "prefix-tree nodes", "labels",
                      "target overrules", "target bits", "found states", "found overrules",
                      "found bits", "equivalent", "time s"],
                     [[x["target"], x["target_states"], x["apta_nodes"], x["labels"],
                       x["target_cost"], f"{x['target_bits']:.0f}", x["states"], x["cost"],
                       f"{x['bits']:.0f}", x["equivalent"], f"{x['time_s']:.1f}"]
                      for x in rows])]


def _probe_cell(x: dict[str, Any]) -> str:
    if "probe_rounds" not in x:
        return "— (before probe rounds)"
    return f"{x['probe_rounds_relearned']} of {x['probe_rounds']}"


def main() -> None:
    p = bench_parser(__doc__, NAME, quick_help="as --smoke, with XLA's full code generation",
                     smoke_help="quick pipeline budgets, sapientino, noise 0 and 10%%")
    p.add_argument("--games", nargs="+", choices=GAMES, default=None)
    p.add_argument("--seeds", nargs="+", type=int, default=None)
    p.add_argument("--cache", type=Path, default=None,
                   help="folder of the cached trace sets (default <results>/cache)")
    p.add_argument("--merge", action="store_true",
                   help="keep the stored rows of the (game, seed) pairs not rerun")
    p.add_argument("--learner-success", action="store_true",
                   help="also train the learner on the DFA learned at 10%% noise (each seed)")
    p.add_argument("--success-learner", default=None, metavar="LABEL",
                   help="the DFA learner of --learner-success (default: the game's default "
                        "learner in its noise-tolerant form)")
    p.add_argument("--no-timing", action="store_true", help="skip the timing run")
    p.add_argument("--held-out", action="store_true",
                   help="also run the local search on random targets (held out)")
    p.add_argument("--no-sets", action="store_true",
                   help="skip the learners on the noisy sets (timing / learner success only)")
    p.add_argument("--learners", nargs="+", default=None, metavar="LABEL",
                   help="run only these learners (labels as in the tables; with --merge the "
                        "stored rows of the others are kept)")
    p.add_argument("--noise", nargs="+", type=float, default=None,
                   help=f"the label noise levels (default {NOISE})")
    p.add_argument("--combine", nargs="+", type=Path, default=None, metavar="JSON",
                   help="only merge these results (e.g. of parallel runs into other folders, "
                        "later ones winning) into the stored one, and write it")
    a = p.parse_args()
    known = known_labels()
    if a.learners and set(a.learners) - known:
        p.error(f"unknown --learners {sorted(set(a.learners) - known)}; valid: {sorted(known)}")
    if a.success_learner is not None and a.success_learner not in NOISY_LABELS:
        p.error(f"--success-learner must be one of {list(NOISY_LABELS)}")
    if a.combine:
        result = stored_result(NAME, a.smoke)
        for path in a.combine:
            result = merge(load_result(path), result)
        write_combined(NAME, result, markdown(result), smoke=a.smoke)
        print(markdown(result))
        return
    result = run(a.quick, a.smoke, a.games, a.seeds, a.cache, a.learner_success,
                 not a.no_timing, not a.no_sets, a.noise, a.learners, a.success_learner,
                 a.held_out)
    if a.merge:  # read at the end: runs of other games may have written meanwhile
        result = merge(result, stored_result(NAME, a.smoke))
    write_result(NAME, result, markdown(result), smoke=a.smoke)
    print(markdown(result))


if __name__ == "__main__":
    main()

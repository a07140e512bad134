"""Third-party JAX envs as games: navix DoorKey (``doorkey``) and gymnax's MinAtar Breakout
(``minatar-breakout``), each run end to end at its default config (what ``rbil run GAME``
does), on the seeds asked (``--seeds``, default 0); and the navix wrapper's env steps/s
against navix's own step.

Per game: expert and learner success by the true DFA (sampled actions, and greedy), the
learner's success by its learned DFA, the learned DFA's states and equivalence with the true
one, the env steps each training used and why it stopped, and the wall time per stage.

Throughput: random actions in 64 auto-resetting envs for 1000 steps (compile excluded), the
runs taking turns over several rounds: navix's own ``step`` on ``Navix-DoorKey-6x6-v0``
(symbolic observation, its auto-reset), our :class:`~rbil_jax.envs.navix_games.NavixEnv` on that
same navix env, and the two DoorKey variants with their labeller and one-hot observations.

    python -m benchmarks.third_party                       # both games + throughput
    python -m benchmarks.third_party --games doorkey --merge  # rerun one game, keep the other
    python -m benchmarks.third_party --quick               # minatar-breakout at its quick budgets,
                                                           # 2 rounds of throughput (timing)
    python -m benchmarks.third_party --smoke               # tiny throughput only (plumbing)
    python -m benchmarks.third_party --combine a/third_party.json b/third_party.json
                                        # merge seeds run in parallel (RBIL_BENCH_RESULTS_DIR)
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import Any

from benchmarks.common import (
    bench_parser,
    goal_lines,
    load_result,
    machine_info,
    md_table,
    stored_result,
    timing_summary,
    without_writer_keys,
    write_combined,
    write_result,
)

NAME = "third_party"
GAMES = ("doorkey", "minatar-breakout")  # rbil_jax.envs.navix_games, rbil_jax.envs.minatar_games


def run_game(game: str, smoke: bool, seed: int = 0) -> dict[str, Any]:
    """One ``imitate`` run of ``game`` at its defaults (``quick`` budgets with ``smoke``)."""
    from rbil_jax.pipeline import ImitationConfig, imitate

    cfg = ImitationConfig(game=game, seed=seed, quick=smoke)
    t0 = time.perf_counter()
    rep = imitate(cfg, progress=lambda s: print(s, flush=True), artifacts=False)
    d = rep.data
    return {
        "game": game, "task": d["task"]["name"], "formula": d["task"]["formula"],
        "logic": d["task"]["logic"], "seed": seed, "wall_s": time.perf_counter() - t0,
        "timings_s": d["timings_s"],
        "expert_env": d["expert"]["env"], "learner_env": d["learner"]["env"],
        "expert_success": d["expert"]["success_rate"],
        "expert_success_greedy": d["expert"]["evaluation"]["success_rate_greedy"],
        "learner_success": d["learner"]["success_rate"],
        "learner_success_greedy": d["learner"]["success_rate_greedy"],
        "learner_success_learned_dfa": d["learner"]["success_rate_learned_dfa"],
        "dfa_states": d["dfa"]["n_states"], "true_dfa_states": int(rep.true_dfa.n_states),
        "dfa_equivalent": d["dfa"]["equivalent"],
        "dfa_equivalent_until_accept": d["dfa"]["equivalent_until_accept"],
        "heldout_accuracy": d["dfa"]["heldout_accuracy"],
        "algorithm": cfg.algorithm, "dfa_options": cfg.dfa_options, "trace_stop": cfg.trace_stop,
        "env_steps": {r: d[r]["env_steps"] for r in ("expert", "learner")},
        "max_env_steps": {r: d[r]["max_env_steps"] for r in ("expert", "learner")},
        "stop_reason": {r: d[r]["stop_reason"] for r in ("expert", "learner")},
        "traces": {k: d["traces"][k] for k in ("n_positive", "n_negative")},
        "command": "python -m benchmarks.third_party " + " ".join(sys.argv[1:]),
        "measured": machine_info()["date"],
    }


def _learner(run: dict[str, Any]) -> str:
    """The DFA learner of a stored run, with its options where the run recorded any."""
    opts = run.get("dfa_options") or {}
    return run["algorithm"] + (f" (options `{json.dumps(opts, sort_keys=True)}`)" if opts else "")


def throughput(smoke: bool, rounds: int = 5) -> dict[str, Any]:
    """Random steps/s (64 envs, auto-reset, compile excluded) of navix's own step and of our
    wrappers, the runs taking turns for ``rounds`` rounds."""
    import jax
    import navix

    from rbil_jax.envs import navix_games as ng
    from rbil_jax.envs.base import random_policy, rollout

    n, steps = (8, 50) if smoke else (64, 1000)
    rounds = 1 if smoke else rounds
    raw = navix.make("Navix-DoorKey-6x6-v0", max_steps=144)

    def navix_own(key):
        ts = jax.vmap(raw.reset)(jax.random.split(key, n))

        def body(ts, k):
            a = jax.random.randint(k, (n,), 0, raw.action_space.n)
            ts = jax.vmap(raw.step)(ts, a)
            return ts, ts.reward

        return jax.lax.scan(body, ts, jax.random.split(key, steps))[1]

    def ours(env, params):
        policy = random_policy(env, params)
        return lambda key: rollout(env, params, policy, key, n, steps, keep=("reward",))[1]

    runs = {"navix step (DoorKey-6x6, symbolic)": navix_own,
            "NavixEnv, the same navix env": ours(ng.NavixEnv(raw, "raw"), ng.NavixParams(144)),
            "doorkey-expert (labelled, one-hot grid)": ours(*ng.doorkey("expert")),
            "doorkey-learner (labelled, one-hot view)": ours(*ng.doorkey("learner"))}
    fns = {k: jax.jit(f) for k, f in runs.items()}
    for f in fns.values():
        jax.block_until_ready(f(jax.random.PRNGKey(0)))
    times: dict[str, list[float]] = {k: [] for k in fns}
    for r in range(rounds):
        for k, f in fns.items():
            t0 = time.perf_counter()
            jax.block_until_ready(f(jax.random.PRNGKey(r + 1)))
            times[k].append(time.perf_counter() - t0)
    ref = next(iter(times))
    out = {}
    for k, ts in times.items():
        t = timing_summary(ts)
        per_round = sorted(a / b for a, b in zip(times[ref], ts, strict=True))
        out[k] = {"steps_per_s_median": n * steps / t["median"], "timing": t,
                  "vs_navix_per_round_median": per_round[len(per_round) // 2]}
    return {"num_envs": n, "num_steps": steps, "rounds": rounds, "runs": out,
            "measured": machine_info()["date"]}


def kept_throughput(stored: dict[str, Any]) -> dict[str, Any] | None:
    """``stored``'s throughput, dated (``measured``: the stored file's date where the
    throughput has none), for a result that keeps it under a later run's date."""
    tp = stored.get("throughput")
    date = stored.get("machine", {}).get("date", "?")
    return None if tp is None else {"measured": date, **tp}


def run(quick: bool, smoke: bool = False, games: list[str] | None = None,
        stored: dict | None = None, seeds: tuple[int, ...] = (0,)) -> dict[str, Any]:
    """The games' rows (``games``, default all; none with ``smoke``: their quick runs are the
    slow tests'; with ``quick`` minatar-breakout at its quick budgets), one per seed of
    ``seeds``, over the ``stored`` rows of other games and seeds, and the throughput (``None``
    without navix, the envs extra)."""
    import importlib.util

    default = [] if smoke else ["minatar-breakout"] if quick else list(GAMES)
    chosen = default if games is None else games
    rows = merge_runs([run_game(g, smoke or quick, s) for g in chosen for s in seeds], stored)
    if stored is not None and "doorkey" not in chosen:
        tp = kept_throughput(stored)
    else:
        tp = throughput(smoke, 2 if quick else 5) if importlib.util.find_spec("navix") else None
    return {"quick": quick, "smoke": smoke, "runs": rows, "throughput": tp}


def merge_runs(rows: list[dict[str, Any]], stored: dict | None) -> list[dict[str, Any]]:
    """``rows`` with the ``stored`` rows of the (game, seed) pairs they do not have, in game
    then seed order."""
    done = {(r["game"], r["seed"]) for r in rows}
    kept = [r for r in (stored or {}).get("runs", []) if (r["game"], r["seed"]) not in done]
    return sorted(kept + rows, key=lambda r: (list(GAMES).index(r["game"]), r["seed"]))


def combine(stored: dict[str, Any], paths: list[Path]) -> dict[str, Any]:
    """The ``stored`` result with the game rows of the results at ``paths`` (runs into other
    folders, e.g. seeds in parallel; later ones win); the throughput stays ``stored``'s (with
    its date). Without ``stored``'s name, machine, mode and goals: the writer gives them anew."""
    out = without_writer_keys(stored)
    out["throughput"] = kept_throughput(stored)
    for path in paths:
        out["runs"] = merge_runs(load_result(path)["runs"], out)
    return out


def _f(x: Any) -> str:
    return "-" if x is None else f"{x:.3f}" if isinstance(x, float) else str(x)


def markdown(result: dict[str, Any]) -> str:
    lines = ["## Third-party JAX envs as games (navix DoorKey, gymnax MinAtar Breakout)", "",
             "Each game at its default config (`rbil run GAME --seed k`, the seed in the task's "
             "column); "
             "success judged by the true DFA over 1000 episodes (sampled actions; greedy in "
             "brackets).", ""]
    rows = []
    for r in result["runs"]:
        t = r["timings_s"]
        rows.append([
            f"{r['game']} / {r['task']} (seed {r['seed']})",
            f"{r['expert_env']} → {r['learner_env']}",
            f"{_f(r['expert_success'])} ({_f(r['expert_success_greedy'])})",
            f"{_f(r['learner_success'])} ({_f(r['learner_success_greedy'])})",
            _f(r["learner_success_learned_dfa"]),
            f"{r['dfa_states']} (true {r['true_dfa_states']}); "
            f"{'yes' if r['dfa_equivalent'] else 'no'} / "
            f"{'yes' if r['dfa_equivalent_until_accept'] else 'no'}",
            f"{r['env_steps']['expert']:,} ({r['stop_reason']['expert']}) / "
            f"{r['env_steps']['learner']:,} ({r['stop_reason']['learner']})",
            ", ".join(f"{k} {v:.0f}" for k, v in t.items() if k != "total"),
            f"{t['total']:.0f}",
        ])
    lines.append(md_table(
        ["game / task", "expert → learner env", "expert success", "learner success",
         "learner by learned DFA", "learned DFA states; equivalent / until accept",
         "env steps expert / learner (stop)", "wall time per stage (s)", "total (s)"], rows))
    for r in result["runs"]:
        lines.append(f"\n- `{r['game']}` task `{r['task']}` (seed {r['seed']}, "
                     f"{r['logic']}): `{r['formula']}`; "
                     f"DFA learner {_learner(r)}, traces stopped at `{r['trace_stop']}`, "
                     f"{r['traces']['n_positive']} positive / {r['traces']['n_negative']} "
                     f"negative; command `{r['command']}`, measured {r.get('measured', '?')}.")
    lines += ["", *goal_lines(NAME, result)]
    tp = result["throughput"]
    if tp is None:
        return "\n".join(lines + ["", "Env steps/s: not measured (navix, the envs extra, is not "
                                   'installed: `pip install -e ".[envs]"`).'])
    lines += ["", f"Env steps/s, random actions, {tp['num_envs']} envs x {tp['num_steps']} "
              f"steps, auto-reset, compile excluded; median of {tp['rounds']} rounds taking "
              f"turns, and the per-round ratio to navix's own step (measured "
              f"{tp.get('measured', '?')}):", ""]
    lines.append(md_table(["env", "steps/s (median)", "vs navix's step (per round)"], [
        [k, f"{v['steps_per_s_median']:,.0f}", f"{v['vs_navix_per_round_median']:.2f}x"]
        for k, v in tp["runs"].items()]))
    return "\n".join(lines)


def main() -> None:
    p = bench_parser(__doc__, NAME)
    p.add_argument("--games", nargs="+", choices=list(GAMES), default=None)
    p.add_argument("--seeds", nargs="+", type=int, default=[0], help="seeds (default 0)")
    p.add_argument("--merge", action="store_true",
                   help="keep the stored rows of the games and seeds not rerun")
    p.add_argument("--combine", nargs="+", type=Path, default=None, metavar="JSON",
                   help="only merge the game rows of these results (e.g. of parallel runs "
                        "into other folders, later ones winning) into the stored one, and "
                        "write it")
    a = p.parse_args()
    if any(s < 0 for s in a.seeds):
        p.error("--seeds must be non-negative")
    if a.combine:
        stored = stored_result(NAME, a.smoke, row_keys=("runs",))
        if stored is None:
            p.error("--combine needs a stored result to merge into")
        result = combine(stored, a.combine)
        write_combined(NAME, result, markdown(result), smoke=a.smoke)
        print(markdown(result))
        return
    stored = stored_result(NAME, a.smoke, row_keys=("runs",)) if a.merge else None
    result = run(a.quick, a.smoke, a.games, stored, tuple(a.seeds))
    write_result(NAME, result, markdown(result), smoke=a.smoke)
    print(markdown(result))


if __name__ == "__main__":
    main()

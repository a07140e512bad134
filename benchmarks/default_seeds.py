"""Every game's default run over seeds 0-7: does the default hold on seeds nobody tuned on?

For each game, one :func:`rbil_jax.sweep` of its default task and config (what ``rbil run GAME
--seed k`` does, the learned bolt included) over the seeds, and one of Sapientino with the
continuous learner (``sapientino-continuous``: ``rbil run sapientino --learner continuous
--seed k``), and the ablations of :data:`~benchmarks.common.VARIANT_RUNS` (no goal: e.g.
``breakout-plain``, Breakout's defaults before 2026-12-25); each cell's row: expert and
learner success by the true DFA (the learner's sampled actions, the goal's figure, and greedy), the
learned DFA's states and equivalence up to acceptance, env steps used and why training
stopped, wall time. Goal per run: every seed reaches its success goal
(``benchmarks.common.DEFAULT_RUNS``, expert / learner). The sweep folders
(``$RBIL_DEFAULT_SEEDS_DIR``, default ``runs/default_seeds``) make a killed run resumable.

    python -m benchmarks.default_seeds --games sapientino minecraft   # seeds 0-7 each
    python -m benchmarks.default_seeds --merge --games breakout       # add a game, keep others
    python -m benchmarks.default_seeds --merge --games sapientino-continuous  # the brax learner
    python -m benchmarks.default_seeds --merge --games breakout-runon breakout-plain  # ablations
    python -m benchmarks.default_seeds --quick    # sapientino seed 0, quick budgets (timing)
    python -m benchmarks.default_seeds --smoke    # the same, XLA's cheapest code (plumbing)
"""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Any

from benchmarks.common import (
    DEFAULT_RUNS,
    VARIANT_RUNS,
    machine_info,
    md_table,
    merge_main,
    sweep_folder,
)

NAME = "default_seeds"
RUNS = {**DEFAULT_RUNS, **VARIANT_RUNS}
GAMES = list(RUNS)
SEEDS = list(range(8))


def run_game(key: str, seeds: list[int], small: bool, tmp: Path) -> dict[str, Any]:
    """One sweep of the run ``key`` (:data:`~benchmarks.common.DEFAULT_RUNS` or
    :data:`~benchmarks.common.VARIANT_RUNS`) over ``seeds``: its rows and whether every seed
    reached its game's success goal."""
    from rbil_jax import sweep

    d = RUNS[key]
    folder = sweep_folder("RBIL_DEFAULT_SEEDS_DIR", "runs/default_seeds", key, tmp, small)
    res = sweep(d.game, None, seeds, out_dir=folder, config={**d.config, "quick": small},
                progress=print)
    rows = sorted(res.rows, key=lambda r: r["seed"])
    ok = [d.seed_met(r) for r in rows]
    learner = [r["learner_success"] for r in rows]
    return {"game": key, "task": rows[0]["task"], "seeds": [r["seed"] for r in rows],
            "rows": rows, "seeds_met": int(sum(ok)), "all_met": all(ok),
            "learner_min": min(learner), "wall_s": res.data["wall_s"],
            "measured": machine_info()["date"]}


def run(quick: bool, smoke: bool = False, games: list[str] | None = None,
        stored: dict | None = None) -> dict[str, Any]:
    """``games`` (default all; quick and smoke: sapientino, seed 0, quick budgets);
    ``stored``: a stored result whose games not rerun are kept."""
    small = quick or smoke
    chosen = games or (["sapientino"] if small else GAMES)
    seeds = [0] if small else SEEDS
    fresh = {}
    with tempfile.TemporaryDirectory() as tmp:
        for g in chosen:
            print(f"== {g}: seeds {seeds}", flush=True)
            fresh[g] = run_game(g, seeds, small, Path(tmp))
    kept = {e["game"]: e for e in (stored or {}).get("games", [])}
    order = [g for g in GAMES if g in fresh or g in kept]
    return {"quick": quick, "smoke": smoke,
            "games": [fresh.get(g) or kept[g] for g in order]}


def _f(x: float | None) -> str:
    return "-" if x is None else f"{x:.3f}"


def _every(e: dict[str, Any]) -> str:
    """The summary's verdict: met / not met, or for a variant whether every seed reached its
    game's level (no goal of its own)."""
    if e["game"] in VARIANT_RUNS:
        return ("yes" if e["all_met"] else "no") + " (a variant: no goal)"
    return "met" if e["all_met"] else "not met"


def markdown(result: dict[str, Any]) -> str:
    rows = []
    for e in result["games"]:
        for r in e["rows"]:
            rows.append([
                f"{e['game']} / {r['task']}", r["seed"], _f(r["expert_success"]),
                f"{_f(r['learner_success'])} ({_f(r['learner_success_greedy'])})",
                f"{r['dfa_states']} ({'=' if r['dfa_equivalent_until_accept'] else '≠'})",
                f"{r['expert_env_steps']:,} ({r['expert_stop']}) / "
                f"{r['learner_env_steps']:,} ({r['learner_stop']})", f"{r['wall_s']:.0f}"])
    summary = [[e["game"], f"{e['seeds'][0]}–{e['seeds'][-1]}", f"{e['seeds_met']} of "
                f"{len(e['seeds'])}", _f(e["learner_min"]),
                _every(e), e["measured"]] for e in result["games"]]
    goals = ", ".join(f"{k} >= {d.goal[0]:g} / {d.goal[1]:g}" for k, d in DEFAULT_RUNS.items())
    return "\n".join([
        "## Every game's default run over seeds", "",
        md_table(["game", "seeds", "seeds at the goal", "least learner success",
                  "every seed", "measured"], summary), "",
        md_table(["game / task", "seed", "expert success", "learner success (greedy)",
                  "learned DFA states (≡ true up to acceptance)",
                  "env steps expert / learner (stop)", "wall s"], rows), "",
        "Each game's default task and config (`rbil run GAME --seed k`, the learned bolt; "
        "`sapientino-continuous`: `rbil run sapientino --learner continuous --seed k`), one "
        "cell of `rbil_jax.sweep` per seed; success judged by the true DFA on the config's "
        f"evaluation episodes (the learner's sampled actions: the goal's figure). Goals "
        f"(expert / learner): {goals}. Variants, beside the default with no goal: "
        + "; ".join(f"{k}: `{d.command}`" for k, d in VARIANT_RUNS.items())
        + ". Each game's rows were measured at its own date (`--merge` keeps the games not "
        "rerun).",
    ])


def main() -> None:
    merge_main(NAME, __doc__, run, markdown, "--games", GAMES, ("games",))


if __name__ == "__main__":
    main()

"""PPO presets with the TRUE task bolt, every variant of the three games, and the variant-B
ablation of the two network options (``Network.dfa_heads``, ``PPOConfig.uniform_coef``).

For each env of ``rbil_jax.learners.presets.PRESETS``: PPO with its preset and the pipeline's bolt
(progress shaping, goal reward 30, terminate on acceptance) on the game's default task, then 1000
evaluation episodes judged by the true DFA (the sampled policy, as trained: the goal's figure; and
greedy). Figures: success, env steps, wall time (compile included). The ablation trains
``sapientino-diff`` and ``minecraft-diff`` with each option off in turn.

    python -m benchmarks.presets            # 6 presets + 2 x 3 ablation runs
    python -m benchmarks.presets --quick    # the sapientino-diff preset only
    python -m benchmarks.presets --smoke    # tiny budgets (plumbing only)
    python -m benchmarks.presets --merge --envs breakout-ball   # rerun one preset (and its
                                            # ablation runs), keep the stored rows of the others

Each row records when it was measured (``measured``), so merged results stay traceable.
"""

from __future__ import annotations

import time

import jax

from benchmarks.common import (
    PRESET_SUCCESS,
    TUNED_TERMINATE_ON,
    machine_info,
    md_table,
    merge_main,
)

NAME = "presets"
ENVS = {  # env -> game
    "sapientino-omni": "sapientino", "sapientino-diff": "sapientino",
    "minecraft-teleport": "minecraft", "minecraft-diff": "minecraft",
    "breakout-bullets": "breakout", "breakout-ball": "breakout",
}
ABLATED = ["sapientino-diff", "minecraft-diff"]  # the presets with ablation runs
ABLATION = {  # label -> PPOConfig overrides on the variant-B preset
    "shared head, no uniform term": {"network": {"dfa_heads": False}, "uniform_coef": 0.0},
    "per-state heads only": {"uniform_coef": 0.0},
    "uniform term only": {"network": {"dfa_heads": False}},
}


def run_one(env_name: str, overrides: dict, smoke: bool, seed: int = 0) -> dict:
    from rbil_jax.pipeline import ImitationConfig, stages
    from rbil_jax.pipeline.games import get_game

    n = 64 if smoke else 1000
    cfg = ImitationConfig(game=ENVS[env_name], quick=smoke, eval_episodes=n,
                          terminate_on=TUNED_TERMINATE_ON)
    _, dfa = stages.true_task(cfg)
    role = "expert" if get_game(cfg.game).env_name("expert") == env_name else "learner"
    t0 = time.perf_counter()
    trained = stages.train_bolted(cfg, role, dfa, jax.random.PRNGKey(seed), overrides)
    wall = time.perf_counter() - t0
    ev = stages.verdict(cfg, trained, dfa, jax.random.PRNGKey(seed + 1))
    pcfg = trained.config
    return {
        "env": env_name, "task": cfg.task_name, "overrides": overrides,
        "dfa_heads": pcfg.network.dfa_heads, "uniform_coef": pcfg.uniform_coef,
        "env_steps": trained.env_steps, "max_env_steps": trained.max_env_steps,
        "stop_reason": trained.stop_reason, "wall_s": wall, "episodes": n,
        "success_greedy": ev["success_rate_greedy"], "success_sampled": ev["success_rate"],
        "mean_steps_to_success": ev["mean_steps_to_success"], "measured": machine_info()["date"],
        "cpu": machine_info()["cpu"],
    }


def run(quick: bool, smoke: bool = False, envs: list[str] | None = None,
        previous: dict | None = None) -> dict:
    """``envs``: the presets to run (default all), each with its ablation runs (where it has
    them); ``previous``: a stored result whose preset and ablation rows not rerun are kept."""
    rows, ablation = [], []
    only = envs
    ablated = [e for e in ABLATED if not only or e in only] if not quick else []
    envs = envs or (["sapientino-diff"] if quick else list(ENVS))
    for env_name in envs:
        print(f"== preset {env_name}", flush=True)
        rows.append(run_one(env_name, {}, smoke))
        print(f"   sampled {rows[-1]['success_sampled']:.3f} in {rows[-1]['wall_s']:.0f} s",
              flush=True)
    if previous is not None:
        fresh = {r["env"]: r for r in rows}
        stored = {r["env"]: r for r in previous.get("presets", [])}
        rows = [fresh.get(e) or stored[e] for e in ENVS if e in fresh or e in stored]
        ablation = [r for r in previous.get("ablation", []) if r["env"] not in ablated]
    for env_name in ablated:
        for label, over in ABLATION.items():
            print(f"== ablation {env_name}: {label}", flush=True)
            ablation.append({"label": label, **run_one(env_name, over, smoke)})
            print(f"   sampled {ablation[-1]['success_sampled']:.3f}", flush=True)
    ablation.sort(key=lambda r: ABLATED.index(r["env"]))
    return {"quick": quick, "smoke": smoke, "presets": rows, "ablation": ablation}


def _when(row: dict) -> str:
    """When (and on which CPU, for rows that recorded it) a row was measured."""
    cpu = row.get("cpu")
    return f"{row.get('measured', '?')}" + (f" ({cpu})" if cpu else " (CPU not recorded)")


def markdown(result: dict) -> str:
    rows = [[r["env"], r["task"], f"{r['env_steps']:,}", f"{r['wall_s']:.0f}",
             f"{r['success_sampled']:.3f}", f"{r['success_greedy']:.3f}",
             PRESET_SUCCESS[r["env"]],
             "met" if r["success_sampled"] >= PRESET_SUCCESS[r["env"]] else "**not met**"]
            for r in result["presets"]]
    out = [
        "## PPO presets with the true task bolt", "",
        md_table(["env", "task", "env steps", "wall s", "success (sampled)", "success (greedy)",
                  "goal", "met"], rows), "",
        "Each preset of `rbil_jax.learners.presets.PRESETS`, one seed, with the pipeline's bolt "
        "on the TRUE DFA (progress shaping, goal reward 30, terminate on acceptance); success "
        "judged by the true DFA on the episodes counted in the JSON (1000), sampled (the goal's "
        "figure) and greedy policy. Wall time includes compilation. Measured: "
        + "; ".join(f"{r['env']} {_when(r)}" for r in result["presets"]) + ".",
    ]
    if result["ablation"]:
        arows = [[r["env"], r["label"], r["dfa_heads"], r["uniform_coef"],
                  f"{r['success_sampled']:.3f}", f"{r['success_greedy']:.3f}",
                  _when(r)]
                 for r in result["ablation"]]
        out += ["", "Variant-B ablation (the preset with one option off; the preset row above "
                "has both on):", "",
                md_table(["env", "run", "dfa_heads", "uniform_coef", "success (sampled)",
                          "success (greedy)", "measured"], arows)]
    return "\n".join(out)


def main() -> None:
    merge_main(NAME, __doc__, run, markdown, "--envs", list(ENVS), ("presets", "ablation"))


if __name__ == "__main__":
    main()

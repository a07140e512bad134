"""The continuous learner (issue 7): brax PPO on ``sapientino-continuous`` behind a bolt.

Two runs, both judged by the TRUE rgb DFA on 1000 episodes from the fixed start:

1. **true bolt**: the preset ``PRESETS_BRAX["rgb"]`` with the true DFA as bolt (what the
   preset can do), one row per seed, and (full mode) the preset without its per-DFA-state
   heads (``dfa_heads=False``);
2. **pipeline**: ``rbil run sapientino --learner continuous`` (omni grid expert -> traces ->
   learned DFA -> continuous learner), whose report gives the learned DFA and the verdict.

Figures: env steps, training wall time (compile included), success of the sampled policy (the
goal's figure: env and start are deterministic, so the deterministic policy plays one episode
1000 times) and of the deterministic one. The pipeline run also writes
``benchmarks/results/continuous_learner.gif`` (episodes of its sampled policy).

    python -m benchmarks.continuous            # seeds 0, 1 (+ no-heads ablation) + pipeline
    python -m benchmarks.continuous --quick    # seed 0 with the true bolt for 100k steps (200
                                               # episodes judged), and the pipeline at its
                                               # quick budgets (timing)
    python -m benchmarks.continuous --smoke    # the smoke preset (plumbing only)
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

from benchmarks.common import CONTINUOUS_SUCCESS, md_table, quick_smoke_main, results_file, word

NAME = "continuous"


def run_true(seed: int, smoke: bool, overrides: dict | None = None, label: str = "true bolt",
             gif: str | None = None, episodes: int = 1000) -> dict:
    """brax PPO with the true bolt (preset ``"rgb"``, ``"smoke"`` under ``smoke``, with
    ``overrides``), judged on ``episodes`` episodes (64 under ``smoke``) sampled and as many
    deterministic."""
    import jax

    from rbil_jax.envs.sapientino import TASKS
    from rbil_jax.learners.brax_ppo import BraxAsEnv, brax_actor, train_continuous
    from rbil_jax.pipeline.artifacts import episodes_gif
    from rbil_jax.pipeline.rollout import episode_fluents, evaluate

    dfa = TASKS["rgb"].dfa()
    n = 64 if smoke else episodes
    res = train_continuous(dfa, "smoke" if smoke else "rgb", seed=seed, **(overrides or {}))
    env = BraxAsEnv(res.eval_env)
    key = jax.random.PRNGKey(seed + 1)
    sampled = evaluate(env, env.default_params, brax_actor(res, False), key, n, dfa)
    det = evaluate(env, env.default_params, brax_actor(res, True), key, n, dfa)
    if gif is not None:
        episodes_gif(env, env.default_params, brax_actor(res, True), key,
                     results_file(gif, smoke), episodes=1)
    return {
        "run": label, "seed": seed, "overrides": overrides or {}, "env_steps": res.steps,
        "train_wall_s": res.wall_s,
        "episodes": n, "success_sampled": sampled["success_rate"],
        "success_deterministic": det["success_rate"],
        "mean_steps_to_success": sampled["mean_steps_to_success"], "gif": gif,
        "deterministic_episode": episode_fluents(env, env.default_params,
                                                 brax_actor(res, True), key),
        "curve": [(s, m.get("eval/episode_bolt_accepted")) for s, m in res.history],
    }


#: ``--quick``: the true-bolt run's overrides (sized for the quick harness; not the figure)
QUICK_TRUE = {"num_timesteps": 100_000, "num_evals": 2}
QUICK_EPISODES = 200


def run_pipeline(smoke: bool, quick: bool = False) -> dict:
    """``rbil run sapientino --learner continuous`` (its quick budgets under ``smoke`` or
    ``quick``)."""
    import shutil

    from rbil_jax.pipeline import imitate

    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        rep = imitate("sapientino", {"learner": "continuous", "quick": smoke or quick},
                      out_dir=tmp,
                      progress=print)
        wall = time.perf_counter() - t0
        gif = results_file("continuous_learner.gif", smoke)
        shutil.copyfile(Path(tmp) / "learner.gif", gif)
    d = rep.data
    lr = d["learner"]
    return {
        "run": "pipeline (learned bolt)", "seed": d["seed"], "wall_s": wall,
        "timings_s": d["timings_s"], "expert_success": d["expert"]["success_rate"],
        "dfa_states": d["dfa"]["n_states"], "dfa_equivalent": d["dfa"]["equivalent"],
        "dfa_algorithm": d["dfa"]["algorithm"], "dfa_oracle": d["dfa"]["oracle"],
        "trace_stop": d["config"]["trace_stop"],
        "dfa_equivalent_until_accept": d["dfa"]["equivalent_until_accept"],
        "env_steps": lr["env_steps"], "train_wall_s": d["timings_s"]["learner"],
        "episodes": lr["evaluation"]["episodes"], "success_sampled": lr["success_rate"],
        "success_deterministic": lr["success_rate_greedy"],
        "success_learned_dfa": lr["success_rate_learned_dfa"],
        "mean_steps_to_success": lr["evaluation"]["mean_steps_to_success"], "gif": gif.name,
        "dfa_counterexample": d["dfa"]["counterexample"],
        "deterministic_episode": lr["greedy_episode"],
        "dfa_counterexample_on_seen_symbols": d["dfa"]["counterexample_on_seen_symbols"],
    }


def run(quick: bool, smoke: bool = False) -> dict:
    seeds = [0] if (quick or smoke) else [0, 1]
    rows = []
    for s in seeds:
        print(f"== true bolt, seed {s}", flush=True)
        rows.append(run_true(s, smoke, QUICK_TRUE if quick else None,
                             gif="continuous_rgb.gif" if s == 0 else None,
                             episodes=QUICK_EPISODES if quick else 1000))
        print(f"   sampled {rows[-1]['success_sampled']:.3f}", flush=True)
    if not (quick or smoke):
        print("== ablation: true bolt, seed 1, one shared output layer", flush=True)
        rows.append(run_true(1, smoke, {"dfa_heads": False}, "true bolt, no DFA heads"))
        print(f"   sampled {rows[-1]['success_sampled']:.3f}", flush=True)
    print("== pipeline", flush=True)
    rows.append(run_pipeline(smoke, quick))
    return {"quick": quick, "smoke": smoke, "rows": rows}


def markdown(result: dict) -> str:
    rows = [[r["run"], r["seed"], f"{r['env_steps']:,}", f"{r['train_wall_s']:.0f}",
             f"{r['success_sampled']:.3f}", f"{r['success_deterministic']:.3f}",
             "-" if r["mean_steps_to_success"] is None
             else f"{r['mean_steps_to_success']:.1f}"]
            for r in result["rows"]]
    pipe, first = result["rows"][-1], result["rows"][0]
    return "\n".join([
        "## Continuous learner (brax PPO on `sapientino-continuous`)", "",
        md_table(["run", "seed", "env steps", "train wall s", "success (sampled)",
                  "success (deterministic)", "mean steps to success"], rows), "",
        f"Judged by the true rgb DFA on {pipe['episodes']} episodes from the fixed start "
        "(sampled policy: the goal's figure; the deterministic policy plays one episode). "
        f"Pipeline: omni expert success {pipe['expert_success']:.3f}, learned DFA "
        f"{pipe['dfa_states']} states ({pipe.get('dfa_algorithm')}"
        + (f", {pipe['dfa_oracle']} oracle" if pipe.get("dfa_oracle") else "")
        + f", trace_stop {pipe.get('trace_stop')}; equivalent to the true one: "
        f"{pipe['dfa_equivalent']}, up to the first acceptance: "
        f"{pipe.get('dfa_equivalent_until_accept')}), "
        f"whole run {pipe['wall_s']:.0f} s; success by the learned DFA "
        f"{pipe['success_learned_dfa']:.3f}; the learned DFA's shortest word that the true "
        "DFA judges otherwise, over the symbols the games produce: "
        f"{word(pipe.get('dfa_counterexample_on_seen_symbols'))}. "
        f"GIFs of one deterministic episode: true bolt seed 0 `benchmarks/results/"
        f"{first.get('gif')}` (its fluents: {word(first.get('deterministic_episode'))}), "
        f"pipeline `benchmarks/results/{pipe['gif']}` (its fluents: "
        f"{word(pipe.get('deterministic_episode'))}). "
        f"Goal (>= {CONTINUOUS_SUCCESS:g}): "
        f"**{'met' if pipe['success_sampled'] >= CONTINUOUS_SUCCESS else 'not met'}**.",
    ])


def main() -> None:
    quick_smoke_main(NAME, __doc__, run, markdown)


if __name__ == "__main__":
    main()

"""breakout-ball over several seeds: the preset without and with its polishing phase.

One seed says little on breakout-ball: two runs of the same seed whose configs differ only in
how the learning rate is computed (the same values up to float rounding) part ways within 20
updates and ended at 0.80 and 0.17 success. This benchmark trains the ``breakout-ball`` preset
with the pipeline's bolt on the TRUE DFA (as ``benchmarks/presets.py``) for each seed, in one
``jax.vmap`` over the seeds per configuration (:func:`rbil_jax.ppo.make_train_seeds`), and
judges each seed's policy by the true DFA on 1000 episodes (sampled, the goal's figure, and
greedy). Two configurations (overrides on ``PRESETS["breakout-ball"]``): 10M steps without a
polishing phase, and the same 10M followed by 3M of polishing (``polish_share = 3/13``).

    python -m benchmarks.ball_seeds            # 4 seeds x 2 configurations (about 25 min)
    python -m benchmarks.ball_seeds --quick    # 2 seeds, a fifth of the budgets
    python -m benchmarks.ball_seeds --smoke    # tiny budgets (plumbing only)
"""

from __future__ import annotations

import time

import numpy as np

from benchmarks.common import md_table, quick_smoke_main

NAME = "ball_seeds"
ENV = "breakout-ball"
CONFIGS = {  # label -> overrides on the preset
    "10M, no polish": {"total_timesteps": 10_000_000, "polish_share": 0.0},
    "10M + 3M polish": {"total_timesteps": 13_000_000, "polish_share": 3 / 13},
}


def run_config(label: str, overrides: dict, seeds: list[int], quick: bool,
               smoke: bool) -> dict:
    import jax

    import rbil_jax.imitation as im
    from rbil_jax.ppo import make_train_seeds

    n = 64 if smoke else 1000
    cfg = im.ImitationConfig(game="breakout", quick=smoke, eval_episodes=n)
    _, dfa = im.true_task(cfg)
    env, params = im.make_env(ENV, cfg.env_kwargs)
    if smoke:  # the quick budget (QUICK_PPO), with the polishing share
        overrides = {k: v for k, v in overrides.items() if k != "total_timesteps"}
    elif quick:  # a fifth of the budget (plumbing and timing; not the figure)
        overrides = {**overrides, "total_timesteps": overrides["total_timesteps"] // 5}
    pcfg = im.ppo_config(ENV, overrides, smoke)
    benv = im.bolted(env, dfa, cfg, pcfg.gamma)
    keys = jax.numpy.stack([jax.random.PRNGKey(s) for s in seeds])
    t0 = time.perf_counter()
    out = jax.block_until_ready(make_train_seeds(pcfg, benv, params)(keys))
    wall = time.perf_counter() - t0
    rows = []
    for i, s in enumerate(seeds):
        policy = jax.tree.map(lambda x, i=i: x[i], out.params)
        ev = im.verdict(cfg, benv, params, pcfg, policy, dfa, jax.random.PRNGKey(s + 1))
        final = np.asarray(out.metrics["goal_success"][i][-5:])
        rows.append({"seed": s, "success_sampled": ev["success_rate"],
                     "success_greedy": ev["success_rate_greedy"],
                     "train_success_last5": float(np.nanmean(final))})
        print(f"   {label} seed {s}: sampled {ev['success_rate']:.3f} greedy "
              f"{ev['success_rate_greedy']:.3f}", flush=True)
    sampled = [r["success_sampled"] for r in rows]
    return {
        "label": label, "overrides": overrides, "env_steps": pcfg.num_updates * pcfg.batch_size,
        "polish_updates": pcfg.polish_updates, "episodes": n, "wall_s": wall, "seeds": rows,
        "median_sampled": float(np.median(sampled)), "min_sampled": float(min(sampled)),
        "max_sampled": float(max(sampled)),
    }


def run(quick: bool, smoke: bool = False) -> dict:
    seeds = [0, 1] if (quick or smoke) else [0, 1, 2, 3]
    configs = []
    for label, over in CONFIGS.items():
        print(f"== {ENV}: {label}, seeds {seeds}", flush=True)
        configs.append(run_config(label, over, seeds, quick, smoke))
    return {"quick": quick, "smoke": smoke, "env": ENV, "seeds": seeds, "configs": configs}


def markdown(result: dict) -> str:
    seeds = result["seeds"]
    rows = []
    for c in result["configs"]:
        per = [f"{r['success_sampled']:.3f} ({r['success_greedy']:.3f})" for r in c["seeds"]]
        rows.append([c["label"], f"{c['env_steps']:,}", *per, f"{c['median_sampled']:.3f}",
                     f"{c['min_sampled']:.3f}–{c['max_sampled']:.3f}", f"{c['wall_s']:.0f}"])
    return "\n".join([
        f"## {result['env']} over seeds: the preset without and with polishing", "",
        md_table(["run", "env steps", *[f"seed {s}: sampled (greedy)" for s in seeds],
                  "median sampled", "min–max", "wall s (all seeds)"], rows), "",
        "The `breakout-ball` preset with the pipeline's bolt on the TRUE DFA (as in the presets "
        "section), the seeds trained in one `jax.vmap`; each seed judged by the true DFA on "
        f"{result['configs'][0]['episodes']} episodes, sampled (the goal's figure) and greedy. "
        "Polishing (`PPOConfig.polish_share`): the last updates restart the learning rate at "
        "`polish_lr`, scale the entropy bonus and uniform term by `polish_reg_scale` and restart "
        "Adam. Runs differing only in float rounding diverge on this task, so compare "
        "distributions over seeds, not one seed.",
    ])


def main() -> None:
    quick_smoke_main(NAME, __doc__, run, markdown)


if __name__ == "__main__":
    main()

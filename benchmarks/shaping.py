"""Shaping ablation: PPO with the true Sapientino bolt, without shaping, with the policy-invariant
potential-based shaping and with progress shaping (see ``rbil_jax.bolt``), on the omni (variant
A) and diff (variant B) games; several seeds in one ``jax.vmap``-ed run each. Figures: the goal
success over training (true DFA = the training bolt here) per seed, and a plot
``benchmarks/results/shaping.png``.

    python -m benchmarks.shaping            # 2 variants x 3 shapings x 2 seeds, presets' budgets
    python -m benchmarks.shaping --quick    # omni only, 1 seed, 200k steps (timing; not the figure)
    python -m benchmarks.shaping --smoke    # tiny budgets (plumbing only)
"""

from __future__ import annotations

import io
import time

import jax
import numpy as np

from benchmarks.common import md_table, quick_smoke_main, results_file

NAME = "shaping"
MODES = ("none", "potential", "progress")
#: the fixed budget of each env's runs (the presets' maxima are longer: the pipeline stops
#: them when success stops rising; this comparison runs every mode for the same steps)
STEPS = {"sapientino-omni": 1_000_000, "sapientino-diff": 2_000_000}
QUICK_STEPS = 200_000  # --quick: every mode on omni for this many steps (sized for the harness)


def run_one(env_name: str, mode: str, seeds: int, steps: int | None, smoke: bool) -> dict:
    from rbil_jax.envs.base import make
    from rbil_jax.learners.ppo import make_train
    from rbil_jax.pipeline import ImitationConfig, stages
    from rbil_jax.pipeline.config import ppo_config

    cfg = ImitationConfig(game="sapientino", shaping=mode, quick=smoke)
    _, dfa = stages.true_task(cfg)
    env, params = make(env_name)
    # smoke: the quick budget (QUICK_PPO) as it is; else ``steps``, or the env's fixed budget
    over = {} if smoke else {"total_timesteps": steps or STEPS[env_name]}
    pcfg = ppo_config(env_name, over, smoke)
    benv = stages.bolted(env, dfa, cfg, pcfg.gamma)
    train = jax.jit(jax.vmap(make_train(pcfg, benv, params).train))
    t0 = time.perf_counter()
    res = train(jax.random.split(jax.random.PRNGKey(7), seeds))
    succ = np.asarray(jax.device_get(res.metrics["goal_success"]))
    wall = time.perf_counter() - t0
    final = np.nanmean(succ[:, -5:], axis=1)
    return {
        "env": env_name, "shaping": mode, "seeds": seeds, "env_steps": pcfg.env_steps,
        "wall_s": wall, "final_success": final.tolist(),
        "curve_steps": ((np.arange(succ.shape[1]) + 1) * pcfg.batch_size).tolist(),
        "curves": np.nan_to_num(succ).tolist(),
    }


def run(quick: bool, smoke: bool = False) -> dict:
    envs = ["sapientino-omni"] if (quick or smoke) else ["sapientino-omni", "sapientino-diff"]
    seeds = 1 if (quick or smoke) else 2
    rows = []
    for env_name in envs:
        for mode in MODES:
            print(f"== {env_name} / {mode}", flush=True)
            rows.append(run_one(env_name, mode, seeds, QUICK_STEPS if quick else None, smoke))
            print(f"   final success per seed {np.round(rows[-1]['final_success'], 3)}",
                  flush=True)
    out = {"quick": quick, "smoke": smoke, "runs": rows}
    plot(out, results_file("shaping.png", smoke))
    return out


def plot(result: dict, path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from rbil_jax.io import atomic_write_bytes

    envs = sorted({r["env"] for r in result["runs"]})
    fig, axes = plt.subplots(1, len(envs), figsize=(5 * len(envs), 3.5), squeeze=False)
    for ax, env_name in zip(axes[0], envs, strict=True):
        for r in result["runs"]:
            if r["env"] != env_name:
                continue
            for i, c in enumerate(r["curves"]):
                ax.plot(r["curve_steps"], c, color=f"C{MODES.index(r['shaping'])}",
                        label=r["shaping"] if i == 0 else None, alpha=0.8)
        ax.set_title(f"{env_name}: goal success (true DFA bolt)")
        ax.set_xlabel("env steps")
        ax.set_ylim(-0.02, 1.02)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90)
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())


def markdown(result: dict) -> str:
    rows = [[r["env"], r["shaping"], r["seeds"], f"{r['env_steps']:,}",
             " / ".join(f"{x:.3f}" for x in r["final_success"]), f"{r['wall_s']:.0f}"]
            for r in result["runs"]]
    return "\n".join([
        "## Shaping ablation (Sapientino, true-task bolt)", "",
        md_table(["env", "shaping", "seeds", "env steps", "final success per seed",
                  "wall s (all seeds)"], rows), "",
        "Final success: mean goal success over the last 5 updates of training. Bolt: goal reward "
        "30, terminate on acceptance (a failed episode runs on in the sink). `none`: no shaping; "
        "`potential`: gamma*phi(q') - phi(q) with phi = 0 at the episode's end (policy-invariant); "
        "`progress`: phi(q') - phi(q), never undone. Plot: `benchmarks/results/shaping.png`.",
    ])


def main() -> None:
    quick_smoke_main(NAME, __doc__, run, markdown)


if __name__ == "__main__":
    main()

"""breakout-ball over several seeds: the preset, and the earlier preset without the novelty bonus.

One seed says little on breakout-ball: two runs of the same seed whose configs differ only in
how the learning rate is computed (the same values up to float rounding) part ways within 20
updates and ended at 0.80 and 0.17 success. This benchmark trains the ``breakout-ball`` preset
with the pipeline's bolt on the TRUE DFA (as ``benchmarks/presets.py``) for each seed, one
:func:`rbil_jax.sweep` per configuration (each seed a cell: ``imitate``'s learner stage, with
the true DFA as bolt and no early stop), and judges each seed's policy by the true DFA on 1000
episodes (the cell's verdict: sampled, the goal's figure, and greedy), with the number of the 18
starts (ball ``x``, ``dx``) its greedy policy solves. The sweeps' folders
(``$RBIL_BALL_SEEDS_DIR``, default ``runs/ball_seeds``) make a killed run resumable.
Configurations (overrides on ``PRESETS["breakout-ball"]``): the earlier preset, 10M steps and
3M of polishing without the novelty bonus; 16M steps with the novelty bonus at
``novelty_coef = 1`` and 4M of polishing; the same at ``novelty_coef = 2``; and the preset, the
same at ``novelty_coef = 4``.

    python -m benchmarks.ball_seeds            # 4 seeds x 4 configurations
    python -m benchmarks.ball_seeds --merge --configs preset   # rerun one, keep the others
    python -m benchmarks.ball_seeds --quick    # the preset, 2 seeds, 1/40 of its budget
    python -m benchmarks.ball_seeds --smoke    # the preset alone, tiny budgets (plumbing)
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np

from benchmarks.common import (
    TUNED_TERMINATE_ON,
    machine_info,
    md_table,
    merge_main,
    sweep_folder,
)

NAME = "ball_seeds"
ENV = "breakout-ball"
CONFIGS = {  # key -> (label, overrides on the preset)
    "no-novelty": ("10M + 3M polish", {"total_timesteps": 13_000_000,
                                       "polish": {"share": 3 / 13}, "novelty": None}),
    "novelty-1": ("16M + 4M polish, novelty_coef 1", {"novelty": {"coef": 1.0}}),
    "novelty-2": ("16M + 4M polish, novelty_coef 2", {"novelty": {"coef": 2.0}}),
    "preset": ("16M + 4M polish, novelty_coef 4 (the preset)", {}),
}


def solved_starts(benv, env, params, network, policy) -> list[bool]:
    """Whether the greedy ``policy`` reaches acceptance from each start of
    :func:`benchmarks.ball_ceiling.starts` (ball ``x``, ``dx``), by the bolt's (true) DFA."""
    import jax
    import jax.numpy as jnp

    from benchmarks.ball_ceiling import starts

    horizon = int(params.max_steps_in_episode)

    def episode(x, dx):
        _, st = benv.reset_env(jax.random.PRNGKey(0), params)
        es = st.env_state.replace(ball_x=x, ball_dx=dx)
        st = st.replace(env_state=es)
        obs = benv._obs(env.get_obs(es), st.bolt.q)

        def body(c, k):
            obs, st, done, acc = c
            logits, _ = network.apply(policy, obs[None])
            nobs, nst, _, term, info = benv.step_env(k, st, jnp.argmax(logits[0]), params)
            acc = acc | (~done & info["goal_reached"][0])
            return (nobs, nst, done | term | (nst.env_state.time >= horizon), acc), None

        keys = jax.random.split(jax.random.PRNGKey(0), horizon)
        return jax.lax.scan(body, (obs, st, False, False), keys)[0][3]

    xs, dxs = (jnp.asarray(v, jnp.int32) for v in zip(*starts(env), strict=True))
    return [bool(ok) for ok in jax.jit(jax.vmap(episode))(xs, dxs)]


def cell_policy(cfg, folder: Path):
    """A finished cell's learner: ``(bolted env, env, params, network, policy params,
    training metrics)`` from its checkpoint (``checkpoints/learner.msgpack``)."""
    import jax

    from rbil_jax.learners.ppo import make_train
    from rbil_jax.pipeline import stages
    from rbil_jax.pipeline.config import ppo_config
    from rbil_jax.pipeline.games import get_game
    from rbil_jax.pipeline.training import load_run

    game = get_game(cfg.game)
    env, params = game.make_env("learner", cfg.env_kwargs)
    pcfg = ppo_config(game.env_name("learner"), cfg.learner_ppo, cfg.quick)
    benv = stages.bolted(env, stages.true_task(cfg)[1], cfg, pcfg.gamma)
    trainer = make_train(pcfg, benv, params)
    runner, metrics = load_run(folder / "checkpoints" / "learner.msgpack",
                               trainer.init(jax.random.PRNGKey(0)))
    return benv, env, params, trainer.network, trainer.policy(runner), metrics


def run_config(key: str, seeds: list[int], quick: bool, smoke: bool, tmp: Path) -> dict:
    """One configuration of :data:`CONFIGS` over ``seeds``: a :func:`rbil_jax.sweep` of the
    learner stage (the true DFA as bolt), then each seed's starts solved."""
    from rbil_jax import sweep
    from rbil_jax.pipeline.config import ppo_config

    label, overrides = CONFIGS[key]
    n = 64 if smoke else 1000
    if smoke:  # the quick budget (QUICK_PPO), with the polishing share
        overrides = {k: v for k, v in overrides.items() if k != "total_timesteps"}
    elif quick:  # a fortieth of the budget (plumbing and timing; not the figure)
        steps = overrides.get("total_timesteps", ppo_config(ENV, {}, False).total_timesteps)
        overrides = {**overrides, "total_timesteps": steps // 40}
    # the whole budget: no early stop unless every episode of the window succeeds
    config = {"quick": smoke, "eval_episodes": n, "learner_ppo": overrides,
              "target_success": 1.0, "patience": 1.0, "terminate_on": TUNED_TERMINATE_ON}
    small = quick or smoke
    folder = sweep_folder("RBIL_BALL_SEEDS_DIR", "runs/ball_seeds",
                          key if small else f"{key}-full", tmp, small)
    res = sweep("breakout", None, seeds, out_dir=folder, config=config, bolt="true",
                progress=print)
    pcfg = ppo_config(ENV, overrides, smoke)
    rows = []
    for cell, row in zip(sorted(res.ran + res.skipped, key=lambda c: c.seed), res.rows,
                         strict=True):
        benv, env, params, network, policy, metrics = cell_policy(
            cell.config, res.cell_dir(cell.task, cell.seed))
        solved = solved_starts(benv, env, params, network, policy)
        final = np.asarray(metrics["goal_success"][-5:])
        rows.append({"seed": cell.seed, "success_sampled": row["learner_success"],
                     "success_greedy": row["learner_success_greedy"],
                     "starts_solved": int(sum(solved)), "starts": len(solved),
                     "train_success_last5": float(np.nanmean(final)),
                     "env_steps_used": row["learner_env_steps"]})
        print(f"   {label} seed {cell.seed}: sampled {row['learner_success']:.3f} greedy "
              f"{row['learner_success_greedy']:.3f}, starts {sum(solved)}/{len(solved)}",
              flush=True)
    sampled = [r["success_sampled"] for r in rows]
    return {
        "label": label, "overrides": overrides, "measured": machine_info()["date"],
        "env_steps": pcfg.env_steps, "polish_updates": pcfg.polish_updates, "episodes": n,
        "wall_s": res.data["per_task"][res.data["tasks"][0]]["wall_s"], "seeds": rows,
        "median_sampled": float(np.median(sampled)), "min_sampled": float(min(sampled)),
        "max_sampled": float(max(sampled)),
    }


def run(quick: bool, smoke: bool = False, keys: list[str] | None = None,
        stored: dict | None = None) -> dict:
    """``keys``: the configurations to run (default all; with ``smoke`` the preset alone, each
    cell being a pipeline run that compiles its own programs; with ``quick`` the preset alone);
    ``stored``: a stored result whose
    configurations are kept (by label, with their own ``measured`` date) where not rerun."""
    seeds = [0, 1] if (quick or smoke) else [0, 1, 2, 3]
    fresh = {}
    with tempfile.TemporaryDirectory() as tmp:
        for key in keys or (["preset"] if smoke or quick else list(CONFIGS)):
            label = CONFIGS[key][0]
            print(f"== {ENV}: {label}, seeds {seeds}", flush=True)
            fresh[label] = run_config(key, seeds, quick, smoke, Path(tmp))
    return {"quick": quick, "smoke": smoke, "env": ENV, "seeds": seeds,
            "configs": merge_configs(fresh, (stored or {}).get("configs", []), seeds)}


def merge_configs(fresh: dict[str, dict], previous: list[dict], seeds: list[int]) -> list[dict]:
    """The rows of :data:`CONFIGS` in its order: the ``fresh`` one (by label) where rerun, else
    the stored one of ``previous`` measured on the same ``seeds``; configurations with neither
    (and stored labels no longer in ``CONFIGS``) are left out."""
    kept = {c["label"]: c for c in previous if c.get("seeds_run", seeds) == seeds}
    out = []
    for label, _ in CONFIGS.values():
        c = fresh.get(label) or kept.get(label)
        if c is not None:
            out.append({**c, "seeds_run": seeds})
    return out


def markdown(result: dict) -> str:
    seeds = result["seeds"]
    rows = []
    for c in result["configs"]:
        per = [f"{r['success_sampled']:.3f} ({r['success_greedy']:.3f}"
               + (f"; {r['starts_solved']}/{r['starts']}" if "starts_solved" in r else "") + ")"
               for r in c["seeds"]]
        rows.append([c["label"], f"{c['env_steps']:,}", *per, f"{c['median_sampled']:.3f}",
                     f"{c['min_sampled']:.3f}–{c['max_sampled']:.3f}", f"{c['wall_s']:.0f}",
                     c.get("measured", "?")])
    return "\n".join([
        f"## {result['env']} over seeds: the preset with and without the novelty bonus", "",
        md_table(["run", "env steps",
                  *[f"seed {s}: sampled (greedy; starts solved)" for s in seeds],
                  "median sampled", "min–max", "wall s (all seeds)", "measured"], rows), "",
        "The `breakout-ball` preset with the pipeline's bolt on the TRUE DFA (as in the presets "
        "section), each seed one cell of `rbil_jax.sweep` (the pipeline's learner stage, no "
        "early stop; rows measured before the sweep trained the seeds in one `jax.vmap`); each "
        f"seed judged by the true DFA on {result['configs'][0]['episodes']} episodes, sampled "
        "(the goal's figure) and greedy. "
        "Polishing (`PPOConfig.polish`): the last updates restart the learning rate, scale the "
        "entropy bonus and uniform term by `Polish.reg_scale` and restart Adam. Novelty bonus "
        "(`PPOConfig.novelty`): `coef / sqrt(n)` per step, `n` the run's visits of the new "
        "observation's SimHash bucket. Starts solved: of the 18 starts "
        "(ball x, dx), those the greedy policy completes (one, x=3 dx=+1, is unsolvable: see the "
        "ceiling section); not measured for rows from before this column. Runs differing only "
        "in float rounding diverge on this task, so compare distributions over seeds, not one "
        "seed. Each row was measured at its own date (`--merge` keeps the rows not rerun).",
    ])


def main() -> None:
    merge_main(NAME, __doc__, run, markdown, "--configs", sorted(CONFIGS), ("configs",))


if __name__ == "__main__":
    main()

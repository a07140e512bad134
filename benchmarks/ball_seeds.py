"""breakout-ball over several seeds: the preset, and the earlier preset without the novelty bonus.

One seed says little on breakout-ball: two runs of the same seed whose configs differ only in
how the learning rate is computed (the same values up to float rounding) part ways within 20
updates and ended at 0.80 and 0.17 success. This benchmark trains the ``breakout-ball`` preset
with the pipeline's bolt on the TRUE DFA (as ``benchmarks/presets.py``) for each seed, in one
``jax.vmap`` over the seeds per configuration (``rbil_jax.learners.ppo.make_train_seeds``), and
judges each seed's policy by the true DFA on 1000 episodes (sampled, the goal's figure, and
greedy), with the number of the 18 starts (ball ``x``, ``dx``) its greedy policy solves.
Configurations (overrides on ``PRESETS["breakout-ball"]``): the earlier preset, 10M steps and
3M of polishing without the novelty bonus; 16M steps with the novelty bonus at
``novelty_coef = 1`` and 4M of polishing; the same at ``novelty_coef = 2``; and the preset, the
same at ``novelty_coef = 4``.

    python -m benchmarks.ball_seeds            # 4 seeds x 4 configurations
    python -m benchmarks.ball_seeds --merge --configs preset   # rerun one, keep the others
    python -m benchmarks.ball_seeds --quick    # 2 seeds, a fifth of the budgets
    python -m benchmarks.ball_seeds --smoke    # tiny budgets (plumbing only)
"""

from __future__ import annotations

import time

import numpy as np

from benchmarks.common import machine_info, md_table, merge_main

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


def run_config(label: str, overrides: dict, seeds: list[int], quick: bool,
               smoke: bool) -> dict:
    import jax

    from rbil_jax.envs.base import make
    from rbil_jax.learners.networks import make_network
    from rbil_jax.learners.ppo import actor, make_train_seeds
    from rbil_jax.pipeline import ImitationConfig, stages
    from rbil_jax.pipeline.config import ppo_config
    from rbil_jax.pipeline.rollout import evaluate

    n = 64 if smoke else 1000
    cfg = ImitationConfig(game="breakout", quick=smoke, eval_episodes=n)
    _, dfa = stages.true_task(cfg)
    env, params = make(ENV, **cfg.env_kwargs)
    if smoke:  # the quick budget (QUICK_PPO), with the polishing share
        overrides = {k: v for k, v in overrides.items() if k != "total_timesteps"}
    elif quick:  # a fifth of the budget (plumbing and timing; not the figure)
        steps = overrides.get("total_timesteps", ppo_config(ENV, {}, False).total_timesteps)
        overrides = {**overrides, "total_timesteps": steps // 5}
    pcfg = ppo_config(ENV, overrides, smoke)
    benv = stages.bolted(env, dfa, cfg, pcfg.gamma)
    keys = jax.numpy.stack([jax.random.PRNGKey(s) for s in seeds])
    t0 = time.perf_counter()
    out = jax.block_until_ready(make_train_seeds(pcfg, benv, params)(keys))
    wall = time.perf_counter() - t0
    network = make_network(pcfg.network, benv.num_actions, benv)
    rows = []
    for i, s in enumerate(seeds):
        policy = jax.tree.map(lambda x, i=i: x[i], out.params)
        k = jax.random.PRNGKey(s + 1)
        ev = evaluate(benv, params, actor(network, policy), k, n, dfa)
        ev["success_rate_greedy"] = evaluate(benv, params, actor(network, policy, True), k, n,
                                             dfa)["success_rate"]
        final = np.asarray(out.metrics["goal_success"][i][-5:])
        solved = solved_starts(benv, env, params, network, policy)
        rows.append({"seed": s, "success_sampled": ev["success_rate"],
                     "success_greedy": ev["success_rate_greedy"],
                     "starts_solved": int(sum(solved)), "starts": len(solved),
                     "train_success_last5": float(np.nanmean(final))})
        print(f"   {label} seed {s}: sampled {ev['success_rate']:.3f} greedy "
              f"{ev['success_rate_greedy']:.3f}, starts {sum(solved)}/{len(solved)}", flush=True)
    sampled = [r["success_sampled"] for r in rows]
    return {
        "label": label, "overrides": overrides, "measured": machine_info()["date"],
        "env_steps": pcfg.env_steps,
        "polish_updates": pcfg.polish_updates, "episodes": n, "wall_s": wall, "seeds": rows,
        "median_sampled": float(np.median(sampled)), "min_sampled": float(min(sampled)),
        "max_sampled": float(max(sampled)),
    }


def run(quick: bool, smoke: bool = False, keys: list[str] | None = None,
        stored: dict | None = None) -> dict:
    """``keys``: the configurations to run (default all); ``stored``: a stored result whose
    configurations are kept (by label, with their own ``measured`` date) where not rerun."""
    seeds = [0, 1] if (quick or smoke) else [0, 1, 2, 3]
    fresh = {}
    for key in keys or list(CONFIGS):
        label, over = CONFIGS[key]
        print(f"== {ENV}: {label}, seeds {seeds}", flush=True)
        fresh[label] = run_config(label, over, seeds, quick, smoke)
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
        "section), the seeds trained in one `jax.vmap`; each seed judged by the true DFA on "
        f"{result['configs'][0]['episodes']} episodes, sampled (the goal's figure) and greedy. "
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

"""Sample efficiency: env steps until a learner succeeds, judged by the TRUE DFA, against the
original code's budgets.

For every game's expert env (variant A) and learner env (variant B), with the true task DFA as
the bolt (the pipeline's: progress shaping, goal reward 30, terminate on acceptance), each
learner (``ppo``, ``sarsa_lambda``, ``q_crm``, ``rmax_crm``) trains with its preset
(:func:`rbil_jax.learners.presets.learner_preset`), several seeds in one vmap, and is evaluated
at checkpoints by :mod:`rbil_jax.pipeline.rollout` (its episodes judged by the true DFA; the
actor as trained, ``actor(params, False)``; all seeds in one rollout). The figure per learner
and env: the first checkpoint at which the median success over seeds reaches 0.95, and whether
that is within the original's budget (its ``*_config.yaml`` ``nb_steps``: Breakout 75k / 75k,
Sapientino 75k / 75k, Minecraft 30k / 100k, expert / learner). Tabular learners train to the
last evaluation point (4x the budget, rmax_crm 2x; 2x with --quick); PPO to its preset's steps
(capped). ``rmax_crm``'s actor is its exploiter (the greedy policy of the model's best known
return), not its optimistic explorer.
Curves: one plot per game, budgets marked. Wall time: training only (compile included), all
seeds together.

    python -m benchmarks.sample_efficiency            # 7 envs x 4 learners x 3 seeds
    python -m benchmarks.sample_efficiency --quick    # sapientino-diff, 2 seeds, few checkpoints,
                                                      # PPO <= 400k (--envs: others too)
    python -m benchmarks.sample_efficiency --smoke    # sapientino-omni, tiny budgets
    python -m benchmarks.sample_efficiency --merge --envs breakout-ball   # rerun one env
    python -m benchmarks.sample_efficiency --merge --envs breakout-ball --learners rmax_crm
                                          # rerun one learner there, keep the env's others
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.common import (
    ORIGINAL_BUDGETS,
    SAMPLE_SUCCESS,
    TUNED_TERMINATE_ON,
    machine_info,
    md_table,
    merge_main,
    result_stem,
    results_dir,
)

NAME = "sample_efficiency"
ENVS = {  # env -> (game, role)
    "sapientino-omni": ("sapientino", "expert"), "sapientino-diff": ("sapientino", "learner"),
    "minecraft-teleport": ("minecraft", "expert"), "minecraft-diff": ("minecraft", "learner"),
    "breakout-bullets": ("breakout", "expert"), "breakout-ball": ("breakout", "learner"),
    "breakout-ball-fixed": ("breakout", "learner"),
}
#: rows on a registered env with params overridden: name -> (env, params overrides);
#: ``breakout-ball-fixed`` is breakout-ball from the original's one fixed start instead of its
#: random ones (``benchmarks.ball_ceiling`` finds a solution from the former)
VARIANTS = {"breakout-ball-fixed": ("breakout-ball", {"random_start": False})}
LEARNERS = ("ppo", "sarsa_lambda", "q_crm", "rmax_crm")
# evaluation points per mode, as multiples of the original budget; tabular learners train to
# the last, PPO to its capped preset; rmax_crm's sweeps cost more per step, so its run stops
# at 2x the budget
POINTS = {
    "smoke": {"tabular": (1.0,), "ppo": (1.0,)},
    "quick": {"tabular": (0.25, 0.5, 1.0, 2.0), "ppo": (1.0, 2.0, 4.0)},
    "full": {"tabular": (0.1, 0.2, 0.3, 0.5, 0.75, 1.0, 1.5, 2.0, 3.0, 4.0),
             "ppo": (0.5, 1.0, 2.0, 4.0, 8.0, 16.0, 32.0, 64.0, 128.0),
             "rmax_crm": (0.1, 0.2, 0.3, 0.5, 0.75, 1.0, 1.5, 2.0)},
}
SIZES = {  # seeds, episodes per seed and checkpoint, PPO step cap
    "smoke": (1, 16, 16 * 32 * 4), "quick": (2, 100, 400_000), "full": (3, 200, 3_000_000),
}


def points(algo: str, mode: str) -> tuple[float, ...]:
    """The mode's evaluation points of ``algo`` (multiples of the budget)."""
    table = POINTS[mode]
    return table.get(algo, table["ppo" if algo == "ppo" else "tabular"])


def budget(env_name: str) -> int:
    game, role = ENVS[env_name]
    return ORIGINAL_BUDGETS[game][0 if role == "expert" else 1]


def registered(env_name: str) -> tuple[str, dict[str, Any]]:
    """``(registered env, params overrides)`` of a row (its own name and none but for
    :data:`VARIANTS`)."""
    return VARIANTS.get(env_name, (env_name, {}))


def learner_config(algo: str, env_name: str, mode: str) -> Any:
    """The learner's preset for the env, trained to the mode's last point (tabular) or its
    preset's steps capped (PPO); tiny under smoke."""
    from rbil_jax.learners.presets import learner_preset
    from rbil_jax.pipeline.config import QUICK_PPO

    cfg = learner_preset(algo, registered(env_name)[0])
    cap = SIZES[mode][2]
    if algo == "ppo":
        cfg = cfg.replace(**QUICK_PPO) if mode == "smoke" else cfg
        return cfg.replace(total_timesteps=min(cfg.total_timesteps, cap))
    steps = int(points(algo, mode)[-1] * budget(env_name))
    if mode == "smoke":
        return cfg.replace(num_envs=16, num_steps=32, total_timesteps=16 * 32 * 4)
    return cfg.replace(total_timesteps=steps)


def checkpoints(algo: str, env_name: str, cfg: Any, mode: str) -> list[int]:
    """Update counts at which to evaluate (sorted, distinct, at least 1, the last update
    included)."""
    batch = cfg.env_steps // cfg.num_updates
    ups = {max(1, int(p * budget(env_name)) // batch) for p in points(algo, mode)}
    return sorted(u for u in ups | {cfg.num_updates} if u <= cfg.num_updates)


def bolted_env(env_name: str, gamma: float):
    """``(bolted env, params, true DFA)``: the pipeline's bolt on the game's true task."""
    from rbil_jax.envs.base import make
    from rbil_jax.pipeline.config import ImitationConfig
    from rbil_jax.pipeline.stages import bolted, true_task

    cfg = ImitationConfig(game=ENVS[env_name][0], terminate_on=TUNED_TERMINATE_ON)
    _, dfa = true_task(cfg)
    base, overrides = registered(env_name)
    env, params = make(base, **cfg.env_kwargs, **overrides)
    return bolted(env, dfa, cfg, gamma), params, dfa


def make_trainer(algo: str, cfg: Any, benv: Any, params: Any):
    from rbil_jax.learners.registry import make_train

    return make_train(algo, cfg, benv, params)


def seeds_evaluator(trainer, benv, params, dfa, seeds: int, episodes: int):
    """``evaluate(policies, key) -> float[S]``: the success rate of each seed's actor
    (``policies`` stacked over ``seeds``), judged by the true DFA, all seeds' episodes in one
    rollout (:func:`rbil_jax.pipeline.rollout.rollout_fn`: compiled once, the policies an
    argument, so every checkpoint reuses it; judged with
    :func:`~rbil_jax.pipeline.rollout.judge`, as ``evaluate`` does)."""
    import jax

    from rbil_jax.pipeline import rollout as ro

    def act(policies, k, obs):
        obs = obs.reshape((seeds, episodes) + obs.shape[1:])
        ks = jax.random.split(k, seeds)
        a = jax.vmap(lambda p, kk, o: trainer.actor(p, False)(kk, o))(policies, ks, obs)
        return a.reshape(-1)

    run = ro.rollout_fn(benv, params, act, seeds * episodes)

    def evaluate(policies, key) -> np.ndarray:
        eps = run(key, policies)
        return ro.judge(eps, dfa, benv.fluent_names).reshape(seeds, episodes).mean(axis=1)

    return evaluate


def run_one(env_name: str, algo: str, mode: str) -> dict[str, Any]:
    """Train ``algo`` on ``env_name`` (seeds in one vmap), evaluated at its checkpoints."""
    import jax

    seeds, episodes, _ = SIZES[mode]
    cfg = learner_config(algo, env_name, mode)
    benv, params, dfa = bolted_env(env_name, cfg.gamma)
    trainer = make_trainer(algo, cfg, benv, params)
    points = checkpoints(algo, env_name, cfg, mode)
    chunk = int(np.gcd.reduce(np.diff([0, *points])))
    run = jax.jit(jax.vmap(lambda r: jax.lax.scan(lambda r, _: trainer.update(r), r, None,
                                                  length=chunk)[0]))
    keys = jax.random.split(jax.random.PRNGKey(0), seeds)
    runner = jax.jit(jax.vmap(trainer.init))(keys)
    batch = cfg.env_steps // cfg.num_updates
    evaluate = seeds_evaluator(trainer, benv, params, dfa, seeds, episodes)
    steps, success, train_s, done = [], [], 0.0, 0
    for p in points:
        t0 = time.perf_counter()
        while done < p:
            runner = run(runner)
            done += chunk
        jax.block_until_ready(runner)
        train_s += time.perf_counter() - t0
        policies = jax.vmap(trainer.policy)(runner)
        rate = evaluate(policies, jax.random.PRNGKey(1000 + done))
        steps.append(done * batch)
        success.append([float(x) for x in rate])
        print(f"  {env_name} {algo}: {done * batch:>9,} steps  success "
              f"{np.round(rate, 3).tolist()}  [{train_s:.0f} s]", flush=True)
    med = [float(np.median(s)) for s in success]
    first = next((st for st, m in zip(steps, med, strict=True) if m >= SAMPLE_SUCCESS), None)
    per_seed = [next((st for st, s in zip(steps, success, strict=True) if s[i] >= SAMPLE_SUCCESS),
                     None) for i in range(seeds)]
    return {"config": {k: _plain(v) for k, v in vars(cfg).items()}, "steps": steps,
            "success": success, "median": med, "steps_to_success": first,
            "steps_to_success_per_seed": per_seed,
            "within_budget": first is not None and first <= budget(env_name),
            "train_wall_s": train_s, "seeds": seeds, "episodes_per_eval": episodes,
            "measured": machine_info()["date"]}


def _plain(v: Any) -> Any:
    if isinstance(v, int | float | str | bool) or v is None:
        return v
    if isinstance(v, tuple | list):
        return [_plain(x) for x in v]
    return repr(v)


def run(quick: bool, smoke: bool = False, envs: list[str] | None = None,
        previous: dict | None = None, learners: list[str] | None = None) -> dict:
    """Every learner of ``learners`` (default all) on every env of ``envs``; ``previous``: the
    stored result, whose rows of the other envs, and of the other learners of these envs, are
    kept."""
    mode = "smoke" if smoke else ("quick" if quick else "full")
    names = envs or (["sapientino-omni"] if smoke else ["sapientino-diff"] if quick
                     else list(ENVS))
    stored = {e["env"]: e for e in (previous or {}).get("envs", [])}
    fresh = {}
    for env_name in names:
        print(f"== {env_name}", flush=True)
        kept = stored.get(env_name, {}).get("learners", {}) if learners else {}
        ran = {a: run_one(env_name, a, mode) for a in (learners or LEARNERS)}
        learners_of = {**kept, **ran}
        order = [a for a in LEARNERS if a in learners_of]
        game, role = ENVS[env_name]
        fresh[env_name] = {"env": env_name, "game": game, "role": role,
                           "budget": budget(env_name),
                           "learners": {a: learners_of[a] for a in order}}
    rows = [fresh.get(e) or stored[e] for e in ENVS if e in fresh or e in stored]
    return {"quick": quick, "smoke": smoke, "learners": list(LEARNERS), "envs": rows,
            "success_level": SAMPLE_SUCCESS}


def _steps(s: int | None) -> str:
    return "not reached" if s is None else f"{s:,}"


def markdown(result: dict, pngs: dict[str, str] | None = None) -> str:
    episodes = next((x["episodes_per_eval"] for e in result["envs"]
                     for x in e["learners"].values()), 0)
    rows = []
    for e in result["envs"]:
        for algo, x in e["learners"].items():
            rows.append([e["env"], e["role"], f"{e['budget']:,}", algo,
                         _steps(x["steps_to_success"]),
                         ", ".join(_steps(s) for s in x["steps_to_success_per_seed"]),
                         "yes" if x["within_budget"] else "**no**",
                         f"{x['median'][-1]:.3f} at {x['steps'][-1]:,}",
                         f"{x['train_wall_s']:.0f}"])
    out = [
        "## Sample efficiency: env steps to 0.95 success (true DFA)", "",
        f"Each learner's preset with the true task DFA as bolt; success of the actor as trained "
        f"judged by the true DFA at checkpoints (median over seeds; "
        f"{episodes} "
        "episodes per seed and checkpoint). Budget: the original code's `nb_steps`. Wall: "
        "training of all seeds together (one vmap), compile included. `breakout-ball-fixed`: "
        "`breakout-ball` from the original's one fixed start (`random_start=False`: the centre, "
        "moving down and right) instead of its random ones (what any policy can reach from "
        "those: the breakout-ball ceiling section).", "",
        md_table(["env", "role", "budget", "learner", "steps to 0.95 (median)", "per seed",
                  "within budget", "final median success", "wall s"], rows),
    ]
    for game, png in (pngs or {}).items():
        out += ["", f"![{game}](results/{png})"]
    return "\n".join(out)


def plot(result: dict, game: str, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 4.5))
    colors = {"ppo": "C0", "sarsa_lambda": "C1", "q_crm": "C2", "rmax_crm": "C3"}
    for e in (x for x in result["envs"] if x["game"] == game):
        ls = "-" if e["role"] == "expert" else ":" if e["env"] in VARIANTS else "--"
        for algo, x in e["learners"].items():
            s = np.asarray(x["success"])
            ax.plot(x["steps"], np.median(s, 1), ls, color=colors.get(algo, "k"), marker=".",
                    label=f"{algo}, {e['env']}")
            ax.fill_between(x["steps"], s.min(1), s.max(1), color=colors.get(algo, "k"),
                            alpha=0.12)
    exp, learn = ORIGINAL_BUDGETS[game]
    ax.axvline(exp, color="gray", ls="-", lw=1)
    ax.axvline(learn, color="gray", ls="--", lw=1)
    ax.text(exp, 0.02, f" expert budget {exp // 1000}k", rotation=90, color="gray", va="bottom")
    ax.text(learn, 0.5, f" learner budget {learn // 1000}k", rotation=90, color="gray")
    ax.axhline(SAMPLE_SUCCESS, color="gray", ls=":", lw=1)
    ax.set_xscale("log")
    ax.set_xlabel("env steps")
    ax.set_ylabel("success, true DFA (median over seeds)")
    variants = ", its variant (dotted)" if any(
        e["env"] in VARIANTS for e in result["envs"] if e["game"] == game) else ""
    ax.set_title(f"{game}: expert env (solid) and learner env (dashed){variants}")
    ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def main() -> None:
    written: dict[str, str] = {}

    def md(result: dict) -> str:
        smoke = bool(result.get("smoke"))
        for game in sorted({e["game"] for e in result["envs"]}):
            stem = result_stem(f"{NAME}_{game}", machine_info())
            png = results_dir(smoke) / f"{stem}.png"
            png.parent.mkdir(parents=True, exist_ok=True)
            plot(result, game, png)
            written[game] = png.name
        result["plots"] = dict(written)
        return markdown(result, written)

    merge_main(NAME, __doc__, run, md, "--envs", list(ENVS), ("envs",), more={
        "--learners": (list(LEARNERS), "the learners to run (default: all; with --merge, a "
                                       "rerun env keeps its stored rows of the others)")})

if __name__ == "__main__":
    main()

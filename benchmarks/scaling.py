"""Scaling: env steps/s and PPO steps/s against the number of parallel envs and of seeds.

What is measured (one process, compile excluded, median and min–max over repeats):

- env steps/s of ``breakout-ball`` (bare, and behind its true-task bolt) for ``num_envs`` in
  {64, 256, 1024, 4096, 16384}, with the random-action rollout of
  :mod:`benchmarks.env_throughput` (``measure``; the same code, imported);
- PPO env steps/s (``rbil_jax.learners.ppo.make_train``) on ``breakout-ball`` behind a restraining
  bolt for its true task (``rbil_jax.envs.breakout.TASKS["left_to_right"]``, reward 1, shaping on,
  terminate on accept or fail) for the same ``num_envs`` (one seed), and for seeds in {1, 4, 16} at
  256 envs via ``jax.jit(jax.vmap(make_train(...)))`` over the seed keys (what ``make_train_seeds``
  does on one device), steps/s counting all seeds. PPO config: 32 steps per env per update, 4
  epochs, 8 minibatches, relu 64x64, lr 5e-3 -- the number of updates is fixed (``2`` quick, ``4``
  full), so the batch grows with ``num_envs``;
- peak resident memory (RSS) of each measurement: ``VmHWM`` of ``/proc/self/status`` after
  resetting it through ``/proc/self/clear_refs`` (Linux); where that is unavailable, the
  process's peak so far (``resource.getrusage``), marked as such; on an accelerator also the
  device's ``peak_bytes_in_use`` when it reports one.

A plot goes to ``<results>/scaling.png`` (``scaling.<backend>.png`` off the CPU).

Run from the repository root::

    python -m benchmarks.scaling            # all sizes (16384 envs included)
    python -m benchmarks.scaling --quick    # env up to 4096 envs; PPO at 256 envs, 1 and 16
                                            # seeds; 2 updates, 2 repeats
    python -m benchmarks.scaling --smoke    # 64/256 envs, 1 update (seconds; harness check)
"""

from __future__ import annotations

import os
import resource
import sys
import time
from typing import Any

import jax
import numpy as np

from benchmarks.common import (
    bench_parser,
    machine_info,
    machine_label,
    md_table,
    rates,
    repeat_timing,
    result_mode,
    result_stem,
    results_file,
    write_result,
)
from benchmarks.env_throughput import measure, obs_rollout

NAME = "scaling"
ENV = "breakout-ball"
TASK = "left_to_right"
NUM_ENVS = [64, 256, 1024, 4096, 16384]
SEEDS = [1, 4, 16]
SEED_NUM_ENVS = 256
PPO = dict(num_steps=32, update_epochs=4, num_minibatches=8, lr=5e-3, gamma=0.99,
           gae_lambda=0.95, clip_eps=0.2, ent_coef=0.01, vf_coef=0.5, max_grad_norm=0.5,
           anneal_lr=True, activation="relu", hidden_sizes=(64, 64))


def sizes(quick: bool, smoke: bool) -> dict[str, Any]:
    """The sizes of a mode: env/PPO ``num_envs`` lists, seeds, seed-run envs, rollout steps,
    PPO updates and repeats."""
    if smoke:
        return dict(env_num_envs=[64, 256], ppo_num_envs=[64], seeds=[1, 2], seed_num_envs=64,
                    env_steps=16, updates=1, repeats=1)
    if quick:
        # sized for the quick harness: each PPO size is one compile (about 6 s on 2 cores)
        return dict(env_num_envs=NUM_ENVS[:4], ppo_num_envs=[SEED_NUM_ENVS],
                    seeds=[SEEDS[0], SEEDS[-1]], seed_num_envs=SEED_NUM_ENVS, env_steps=64,
                    updates=2, repeats=2)
    return dict(env_num_envs=NUM_ENVS, ppo_num_envs=NUM_ENVS, seeds=SEEDS,
                seed_num_envs=SEED_NUM_ENVS, env_steps=128, updates=4, repeats=3)


# --------------------------------------------------------------------------------------------
# memory
# --------------------------------------------------------------------------------------------


def _reset_peak_rss() -> bool:
    """Reset this process's peak RSS (Linux ``clear_refs`` 5); False where unsupported."""
    try:
        with open("/proc/self/clear_refs", "w") as fh:
            fh.write("5")
        return True
    except OSError:
        return False


def _peak_rss_mib() -> float:
    """``VmHWM`` (peak RSS since the last reset) in MiB, else ``ru_maxrss`` (process peak)."""
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024
    except OSError:
        pass
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss  # KiB on Linux, bytes on macOS
    return rss / (2**20 if sys.platform == "darwin" else 1024)


def _device_peak_mib() -> float | None:
    try:
        stats = jax.devices()[0].memory_stats() or {}
    except Exception:  # noqa: BLE001 - CPU devices may not implement memory_stats
        return None
    peak = stats.get("peak_bytes_in_use")
    return None if peak is None else peak / 2**20


class _Memory:
    """Context: peak RSS (and device peak) over the block, in MiB."""

    def __enter__(self):
        self.reset = _reset_peak_rss()
        return self

    def __exit__(self, *exc):
        self.rss_mib = _peak_rss_mib()
        self.device_mib = _device_peak_mib()
        return False

    def as_dict(self) -> dict[str, Any]:
        d = {"peak_rss_mib": self.rss_mib,
             "rss_scope": "process peak during the measurement (VmHWM reset before it)"
             if self.reset else "process peak so far (ru_maxrss)"}
        if self.device_mib is not None:
            d["device_peak_mib"] = self.device_mib
        return d


# --------------------------------------------------------------------------------------------
# envs
# --------------------------------------------------------------------------------------------


def bolted_env():
    """``(env, params)``: ``breakout-ball`` behind the bolt of its true task."""
    from rbil_jax.bolt import BoltWrapper, RestrainingBolt
    from rbil_jax.envs.base import make
    from rbil_jax.envs.breakout import TASKS

    env, params = make(ENV)
    bolt = RestrainingBolt([(TASKS[TASK].dfa(), 1.0)], shaping=True,
                           terminate_on="accept_or_fail", gamma=PPO["gamma"])
    return BoltWrapper(env, bolt), params


def env_scaling(sz: dict[str, Any]) -> list[dict[str, Any]]:
    from rbil_jax.envs.base import make

    rows = []
    for label, (env, params) in (("bare", make(ENV)), ("bolt", bolted_env())):
        for n in sz["env_num_envs"]:
            with _Memory() as mem:
                r = measure(obs_rollout(env, params, n, sz["env_steps"]), n, sz["env_steps"],
                            max(sz["repeats"], 2))
            rows.append({"env": label, "num_envs": n, "num_steps": sz["env_steps"], **r,
                         **mem.as_dict()})
            print(f"env {label} n={n}: {r['steps_per_s_median']:.3g} steps/s", file=sys.stderr)
    return rows


# --------------------------------------------------------------------------------------------
# PPO
# --------------------------------------------------------------------------------------------


def ppo_point(env, params, num_envs: int, seeds: int, updates: int,
              repeats: int) -> dict[str, Any]:
    """Compile and time PPO training of ``seeds`` seeds (``vmap`` when > 1) of ``num_envs``
    envs for ``updates`` updates; steps/s count the env steps of all seeds."""
    from rbil_jax.learners.networks import Network
    from rbil_jax.learners.ppo import PPOConfig, make_train

    flat = dict(PPO)
    net = Network(flat.pop("hidden_sizes"), flat.pop("activation"))
    cfg = PPOConfig(num_envs=num_envs, total_timesteps=num_envs * PPO["num_steps"] * updates,
                    network=net, **flat)
    with _Memory() as mem:
        if seeds == 1:
            fn = jax.jit(make_train(cfg, env, params).train)
            arg = jax.random.PRNGKey(0)
        else:
            fn = jax.jit(jax.vmap(make_train(cfg, env, params, devices=jax.devices()[:1]).train))
            arg = jax.random.split(jax.random.PRNGKey(0), seeds)
        t0 = time.perf_counter()
        compiled = fn.lower(arg).compile()
        compile_s = time.perf_counter() - t0
        out = {}

        def call():
            out["r"] = jax.block_until_ready(compiled(arg))

        t = repeat_timing(call, repeats=repeats, warmup=0)
    steps = seeds * cfg.num_updates * cfg.batch_size
    ret = np.asarray(out["r"].metrics["episode_return"])
    return {
        "num_envs": num_envs, "seeds": seeds, "updates": cfg.num_updates,
        "env_steps": steps, "compile_s": compile_s, "timing": t, **rates(steps, t),
        "final_return_mean": float(np.mean(ret[..., -1])),
        **mem.as_dict(),
    }


def ppo_scaling(sz: dict[str, Any]) -> tuple[list[dict], list[dict]]:
    env, params = bolted_env()
    by_envs = []
    for n in sz["ppo_num_envs"]:
        by_envs.append(ppo_point(env, params, n, 1, sz["updates"], sz["repeats"]))
        print(f"ppo n={n}: {by_envs[-1]['steps_per_s_median']:.3g} steps/s", file=sys.stderr)
    by_seeds = []
    for s in sz["seeds"]:
        same = [r for r in by_envs if r["num_envs"] == sz["seed_num_envs"]]
        if s == 1 and same:
            by_seeds.append(same[0])  # the same run: one seed, no vmap
            continue
        by_seeds.append(ppo_point(env, params, sz["seed_num_envs"], s, sz["updates"],
                                  sz["repeats"]))
        print(f"ppo seeds={s}: {by_seeds[-1]['steps_per_s_median']:.3g} steps/s",
              file=sys.stderr)
    return by_envs, by_seeds


# --------------------------------------------------------------------------------------------
# the benchmark
# --------------------------------------------------------------------------------------------


def run(quick: bool, smoke: bool = False) -> dict[str, Any]:
    sz = sizes(quick, smoke)
    env_rows = env_scaling(sz)
    ppo_envs, ppo_seeds = ppo_scaling(sz)
    return {
        "quick": quick or smoke, "smoke": smoke, "sizes": sz, "env": ENV, "task": TASK,
        "ppo_config": {k: (list(v) if isinstance(v, tuple) else v) for k, v in PPO.items()},
        "env_scaling": env_rows, "ppo_num_envs": ppo_envs, "ppo_seeds": ppo_seeds,
    }


def plot(result: dict[str, Any], path: os.PathLike, label: str) -> None:
    """Three panels: steps/s vs num_envs (env bare, env + bolt, PPO), PPO steps/s vs seeds,
    peak RSS vs num_envs; error bars are min–max over repeats."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 3, figsize=(15, 4.5))

    def series(a, rows, x, name, marker):
        xs = np.array([r[x] for r in rows])
        med = np.array([r["steps_per_s_median"] for r in rows])
        err = np.array([[m - r["steps_per_s_min"], r["steps_per_s_max"] - m]
                        for m, r in zip(med, rows, strict=True)]).T
        a.errorbar(xs, med, yerr=err, marker=marker, capsize=3, label=name)

    for env_label, marker in (("bare", "o"), ("bolt", "s")):
        rows = [r for r in result["env_scaling"] if r["env"] == env_label]
        series(ax[0], rows, "num_envs", f"env rollout ({env_label})", marker)
    series(ax[0], result["ppo_num_envs"], "num_envs", "PPO (bolt), 1 seed", "^")
    ax[0].set(xscale="log", yscale="log", xlabel="num_envs", ylabel="env steps/s",
              title=f"{result['env']}: throughput vs num_envs")
    ax[0].legend()
    series(ax[1], result["ppo_seeds"], "seeds", "PPO (bolt), vmap over seeds", "^")
    ax[1].set(xscale="log", yscale="log", xlabel="seeds",
              ylabel="env steps/s (all seeds)",
              title=f"PPO vs seeds ({result['sizes']['seed_num_envs']} envs each)")
    ax[1].set_xticks(result["sizes"]["seeds"], [str(s) for s in result["sizes"]["seeds"]])
    ax[1].legend()
    for env_label, marker in (("bare", "o"), ("bolt", "s")):
        rows = [r for r in result["env_scaling"] if r["env"] == env_label]
        ax[2].plot([r["num_envs"] for r in rows], [r["peak_rss_mib"] for r in rows],
                   marker=marker, label=f"env rollout ({env_label})")
    ax[2].plot([r["num_envs"] for r in result["ppo_num_envs"]],
               [r["peak_rss_mib"] for r in result["ppo_num_envs"]], marker="^",
               label="PPO (bolt), 1 seed")
    ax[2].set(xscale="log", xlabel="num_envs", ylabel="peak RSS (MiB)", title="peak memory")
    ax[2].legend()
    ticks = sorted({r["num_envs"] for r in result["env_scaling"] + result["ppo_num_envs"]})
    for a in (ax[0], ax[2]):
        a.set_xticks(ticks, [str(t) for t in ticks])
        a.minorticks_off()
    for a in ax:
        a.grid(True, which="both", alpha=0.3)
    fig.suptitle(label, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def _rng(r: dict[str, Any]) -> str:
    return f"{r['steps_per_s_min']:.3g}–{r['steps_per_s_max']:.3g}"


def markdown(result: dict[str, Any], png_name: str) -> str:
    sz = result["sizes"]
    env_rows = [[r["env"], r["num_envs"], r["steps_per_s_median"], _rng(r),
                 f"{r['peak_rss_mib']:.0f}"] for r in result["env_scaling"]]

    def ppo_rows(rows):
        return [[r["num_envs"], r["seeds"], r["env_steps"], r["compile_s"],
                 r["steps_per_s_median"], _rng(r), f"{r['peak_rss_mib']:.0f}"
                 + (f" (device {r['device_peak_mib']:.0f})" if "device_peak_mib" in r else "")]
                for r in rows]

    ppo_header = ["num_envs", "seeds", "env steps", "compile s", "steps/s (median)",
                  "min–max", "peak RSS MiB"]
    base = result["ppo_num_envs"][0]
    mode = result_mode(result)
    scope = {r["rss_scope"] for r in result["env_scaling"] + result["ppo_num_envs"]}
    return "\n".join([
        f"## Scaling with num_envs and seeds ({mode})",
        "",
        f"Env: `{result['env']}`; PPO trains on it behind the bolt of its true task "
        f"(`{result['task']}`, reward 1, shaping on). Env rollouts: "
        f"`benchmarks.env_throughput.measure` (random actions), {sz['env_steps']} steps per "
        f"env. PPO: {result['ppo_config']['num_steps']} steps per env per update, "
        f"{base['updates']} update(s), 4 epochs, 8 minibatches, relu 64x64; seeds by "
        "`jax.vmap` over `make_train` (steps/s count all seeds). Compile excluded; median and "
        f"min–max over {sz['repeats']} repeat(s) (env rollouts: at least 2). Peak RSS: "
        f"{'; '.join(sorted(scope))}; it includes the JAX runtime and what earlier "
        "measurements left allocated.",
        "",
        "Env steps/s:",
        "",
        md_table(["env", "num_envs", "steps/s (median)", "min–max", "peak RSS MiB"], env_rows),
        "",
        "PPO steps/s vs num_envs (1 seed):",
        "",
        md_table(ppo_header, ppo_rows(result["ppo_num_envs"])),
        "",
        f"PPO steps/s vs seeds ({sz['seed_num_envs']} envs per seed):",
        "",
        md_table(ppo_header, ppo_rows(result["ppo_seeds"])),
        "",
        f"![scaling](results/{png_name})",
    ])


def main() -> None:
    a = bench_parser(__doc__, NAME, quick_help="up to 4096 envs, 2 updates",
                     smoke_help="tiny sizes (harness check)").parse_args()
    result = run(a.quick, smoke=a.smoke)
    info = machine_info()
    png = results_file(f"{result_stem(NAME, info)}.png", a.smoke)
    plot(result, png, f"{machine_label(info)}; {info['date']}")
    result["plot"] = png.name
    md = markdown(result, png.name)
    path = write_result(NAME, result, md, smoke=a.smoke)
    print(md)
    print(f"wrote {path} and {png}")


if __name__ == "__main__":
    main()

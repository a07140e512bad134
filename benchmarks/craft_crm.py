"""Counterfactual Q-learning on Toro Icarte's craft maps, against his published CRM, HRM and
cross-product Q-learning.

His setting (RodrigoToroIcarte/reward_machines, ``scripts/run_craft.sh``): maps M1 ... M10, 6
seeds each, 2M env steps, gamma 0.9, tabular Q-learning with his grid defaults (lr 0.5,
epsilon 0.1, q_init 2, random ties), multi-task episodes (his ten craft reward machines, one
per episode). Ours: ``rbil_jax.learners.q_crm`` with the ``"craft"`` preset (his setting with
lr 1, chosen on map M0, which this benchmark leaves out; the full run also runs his lr 0.5,
:data:`HIS_LR`) on
``make("craft", map=M, n_tasks=10)`` (his maps converted, ``rbil_jax/envs/craft_maps``) behind a
bolt on :func:`rbil_jax.envs.craft.multitask_dfa` of the ten tasks (goal reward 1, no shaping,
terminate on acceptance); 16 envs in one vmap, the 6 seeds of a map in one vmap.

The figure is his: per run, every training episode's reward per step ``r / l`` divided by the
optimal reward per step of its map and task (an optimal policy by value iteration, acting with
epsilon 0.1 as the learner does: :func:`rbil_jax.envs.craft.reward_per_step`, exact; his
figures come from 10^6 simulated episodes), averaged over the last 1000 episodes, read every
10,000 env steps; then the 25th, 50th and 75th percentiles over the 60 runs (his
``export_results.py``: the first column of his ``results/summary/craft-*.txt`` is thousands of
steps). With several envs an episode counts at the env step it ended (all envs' steps
counted).

With his repository (``--reward-machines PATH`` to a checkout, else
``$RBIL_REWARD_MACHINES_PATH``; neither: "not measured") the result also copies his summaries
(``craft-crm``, ``craft-hrm``, ``craft-ql``) and optimal rewards, checks our maps and tasks
against his files, and times his tabular CRM here (his ``qlearning.learn`` with
``use_crm=True`` on Craft-M1, unmodified, with stand-ins for ``gym`` and ``baselines.logger``),
taking turns with a timed run of ours.

    python -m benchmarks.craft_crm            # 10 maps x 6 seeds x 2M steps
    python -m benchmarks.craft_crm --quick    # 2 maps x 2 seeds x 1M steps
    python -m benchmarks.craft_crm --smoke    # 1 map, 1 seed, a few updates
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.common import (
    CRAFT_MEDIAN_TARGET,
    REWARD_MACHINES,
    machine_info,
    md_table,
    result_stem,
    results_dir,
    write_result,
)

NAME = "craft_crm"
ENV_VAR = REWARD_MACHINES.env_var
TICK, WINDOW = 10_000, 1000  # his steps_tic and num_episodes_avg
HIS_AGENTS = {"crm": "CRM", "hrm": "HRM", "ql": "Q-learning (cross-product)"}
LEVELS = (0.3, 0.9, 0.99)
OURS = "ours: q_crm"
HIS_LR = ("ours: q_crm at his lr 0.5", {"lr": 0.5})  # the full run's like-for-like row
INFO_KEYS = ("returned_episode", "returned_episode_success", "returned_episode_length", "task")
SIZES = {  # maps, seeds, env steps, updates per chunk
    "smoke": (("M1",), 1, 16 * 64 * 10, 5),
    "quick": (("M1", "M2"), 2, 1_000_000, 100),
    "full": (tuple(f"M{i}" for i in range(1, 11)), 6, 2_000_000, 100),
}


# --------------------------------------------------------------------------------------------
# our runs
# --------------------------------------------------------------------------------------------


def craft_setup(grid_map: str, steps: int, overrides: dict[str, Any] | None = None
                ) -> tuple[Any, Any, Any, np.ndarray]:
    """``(bolted env, env params, q_crm config, optimal reward per step float64[10])`` of a
    map: the multi-task craft env behind the multi-task bolt, his normalisation; ``overrides``
    replace fields of the preset's config."""
    from rbil_jax.bolt import BoltWrapper, RestrainingBolt
    from rbil_jax.envs.base import make
    from rbil_jax.envs.craft import (
        CraftEnv,
        multitask_dfa,
        optimal_policy,
        reward_per_step,
        task_dfas,
    )
    from rbil_jax.learners.presets import learner_preset

    config = learner_preset("q_crm", "craft").replace(total_timesteps=steps,
                                                      **(overrides or {}))
    env, params = make("craft", map=grid_map, n_tasks=10)
    dfas = task_dfas(env.items)
    single = CraftEnv(map=grid_map)
    optimal = np.array([reward_per_step(single, d, optimal_policy(single, d, config.gamma), 0.1,
                                        params.max_steps_in_episode) for d in dfas])
    bolt = RestrainingBolt([(multitask_dfa(dfas, env.items), 1.0)], shaping="none",
                           terminate_on="accept", gamma=config.gamma)
    return BoltWrapper(env, bolt), params, config, optimal


def episodes_of(m: dict[str, np.ndarray], first_update: int, config: Any, optimal: np.ndarray
                ) -> np.ndarray:
    """``float64[E, 2]``: ``(env step at the episode's end, normalised reward per step)`` of
    the episodes ended in a chunk of one seed's updates (step metrics ``[U, T, N]``), in the
    order they ended."""
    u, t, n = np.nonzero(m["step_returned_episode"])
    end = ((first_update + u) * config.num_steps + t + 1) * config.num_envs
    order = np.lexsort((n, end))
    u, t, n, end = u[order], t[order], n[order], end[order]
    success = m["step_returned_episode_success"][u, t, n].astype(np.float64)
    length = m["step_returned_episode_length"][u, t, n].astype(np.float64)
    return np.stack([end, success / length / optimal[m["step_task"][u, t, n]]], 1)


def rolling(episodes: np.ndarray, total_steps: int) -> np.ndarray:
    """His curve of one run: at every :data:`TICK` env steps up to ``total_steps``, the mean
    normalised reward per step of the last :data:`WINDOW` episodes ended by then (0 before
    any ended)."""
    ticks = np.arange(TICK, total_steps + 1, TICK)
    n = np.searchsorted(episodes[:, 0], ticks, side="right")
    cs = np.concatenate([[0.0], np.cumsum(episodes[:, 1])])
    lo = np.maximum(n - WINDOW, 0)
    return np.where(n > 0, (cs[n] - cs[lo]) / np.maximum(n - lo, 1), 0.0)


def run_map(grid_map: str, seeds: int, steps: int, chunk: int,
            overrides: dict[str, Any] | None = None) -> dict[str, Any]:
    """Train ``seeds`` seeds on one map (one vmap), chunk by chunk; their curves, wall time."""
    import jax

    from rbil_jax.learners.q_crm import make_train

    benv, params, config, optimal = craft_setup(grid_map, steps, overrides)
    trainer = make_train(config, benv, params, info_keys=INFO_KEYS)
    run = jax.jit(jax.vmap(lambda r: jax.lax.scan(lambda r, _: trainer.update(r), r, None,
                                                  length=chunk)))
    keys = jax.random.split(jax.random.PRNGKey(0), seeds)
    t0 = time.perf_counter()
    runner = jax.jit(jax.vmap(trainer.init))(keys)
    records: list[list[np.ndarray]] = [[] for _ in range(seeds)]
    done = 0
    while done < config.num_updates:
        runner, m = run(runner)
        m = jax.device_get(m)
        for s in range(seeds):
            records[s].append(episodes_of({k: v[s] for k, v in m.items()}, done, config,
                                          optimal))
        done += chunk
    wall = time.perf_counter() - t0
    steps_done = done * config.batch_size
    curves = [rolling(np.concatenate(r), min(steps_done, steps)) for r in records]
    print(f"  {grid_map}: {seeds} seeds x {steps_done:,} steps in {wall:.0f} s; final "
          f"{[round(float(c[-1]), 3) for c in curves]}", flush=True)
    return {"map": grid_map, "optimal_reward_per_step": optimal.tolist(), "curves":
            [c.tolist() for c in curves], "wall_s": wall, "env_steps": seeds * steps_done,
            "episodes": [int(sum(len(x) for x in r)) for r in records]}


def percentiles(curves: list[list[float]]) -> list[list[float]]:
    """``[[steps, p25, p50, p75], ...]`` over runs, per tick (his summary rows)."""
    c = np.asarray(curves)
    p = np.percentile(c, [25, 50, 75], axis=0)
    return [[float((i + 1) * TICK), *map(float, p[:, i])] for i in range(c.shape[1])]


def first_reaching(rows: list[list[float]], level: float) -> float | None:
    """The first ``steps`` whose median reaches ``level`` (``None``: never)."""
    return next((r[0] for r in rows if r[2] >= level), None)


def time_ours(steps: int, rounds_cache: dict) -> float:
    """Our steps/s on Craft-M1, one seed, the preset's 16 envs, compile excluded."""
    import jax

    from rbil_jax.learners.q_crm import make_train

    if "fn" not in rounds_cache:
        benv, params, config, _ = craft_setup("M1", steps)
        trainer = make_train(config, benv, params)
        n = config.num_updates
        fn = jax.jit(lambda k: jax.lax.scan(lambda r, _: trainer.update(r), trainer.init(k),
                                            None, length=n)[0].q_table)
        jax.block_until_ready(fn(jax.random.PRNGKey(1)))
        rounds_cache.update(fn=fn, steps=n * config.batch_size)
    t0 = time.perf_counter()
    jax.block_until_ready(rounds_cache["fn"](jax.random.PRNGKey(2)))
    return rounds_cache["steps"] / (time.perf_counter() - t0)


# --------------------------------------------------------------------------------------------
# his repository: summaries, optimal rewards, maps and tasks, timing
# --------------------------------------------------------------------------------------------


def his_commit(path: Path) -> str | None:
    proc = subprocess.run(["git", "-C", str(path), "rev-parse", "HEAD"], capture_output=True,
                          text=True)
    return proc.stdout.strip() or None if proc.returncode == 0 else None


def his_summaries(path: Path) -> dict[str, list[list[float]]]:
    """His ``results/summary/craft-<agent>.txt`` rows as ``[steps, p25, p50, p75]``."""
    out = {}
    for agent in HIS_AGENTS:
        rows = []
        for line in (path / "results" / "summary" / f"craft-{agent}.txt").read_text().split("\n"):
            if line.strip():
                k, *p = (float(x) for x in line.split())
                rows.append([k * 1000.0, *p])
        out[agent] = rows
    return out


def his_optimal(path: Path) -> dict[str, list[float]]:
    """The multi-task craft optimal rewards per step hard-coded in his ``export_results.py``."""
    text = (path / "reward_machines" / "export_results.py").read_text()
    block = text.split("def export_avg_results_grid_single")[0].split("'craft' in env")[1]
    return {m.group(1): [float(x) for x in m.group(2).split(",")]
            for m in re.finditer(r"(M\d+)=\[([^\]]*)\]", block)}


def check_against_his(path: Path) -> dict[str, Any]:
    """Our converted maps equal his converted; our ten task DFAs equivalent to his reward
    machines on the symbols the craft world emits (one item, or none, per step)."""
    from rbil_jax.automata.dfa import DFA, equivalent
    from rbil_jax.envs.craft import (
        HIS_LETTERS,
        MAP_DIR,
        TASK_ORDER,
        CraftEnv,
        convert_map,
        task_dfas,
    )
    from rbil_jax.envs.minecraft import CHAR_TO_ITEM

    grids = path / "reward_machines" / "envs" / "grids"
    maps_equal = all(
        convert_map((grids / "maps" / f"map_{i}.txt").read_text())
        == (MAP_DIR / f"M{i}.txt").read_text() for i in range(11))
    items = CraftEnv(map="M1").items
    letter = {CHAR_TO_ITEM[ours]: his for his, ours in HIS_LETTERS.items()}
    symbols = [0] + [1 << j for j in range(len(items))]
    tasks = {}
    for i, (name, ours) in enumerate(zip(TASK_ORDER, task_dfas(items), strict=True)):
        rm = rm_dfa((grids / "reward_machines" / "craft" / f"t{i + 1}.txt").read_text(), items,
                    letter)
        tasks[f"t{i + 1} {name}"] = bool(equivalent(DFA.create(*rm, items), ours,
                                                    symbols=symbols)[0])
    return {"maps_equal": maps_equal, "tasks_equivalent": tasks}


def rm_dfa(text: str, items: tuple[str, ...], letter: dict[str, str]):
    """``(transitions, accepting, initial)`` of his reward-machine file (data: initial state,
    terminal states, ``(u1, u2, 'dnf', reward)`` edges) over ``items``, one item per symbol;
    a symbol no edge reads goes to a dead state (his ``terminal_u`` with reward 0)."""
    lines = [ln.split("#")[0].strip() for ln in text.split("\n")]
    lines = [ln for ln in lines if ln]
    u0, terminal = int(lines[0]), {int(x) for x in re.findall(r"\d+", lines[1])}
    edges = []
    for ln in lines[2:]:
        m = re.match(r"\((\d+),(\d+),'([^']*)'", ln.replace(" ", ""))
        edges.append((int(m.group(1)), int(m.group(2)), m.group(3)))
    states = sorted({u for e in edges for u in e[:2]} | terminal)
    idx, dead = {u: i for i, u in enumerate(states)}, len(states)
    trans = np.full((dead + 1, 1 << len(items)), dead)
    for sym in range(1 << len(items)):
        props = {letter[items[j]] for j in range(len(items)) if sym >> j & 1}
        for u in states:
            if u in terminal:
                trans[idx[u], sym] = idx[u]
                continue
            for u1, u2, dnf in edges:
                lits = dnf.split("&")
                if u1 == u and all((lit[1:] not in props) if lit.startswith("!")
                                   else lit in props for lit in lits):
                    trans[idx[u], sym] = idx[u2]
                    break
    return trans, [u in terminal for u in states] + [False], idx[u0]


HARNESS = r'''
import json, random, sys, time, types
import gymnasium
gym = types.ModuleType("gym")
class Env:
    pass
class Wrapper:
    def __init__(self, env):
        self.env = env
    def __getattr__(self, name):
        if name == "env":
            raise AttributeError(name)
        return getattr(self.env, name)
    def step(self, a):
        return self.env.step(a)
    def reset(self):
        return self.env.reset()
gym.Env, gym.Wrapper, gym.spaces = Env, Wrapper, gymnasium.spaces
reg = types.ModuleType("gym.envs.registration")
reg.register = lambda **kw: None
logger = types.ModuleType("baselines.logger")
logger.record_tabular = lambda *a: None
logger.dump_tabular = lambda: None
baselines = types.ModuleType("baselines")
baselines.logger = logger
sys.modules.update({"gym": gym, "gym.spaces": gymnasium.spaces, "gym.envs":
                    types.ModuleType("gym.envs"), "gym.envs.registration": reg,
                    "baselines": baselines, "baselines.logger": logger})
class TimeLimit(Wrapper):  # gym.make's max_episode_steps=1000
    def __init__(self, env, limit):
        super().__init__(env)
        self.limit, self.t = limit, 0
    def reset(self):
        self.t = 0
        return self.env.reset()
    def step(self, a):
        obs, r, done, info = self.env.step(a)
        self.t += 1
        return obs, r, done or self.t >= self.limit, info
sys.path.insert(0, ".")
from envs.grids.grid_environment import CraftRMEnvM1
from reward_machines.rm_environment import RewardMachineWrapper
from rl_agents.qlearning.qlearning import learn
steps = int(sys.argv[1])
random.seed(0)
env = RewardMachineWrapper(TimeLimit(CraftRMEnvM1(), 1000), True, False, 0.9, 0.9)
t0 = time.perf_counter()
learn(env, total_timesteps=steps, gamma=0.9, lr=0.5, epsilon=0.1, q_init=2.0, use_crm=True,
      print_freq=10**9)
print(json.dumps({"steps": steps, "seconds": time.perf_counter() - t0}))
'''


def time_his(path: Path, steps: int) -> float:
    """His tabular CRM's steps/s here (a subprocess in his ``reward_machines/`` folder).

    Raises:
      RuntimeError: his code failed (the stderr's tail).
    """
    proc = subprocess.run([sys.executable, "-c", HARNESS, str(steps)],
                          cwd=path / "reward_machines", capture_output=True, text=True,
                          timeout=3600)
    if proc.returncode:
        raise RuntimeError(proc.stderr[-2000:])
    out = json.loads(proc.stdout.strip().split("\n")[-1])
    return out["steps"] / out["seconds"]


def his_part(path: Path | None, mode: str) -> dict[str, Any]:
    """Everything read from or measured with his repository (``None``: not measured)."""
    if path is None:
        return {"status": "not measured (no --reward-machines and no $" + ENV_VAR + ")"}
    out: dict[str, Any] = {
        "status": "measured", "repository": "RodrigoToroIcarte/reward_machines",
        "commit": his_commit(path), "summaries": his_summaries(path),
        "summary_files": {a: f"results/summary/craft-{a}.txt" for a in HIS_AGENTS},
        "optimal_reward_per_step": his_optimal(path),
        "optimal_source": "reward_machines/export_results.py (export_avg_results_grid)",
        **check_against_his(path)}
    if mode != "smoke":
        steps = 20_000 if mode == "full" else 10_000
        cache: dict = {}
        rounds = []
        for _ in range(3 if mode == "full" else 1):  # taking turns, his run first
            rounds.append({"his_steps_per_s": time_his(path, steps),
                           "ours_steps_per_s": time_ours(16 * 64 * 200, cache)})
        out["timing"] = {"his_steps": steps, "ours_steps": cache["steps"], "rounds": rounds}
    return out


# --------------------------------------------------------------------------------------------
# the benchmark
# --------------------------------------------------------------------------------------------


def run(quick: bool, smoke: bool = False, reward_machines: str | None = None) -> dict:
    mode = "smoke" if smoke else ("quick" if quick else "full")
    maps, seeds, steps, chunk = SIZES[mode]
    raw = reward_machines or os.environ.get(ENV_VAR)
    path = Path(raw).expanduser() if raw else None
    if path is not None and not path.exists():
        print(f"{path} does not exist: his repository not measured", file=sys.stderr)
        path = None
    t0 = time.perf_counter()
    per_map = [run_map(m, seeds, steps, chunk) for m in maps]
    wall = time.perf_counter() - t0
    curves = [c for r in per_map for c in r["curves"]]
    rows = percentiles(curves)
    variants = {}
    if mode == "full":
        label, over = HIS_LR
        v_maps = [run_map(m, seeds, steps, chunk, over) for m in maps]
        v_rows = percentiles([c for r in v_maps for c in r["curves"]])
        variants[label] = {"overrides": over, "ours": v_rows, "per_map": v_maps,
                           "first_reaching": {str(x): first_reaching(v_rows, x)
                                              for x in LEVELS}}
    his = his_part(path, mode)
    result = {
        "quick": quick, "smoke": smoke, "maps": list(maps), "seeds": seeds,
        "env_steps_per_run": steps, "config": _config(steps),
        "ours": rows, "per_map": per_map, "wall_s": wall,
        "steps_per_s": sum(r["env_steps"] for r in per_map) / wall,
        "first_reaching": {str(x): first_reaching(rows, x) for x in LEVELS},
        "his": his, "variants": variants,
    }
    if "summaries" in his:
        result["his_first_reaching"] = {a: {str(x): first_reaching(r, x) for x in LEVELS}
                                        for a, r in his["summaries"].items()}
    return result


def _at(rows: list[list[float]], steps: float) -> str:
    r = next((r for r in rows if abs(r[0] - steps) < 1), None)
    return "—" if r is None else f"{r[2]:.3f} ({r[1]:.3f}–{r[3]:.3f})"


def markdown(result: dict, png: str | None = None) -> str:
    ours, his = result["ours"], result["his"]
    summaries = his.get("summaries", {})
    marks = [s for s in (100e3, 200e3, 300e3, 400e3, 500e3, 600e3, 700e3, 800e3, 900e3, 940e3,
                         1e6, 1.2e6, 1.5e6, 1.99e6) if s <= ours[-1][0]] if ours else []
    variants = result.get("variants", {})
    header = (["env steps", f"{OURS} (lr {result['config']['lr']:g})"] + list(variants)
              + [f"his {HIS_AGENTS[a]}" for a in summaries])
    rows = [[f"{int(s):,}", _at(ours, s)] + [_at(v["ours"], s) for v in variants.values()]
            + [_at(summaries[a], s) for a in summaries] for s in marks]
    reach = [[OURS] + [_fmt_steps(result["first_reaching"][str(x)]) for x in LEVELS]]
    reach += [[label] + [_fmt_steps(v["first_reaching"][str(x)]) for x in LEVELS]
              for label, v in variants.items()]
    for a, fr in result.get("his_first_reaching", {}).items():
        reach.append([f"his {HIS_AGENTS[a]}"] + [_fmt_steps(fr[str(x)]) for x in LEVELS])
    out = [
        "## Craft maps: counterfactual Q-learning vs Toro Icarte's CRM", "",
        f"Median (25th–75th percentile) normalised reward per step over "
        f"{len(result['maps'])} maps x {result['seeds']} seeds = "
        f"{len(result['maps']) * result['seeds']} runs of {result['env_steps_per_run']:,} env "
        "steps (his estimator: the last 1000 episodes at each 10k steps, each episode's reward "
        "per step over the optimal one of its map and task). His columns are copied from "
        f"`{his.get('repository', 'RodrigoToroIcarte/reward_machines')}` "
        f"`results/summary/craft-*.txt`" + (f" at commit `{his['commit']}`" if his.get("commit")
                                            else "") + ".", "",
        md_table(header, rows), "",
        "First env steps at which the median reaches a level:", "",
        md_table(["learner"] + [f"median >= {x}" for x in LEVELS], reach), "",
        f"Ours: {result['steps_per_s']:,.0f} env steps/s over all runs ({result['wall_s']:.0f} s "
        f"wall for {sum(r['env_steps'] for r in result['per_map']):,} steps, compile included; "
        f"16 envs per run, a map's seeds in one vmap).",
    ]
    if "timing" in his:
        t = his["timing"]
        ratios = [r["ours_steps_per_s"] / r["his_steps_per_s"] for r in t["rounds"]]
        his_sps = float(np.median([r["his_steps_per_s"] for r in t["rounds"]]))
        out += ["", f"His tabular CRM run here (Craft-M1, his `qlearning.learn`, "
                f"{t['his_steps']:,} steps per round) against ours (one seed, "
                f"{t['ours_steps']:,} steps), taking turns: his "
                + ", ".join(f"{r['his_steps_per_s']:,.0f}" for r in t["rounds"])
                + " steps/s; ours " + ", ".join(f"{r['ours_steps_per_s']:,.0f}"
                                                for r in t["rounds"])
                + f" steps/s: {np.median(ratios):.0f}x (one run each); our whole benchmark "
                f"{result['steps_per_s'] / his_sps:,.0f}x his steps/s."]
    if his.get("status") == "measured":
        opt = his["optimal_reward_per_step"]
        dev = [abs(o / opt[r["map"]][i] - 1) for r in result["per_map"]
               for i, o in enumerate(r["optimal_reward_per_step"]) if r["map"] in opt]
        out += ["", f"Normalisation: our exact optimal rewards per step differ from his "
                f"Monte-Carlo ones by at most {100 * max(dev):.2f}% (median "
                f"{100 * float(np.median(dev)):.3f}%). Our maps equal his: "
                f"{his['maps_equal']}; our tasks equivalent to his reward machines: "
                f"{sum(his['tasks_equivalent'].values())}/10."]
    else:
        out += ["", f"His repository: {his['status']}."]
    if png:
        out += ["", f"![craft curves](results/{png})"]
    return "\n".join(out)


def _config(steps: int) -> dict[str, Any]:
    import dataclasses

    from rbil_jax.learners.presets import learner_preset

    return dataclasses.asdict(learner_preset("q_crm", "craft").replace(total_timesteps=steps))


def _fmt_steps(s: float | None) -> str:
    return "not reached" if s is None else f"{int(s):,}"


def plot(result: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 4.5))
    series = [(OURS, result["ours"], "C0")]
    series += [(label, v["ours"], "C4") for label, v in result.get("variants", {}).items()]
    series += [(f"his {HIS_AGENTS[a]}", r, c) for (a, r), c in
               zip(result["his"].get("summaries", {}).items(), ("C1", "C2", "C3"), strict=False)]
    for label, rows, color in series:
        r = np.asarray(rows)
        ax.plot(r[:, 0], r[:, 2], color=color, label=label)
        ax.fill_between(r[:, 0], r[:, 1], r[:, 3], color=color, alpha=0.2)
    ax.axhline(CRAFT_MEDIAN_TARGET, color="gray", ls=":", lw=1)
    ax.set_xlabel("env steps")
    ax.set_ylabel("normalised reward per step (median, 25-75%)")
    ax.set_title(f"craft maps, {len(result['maps'])} maps x {result['seeds']} seeds")
    ax.legend(loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--quick", action="store_true")
    p.add_argument("--smoke", action="store_true")
    p.add_argument("--reward-machines", default=None,
                   help=f"a checkout of RodrigoToroIcarte/reward_machines (else ${ENV_VAR})")
    a = p.parse_args()
    result = run(a.quick, a.smoke, a.reward_machines)
    png = results_dir(a.smoke) / f"{result_stem(NAME, machine_info())}.png"
    png.parent.mkdir(parents=True, exist_ok=True)
    plot(result, png)
    result["plot"] = png.name
    write_result(NAME, result, markdown(result, png.name), smoke=a.smoke)
    print(markdown(result, png.name))


if __name__ == "__main__":
    main()

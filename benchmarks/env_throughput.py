"""Environment throughput: random-action rollouts of every registered env and of gymnax's
Breakout-MinAtar, with the same rollout code (``rbil_jax.envs.base.rollout``).

Each env runs ``num_envs`` auto-resetting episodes for ``num_steps`` steps in one jitted
``lax.scan`` + ``vmap``; compile time is excluded (one warm-up call), the figure is env steps per
second (``num_envs * num_steps / seconds``), median and min-max over repeats. The random policy
reads the observation (a sum folded into the action, always zero) so the compiler cannot drop
the observation's construction, as a real policy network would need it; only the rewards and
the done flags are stacked, so the figure measures the env and not memory traffic.

Goals: ``breakout-ball`` >= 2x gymnax ``Breakout-MinAtar`` steps/s; the restraining bolt costs
<= 1.10x the bare env in a raw rollout. The goal pair is also timed taking turns (one rollout of
each per round, the order alternating; 21 rounds, quick 7): its figure is the median per-round
ratio, as the bolt's below.

Bolt overhead: ``breakout-ball`` bare and behind the pipeline's bolt on its true task
(``left_to_right``: goal reward 30, progress shaping, termination on acceptance), random actions
(``rollout`` with ``random_policy``), 4096 envs x 128 steps, in one process: the runs take turns
(one call each per round, the order alternating between rounds), compile excluded. The figure
is the median of the per-round ratios (bolted / bare of the same round), the paired estimate: a
round's two runs share the machine's state, while the machine's speed drifts between rounds
(bare medians from 65 to 230 ms across runs of one day on the same VM), which can put the two
medians of a run in different modes. The ratio of the medians is reported beside it. Two
readings of a raw
rollout, both measured: ``obs_read`` returns the sum of the last observation, so that XLA builds
every step's observation (a policy reads it); ``obs_dropped`` returns only rewards and done
flags, so XLA drops the observations altogether (the bolt's observation one-hot as well as the
env's). A third run, ``fluents_only`` (``obs_dropped`` reading), computes the env's fluents and
their symbol and adds the symbol to the reward, without any DFA: the part of the bolt's cost that
is the env's sensors.

Run from the repository root::

    python -m benchmarks.env_throughput            # 4096 envs x 256 steps, 5 repeats
    python -m benchmarks.env_throughput --quick    # 512 envs x 64 steps, 3 repeats
    python -m benchmarks.env_throughput --smoke    # goal pairs, 32 envs x 16 steps (seconds)

(bolt overhead: 4096 x 128, 21 rounds; ``--quick`` 1024 x 64, 7 rounds; ``--smoke`` 32 x 16,
2 rounds; ``--rounds N`` overrides.)

gymnax is a dev dependency (``pip install -e ".[dev]"``); without it the MinAtar row is
skipped and the goal reported as not measured.
"""

from __future__ import annotations

import argparse
import gc
import statistics
import time
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp

from benchmarks.common import (
    BOLT_ENV_OVERHEAD_MAX,
    ENV_GOAL_OURS,
    ENV_GOAL_REF,
    ENV_VS_GYMNAX_RATIO,
    machine_info,
    md_table,
    repeat_timing,
    write_result,
)
from rbil_jax.bolt import BoltWrapper, RestrainingBolt, fluent_bits
from rbil_jax.envs.base import make, random_policy, registered_envs, rollout
from rbil_jax.envs.breakout import DEFAULT_TASK, TASKS

NAME = "env_throughput"
# the pipeline's bolt (rbil_jax.pipeline.ImitationConfig defaults) on the env's true task
BOLT_CONFIG = {"task": DEFAULT_TASK, "goal_reward": 30.0, "shaping": "progress",
               "terminate_on": "accept", "fail_reward": 0.0}
BOLT_SIZES = {"smoke": (32, 16, 2), "quick": (1024, 64, 7), "full": (4096, 128, 21)}


def obs_reading_random_policy(n_actions: int):
    """Uniform random actions that depend (trivially) on the observation."""

    def policy_fn(key: jax.Array, obs: jax.Array) -> jax.Array:
        a = jax.random.randint(key, (), 0, n_actions, dtype=jnp.int32)
        touch = (jnp.sum(obs) > 1e30).astype(jnp.int32)  # never true, but not foldable
        return (a + touch) % n_actions

    return policy_fn


def obs_rollout(env: Any, params: Any, num_envs: int, num_steps: int
                ) -> Callable[[jax.Array], Any]:
    """Jitted ``key -> (reward sum, episodes ended)``: the throughput rollout, the random
    policy reading the observation (:func:`obs_reading_random_policy`)."""
    policy = obs_reading_random_policy(env.action_space(params).n)

    @jax.jit
    def run(key):
        (_, _), tr = rollout(env, params, policy, key, num_envs, num_steps,
                             keep=("reward", "terminated", "truncated"))
        return tr["reward"].sum(), (tr["terminated"] | tr["truncated"]).sum()

    return run


def measure_goal_pair(ours: Callable[[jax.Array], Any], ref: Callable[[jax.Array], Any],
                      rounds: int) -> dict:
    """The goal pair's speed ratio, the two rollouts (:func:`obs_rollout`) taking turns
    (:func:`take_turns`): ``ratio`` is the median per-round ratio ``ref seconds / ours
    seconds``, beside the ratio of the medians and every round's ratio."""
    times = take_turns({"ours": ours, "ref": ref}, rounds)
    per = [r / o for o, r in zip(times["ours"], times["ref"], strict=True)]
    return {"rounds": rounds, "round_ratios": per, "ratio": statistics.median(per),
            "ratio_of_medians": statistics.median(times["ref"]) / statistics.median(
                times["ours"])}


def measure(run: Callable[[jax.Array], Any], num_envs: int, num_steps: int,
            repeats: int) -> dict:
    """Steps/s of ``run``, an :func:`obs_rollout` of ``num_envs`` x ``num_steps``."""
    keys = iter(jax.random.split(jax.random.key(0), repeats + 2))
    t = repeat_timing(lambda: jax.block_until_ready(run(next(keys))), repeats=repeats, warmup=1)
    _, episodes = run(jax.random.key(1))
    n = num_envs * num_steps
    return {
        "steps_per_s_median": n / t["median"],
        "steps_per_s_min": n / t["max"],
        "steps_per_s_max": n / t["min"],
        "seconds_median": t["median"],
        "episodes_ended": int(episodes),
        "repeats": repeats,
    }


def measure_step_env(env: Any, params: Any, num_envs: int, num_steps: int, repeats: int) -> float:
    """Steps/s of the bare transition (``step_env``: no auto-reset, no policy, action 0)."""

    @jax.jit
    def run(key):
        _, s = jax.vmap(env.reset, in_axes=(0, None))(jax.random.split(key, num_envs), params)
        step = jax.vmap(env.step_env, in_axes=(None, 0, None, None))
        a = jnp.zeros((), jnp.int32)

        def body(s, k):
            obs, s, r, *_ = step(k, s, a, params)
            return s, r + jnp.sum(obs)

        return jax.lax.scan(body, s, jax.random.split(key, num_steps))[1].sum()

    keys = iter(jax.random.split(jax.random.key(0), repeats + 2))
    t = repeat_timing(lambda: jax.block_until_ready(run(next(keys))), repeats=repeats, warmup=1)
    return num_envs * num_steps / t["median"]


# --------------------------------------------------------------------------------------------
# the bolt's overhead in a raw rollout
# --------------------------------------------------------------------------------------------


class FluentsOnly(BoltWrapper):
    """The bolted env's transition without a DFA: the env's fluents and their symbol are
    computed and the symbol is added to the reward (so XLA keeps them); no goal, shaping,
    termination or DFA state."""

    def _transition(self, key, state, action, params):
        obs, env_state, reward, terminated, info = self.env.step_env(
            key, state.env_state, action, params
        )
        sym = fluent_bits(jnp.asarray(self._fluents_fn(env_state), bool))
        truncated = jnp.logical_and(
            jnp.logical_not(terminated), jnp.asarray(self.env.is_truncated(env_state, params))
        )
        info = {**info, "terminated": terminated, "truncated": truncated}
        reward = jnp.asarray(reward, jnp.float32) + sym.astype(jnp.float32)
        return obs, state.replace(env_state=env_state), reward, terminated, info


def bolted_goal_env() -> tuple[Any, Any, Any, Any]:
    """``(bare, bolted, fluents_only, params)``: ``breakout-ball`` and the same env behind the
    pipeline's bolt on its true task (:data:`BOLT_CONFIG`), and behind :class:`FluentsOnly`."""
    env, params = make(ENV_GOAL_OURS)
    c = BOLT_CONFIG
    bolt = RestrainingBolt([(TASKS[c["task"]].dfa(), c["goal_reward"])], shaping=c["shaping"],
                           terminate_on=c["terminate_on"], fail_reward=c["fail_reward"])
    return env, BoltWrapper(env, bolt), FluentsOnly(env, bolt), params


def raw_rollout(env: Any, params: Any, num_envs: int, num_steps: int,
                read_obs: bool) -> Callable[[jax.Array], Any]:
    """Jitted ``key -> (reward sum, episodes ended[, sum of the last observation])``: random
    actions through :func:`rbil_jax.envs.base.rollout`. With ``read_obs`` the last observation
    is returned, so every step's observation is built; without, XLA drops them."""
    policy = random_policy(env, params)

    @jax.jit
    def run(key):
        (obs, _), tr = rollout(env, params, policy, key, num_envs, num_steps,
                               keep=("reward", "terminated", "truncated"))
        out = (tr["reward"].sum(), (tr["terminated"] | tr["truncated"]).sum())
        return out + (jnp.sum(obs),) if read_obs else out

    return run


def take_turns(fns: dict[str, Callable[[jax.Array], Any]], rounds: int) -> dict[str, list[float]]:
    """Seconds of each call of ``fns`` (compiled first, untimed), the calls taking turns: one
    call of each per round, the order reversed every other round; fresh keys each round; the
    garbage collector off while timing."""
    names = list(fns)
    for f in fns.values():
        jax.block_until_ready(f(jax.random.key(0)))
    times: dict[str, list[float]] = {n: [] for n in names}
    gc.collect()
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        for r in range(rounds):
            key = jax.random.key(r + 1)
            for n in names if r % 2 == 0 else names[::-1]:
                t0 = time.perf_counter()
                jax.block_until_ready(fns[n](key))
                times[n].append(time.perf_counter() - t0)
    finally:
        if was_enabled:
            gc.enable()
    return times


def _vs_bare(times: dict[str, list[float]], name: str) -> dict:
    bare, other = times["bare"], times[name]
    per = [o / b for b, o in zip(bare, other, strict=True)]
    return {
        "seconds_median": statistics.median(other),
        "ratio": statistics.median(other) / statistics.median(bare),
        "round_ratios": per,
        "round_ratio_median": statistics.median(per),
        "times": other,
    }


def measure_bolt_overhead(num_envs: int, num_steps: int, rounds: int) -> dict:
    """The bolt's cost in a raw rollout (see the module docstring): for each reading
    (``obs_read``, ``obs_dropped``) the bare and bolted runs' times (and ``fluents_only``'s in
    ``obs_dropped``), their ratio of medians and per-round ratios; ``ratio`` is the larger of
    the two readings' per-round median ratios (the goal's figure)."""
    env, bolted, fluents_only, params = bolted_goal_env()
    out: dict[str, Any] = {"env": ENV_GOAL_OURS, "bolt": dict(BOLT_CONFIG), "num_envs": num_envs,
                           "num_steps": num_steps, "rounds": rounds}
    for reading, read_obs in (("obs_read", True), ("obs_dropped", False)):
        runs = {"bare": env, "bolted": bolted}
        if not read_obs:
            runs["fluents_only"] = fluents_only
        times = take_turns({n: raw_rollout(e, params, num_envs, num_steps, read_obs)
                            for n, e in runs.items()}, rounds)
        out[reading] = {"bare": {"seconds_median": statistics.median(times["bare"]),
                                 "times": times["bare"]},
                        **{n: _vs_bare(times, n) for n in runs if n != "bare"}}
    readings = ("obs_read", "obs_dropped")
    out["ratio"] = max(out[r]["bolted"]["round_ratio_median"] for r in readings)
    return out


def run(quick: bool, smoke: bool = False, rounds: int | None = None) -> dict:
    quick = quick or smoke
    num_envs, num_steps, repeats = (
        (32, 16, 2) if smoke else (512, 64, 3) if quick else (4096, 256, 5))
    rows: dict[str, dict] = {}
    rollouts: dict[str, Callable[[jax.Array], Any]] = {}  # compiled once, timed twice
    for name in [ENV_GOAL_OURS] if smoke else registered_envs():  # smoke: the goal's pair only
        env, params = make(name)
        rollouts[name] = obs_rollout(env, params, num_envs, num_steps)
        rows[name] = measure(rollouts[name], num_envs, num_steps, repeats)
        rows[name]["step_env_steps_per_s"] = measure_step_env(
            env, params, num_envs, num_steps, repeats
        )
    try:
        import gymnax

        env, params = gymnax.make("Breakout-MinAtar")
        rollouts[ENV_GOAL_REF] = obs_rollout(env, params, num_envs, num_steps)
        rows[ENV_GOAL_REF] = measure(rollouts[ENV_GOAL_REF], num_envs, num_steps, repeats)
        rows[ENV_GOAL_REF]["step_env_steps_per_s"] = measure_step_env(
            env, params, num_envs, num_steps, repeats
        )
    except ImportError:
        pass
    ratio = ratio_step_env = pair = None
    if ENV_GOAL_OURS in rows and ENV_GOAL_REF in rows:
        pair = measure_goal_pair(rollouts[ENV_GOAL_OURS], rollouts[ENV_GOAL_REF],
                                 2 if smoke else 7 if quick else 21)
        ratio = pair["ratio"]
        ratio_step_env = (
            rows[ENV_GOAL_OURS]["step_env_steps_per_s"] / rows[ENV_GOAL_REF]["step_env_steps_per_s"]
        )
    b_envs, b_steps, b_rounds = BOLT_SIZES["smoke" if smoke else "quick" if quick else "full"]
    if rounds is not None:
        if rounds < 1:
            raise ValueError(f"rounds must be >= 1, got {rounds}")
        b_rounds = rounds
    bolt = measure_bolt_overhead(b_envs, b_steps, b_rounds)
    return {
        "quick": quick,
        "smoke": smoke,
        "num_envs": num_envs,
        "num_steps": num_steps,
        "envs": rows,
        "goal": f"{ENV_GOAL_OURS} >= {ENV_VS_GYMNAX_RATIO:g}x {ENV_GOAL_REF} steps/s",
        "ratio": ratio,
        "pair": pair,
        "ratio_step_env": ratio_step_env,
        "goal_met": None if ratio is None else bool(ratio >= ENV_VS_GYMNAX_RATIO),
        "bolt_overhead": bolt,
        "bolt_goal_met": bool(bolt["ratio"] <= BOLT_ENV_OVERHEAD_MAX),
    }


def _ratio_of_medians(b: dict) -> float:
    """The larger of the two readings' ratios of medians."""
    return max(b[r]["bolted"]["ratio"] for r in ("obs_read", "obs_dropped"))


def bolt_markdown(b: dict) -> str:
    """The bolt-overhead part of the section."""
    rows = []
    for reading in ("obs_read", "obs_dropped"):
        r = b[reading]
        for name in [n for n in ("bolted", "fluents_only") if n in r]:
            x = r[name]
            rows.append([reading, name, f"{1e3 * r['bare']['seconds_median']:.1f}",
                         f"{1e3 * x['seconds_median']:.1f}", f"{x['ratio']:.3f}x",
                         f"{x['round_ratio_median']:.3f}x ({min(x['round_ratios']):.2f}-"
                         f"{max(x['round_ratios']):.2f}x)"])
    table = md_table(["reading", "run", "bare ms (median)", "run ms (median)", "ratio of medians",
                      "per round: median (min-max)"], rows)
    c = b["bolt"]
    met = b["ratio"] <= BOLT_ENV_OVERHEAD_MAX
    return "\n".join([
        "### Restraining-bolt overhead in a raw rollout",
        "",
        f"`{b['env']}` bare and behind the pipeline's bolt on its true task (`{c['task']}`: goal "
        f"reward {c['goal_reward']:g}, `{c['shaping']}` shaping, terminate on "
        f"`{c['terminate_on']}`), random actions, {b['num_envs']} envs x {b['num_steps']} steps, "
        f"compile excluded; the runs take turns over {b['rounds']} rounds (order alternating). "
        "`obs_read`: the rollout returns the sum of its last observation, so every step's "
        "observation is built (a policy reads it); `obs_dropped`: only rewards and done flags "
        "leave the rollout, so XLA drops every observation (the bolt's one-hot with them). "
        "`fluents_only`: the env's fluents and their symbol, added to the reward, no DFA: the "
        "share of the bolt's cost that is the env's sensors, which a bare rollout never "
        "computes.",
        "",
        table,
        "",
        f"Goal: bolted <= {BOLT_ENV_OVERHEAD_MAX:.2f}x bare in both readings — "
        f"{b['ratio']:.3f}x (the larger of the two per-round medians; the larger ratio of "
        f"medians: {_ratio_of_medians(b):.3f}x): " + ("met" if met else "not met") + ".",
    ])


def markdown(result: dict, machine: dict) -> str:
    # an env none of whose episodes ends in the rollout (and whose reward is constant without a
    # bolt, e.g. craft before its task's bits) returns nothing that depends on its steps: XLA
    # may then drop the steps, and its figure is no throughput
    rows = [
        [name + (" (no episode ended: not comparable)" if not r["episodes_ended"] else ""),
         r["steps_per_s_median"], f"{r['steps_per_s_min']:.3g} - {r['steps_per_s_max']:.3g}",
         r["episodes_ended"], r.get("step_env_steps_per_s", "")]
        for name, r in result["envs"].items()
    ]
    table = md_table(
        ["env", "steps/s (median)", "min - max", "episodes ended", "bare step_env steps/s"], rows
    )
    if result["ratio"] is None:
        verdict = "not measured (gymnax missing)"
    else:
        pair = result.get("pair")
        how = "" if not pair else (
            f" (median per-round ratio, the pair taking turns over {pair['rounds']} rounds: "
            f"{min(pair['round_ratios']):.2f}-{max(pair['round_ratios']):.2f}x; ratio of "
            f"medians {pair['ratio_of_medians']:.2f}x)")
        verdict = f"ratio {result['ratio']:.2f}x{how}: " + (
            "met" if result["goal_met"] else "not met")
        verdict += (
            f" (bare transitions, no auto-reset and no policy: {result['ratio_step_env']:.2f}x)"
        )
    mode = "smoke" if result.get("smoke") else "quick" if result["quick"] else "full"
    cmd = "python -m benchmarks.env_throughput" + {"smoke": " --smoke", "quick": " --quick"}.get(
        mode, "")
    bolt = result.get("bolt_overhead")
    if bolt and bolt["rounds"] != BOLT_SIZES[mode][2]:
        cmd += f" --rounds {bolt['rounds']}"
    return "\n".join([
        "## Environment throughput",
        "",
        f"Random-action rollouts, {result['num_envs']} envs x {result['num_steps']} steps, one "
        "jitted `lax.scan` + `vmap` (`rbil_jax.envs.base.rollout`, the same code for every "
        "env), compile excluded, median and min-max over "
        f"{next(iter(result['envs'].values()))['repeats']} repeats.",
        "",
        table,
        "",
        f"Goal: {result['goal']} — {verdict}.",
        "",
        "Most of a rollout step is shared machinery (threefry key splits for the policy and the "
        "auto-reset, the policy's `randint`), the same for every env; the last column times the "
        "env's own `step_env` alone.",
        "",
        *([bolt_markdown(bolt), ""] if bolt else []),
        f"Machine: {machine.get('cpu')} ({machine.get('cores')} cores), backend "
        f"{machine.get('backend')}, jax {machine.get('jax')}, {machine.get('date')}.",
        f"Command: `{cmd}`",
    ])


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="512 envs x 64 steps, 3 repeats")
    ap.add_argument("--smoke", action="store_true", help="32 envs x 16 steps, 2 repeats")
    ap.add_argument("--rounds", type=int, default=None,
                    help="rounds of the bolt-overhead runs (default 21; quick 7; smoke 2)")
    args = ap.parse_args()
    res = run(args.quick, smoke=args.smoke, rounds=args.rounds)
    md = markdown(res, machine_info())
    path = write_result(NAME, res, md)
    print(md)
    print(f"wrote {path}")

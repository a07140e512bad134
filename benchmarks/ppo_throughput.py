"""PPO throughput on gymnax Breakout-MinAtar: ours vs PureJaxRL, and the bolt's overhead.

Config: PureJaxRL's MinAtar PPO (64 envs x 128 steps, 4 epochs, 8 minibatches, lr 5e-3 annealed,
relu 64x64, gamma 0.99, GAE 0.95, clip 0.2, ent 0.01, vf 0.5, grad norm 0.5), 1e6 env steps
(``--quick``: 1e5). Env-steps/s exclude compilation (each train is lowered and compiled first,
then the compiled call is timed; median of ``--repeats`` rounds, default 9; the three runs take
turns, one call each per round, so a drift of the machine's speed falls on all alike; the
per-round ratios are shown too). Final return = mean return of the episodes finished in the
last update.

Three runs: (1) ``rbil_jax.ppo`` on the raw gymnax env; (2) the same behind a ``BoltWrapper``
with a 3-state DFA "two bricks hit" (reward 1, shaping on, never terminates) over the user
fluent ``hit = state.strike`` (a brick was hit on this step, i.e. env reward > 0); (3) the
anchor, PureJaxRL's own ``purejaxrl/ppo.py`` ``make_train`` at the same config, run in a
subprocess with gymnax 1.0's six-value ``step`` adapted by ``gymnax.wrappers.LegacyStepAPIWrapper``
(applied at runtime around ``gymnax.make``; PureJaxRL's file is not edited or copied).

Goals: ours >= 1.2x PureJaxRL's env-steps/s at comparable final return; bolt overhead <= 10%.

PureJaxRL setup (not committed; needs distrax; brax importable; navix is stood in for if
missing, as only PureJaxRL's navix wrapper uses it)::

    git clone https://github.com/luchris429/purejaxrl /work/bench/purejaxrl    # or fetch
    python -m venv /work/bench/purejaxrl/venv
    echo /work/venv/lib/python3.11/site-packages > \\
        /work/bench/purejaxrl/venv/lib/python3.11/site-packages/workvenv.pth
    /work/bench/purejaxrl/venv/bin/pip install distrax tfp-nightly dm-tree  # tfp 0.25: no

Run: ``python -m benchmarks.ppo_throughput [--quick] [--repeats N] [--purejaxrl PATH/purejaxrl]
[--competitor-python PY]`` (or env ``PUREJAXRL_PATH`` / ``PUREJAXRL_PYTHON``); without them
the anchor is skipped with a message and the goal is reported as not measured.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from benchmarks.common import machine_info, md_table, write_result

NAME = "ppo_throughput"
DEFAULT_PJR = Path("/work/bench/purejaxrl/purejaxrl")
DEFAULT_PJR_PY = Path("/work/bench/purejaxrl/venv/bin/python")
# rounds of the three runs: this 2-core VM's speed drifts by up to 20% between minutes, so
# an odd number well above 3 for the medians
REPEATS = 9

CONFIG = dict(
    num_envs=64, num_steps=128, update_epochs=4, num_minibatches=8, lr=5e-3, gamma=0.99,
    gae_lambda=0.95, clip_eps=0.2, ent_coef=0.01, vf_coef=0.5, max_grad_norm=0.5,
    anneal_lr=True, activation="relu", hidden_sizes=(64, 64),
)


def _steps(quick: bool, smoke: bool = False) -> int:
    return 2 * 64 * 128 if smoke else 100_000 if quick else 1_000_000


class _Ours:
    """One of our PPO runs, compiled once; :meth:`time_once` times one call (compile
    excluded), :meth:`result` summarises the calls timed so far."""

    def __init__(self, env, params, total: int):
        import jax

        from rbil_jax.ppo import PPOConfig, make_train

        self.cfg = PPOConfig(total_timesteps=total, **CONFIG)
        self.key = jax.random.PRNGKey(0)
        t0 = time.perf_counter()
        self.compiled = jax.jit(make_train(self.cfg, env, params)).lower(self.key).compile()
        self.compile_s = time.perf_counter() - t0
        self.times: list[float] = []
        self.out = None

    def time_once(self) -> None:
        import jax

        t0 = time.perf_counter()
        self.out = jax.block_until_ready(self.compiled(self.key))
        self.times.append(time.perf_counter() - t0)

    def result(self) -> dict:
        ret = np.asarray(self.out.metrics["episode_return"])
        steps = self.cfg.num_updates * self.cfg.batch_size
        med = float(np.median(self.times))
        return {
            "env_steps": steps,
            "compile_s": self.compile_s,
            "seconds": med,
            "steps_per_s": steps / med,
            "final_return": float(ret[-1]),
            "timing": {"median": med, "min": min(self.times), "max": max(self.times),
                       "repeats": len(self.times), "times": list(self.times)},
        }


PJR_SCRIPT = r"""
import json, sys, time, types
sys.path.insert(0, sys.argv[1])
# PureJaxRL's wrappers.py imports navix for its navix wrapper only: a stand-in module if absent
try:
    import navix  # noqa: F401
except ImportError:
    _nx = types.ModuleType("navix")
    _nx.__getattr__ = lambda name: object
    sys.modules["navix"] = _nx
import gymnax
from gymnax.wrappers.compat import LegacyStepAPIWrapper
_make = gymnax.make
def make(name, **kw):
    env, params = _make(name, **kw)
    return LegacyStepAPIWrapper(env), params
gymnax.make = make
import jax, numpy as np
import ppo  # PureJaxRL's purejaxrl/ppo.py, unmodified
cfg = json.loads(sys.argv[2])
repeats = int(sys.argv[3])
config = {"LR": cfg["lr"], "NUM_ENVS": cfg["num_envs"], "NUM_STEPS": cfg["num_steps"],
    "TOTAL_TIMESTEPS": cfg["total"], "UPDATE_EPOCHS": cfg["update_epochs"],
    "NUM_MINIBATCHES": cfg["num_minibatches"], "GAMMA": cfg["gamma"],
    "GAE_LAMBDA": cfg["gae_lambda"], "CLIP_EPS": cfg["clip_eps"], "ENT_COEF": cfg["ent_coef"],
    "VF_COEF": cfg["vf_coef"], "MAX_GRAD_NORM": cfg["max_grad_norm"],
    "ACTIVATION": cfg["activation"], "ENV_NAME": "Breakout-MinAtar", "ANNEAL_LR": True,
    "DEBUG": False}
key = jax.random.PRNGKey(0)
t0 = time.perf_counter()
compiled = jax.jit(ppo.make_train(config)).lower(key).compile()
compile_s = time.perf_counter() - t0
times = []
for _ in range(repeats):
    t0 = time.perf_counter()
    out = jax.block_until_ready(compiled(key))
    times.append(time.perf_counter() - t0)
m = out["metrics"]
done = np.asarray(m["returned_episode"][-1])
rets = np.asarray(m["returned_episode_returns"][-1])
steps = config["NUM_UPDATES"] * config["NUM_STEPS"] * config["NUM_ENVS"]
print("RESULT " + json.dumps({"env_steps": int(steps), "compile_s": compile_s,
    "times": times, "final_return": float(rets[done].mean()) if done.any() else None}))
"""


def _time_purejaxrl(path: Path, python: Path, total: int, repeats: int) -> dict:
    """PureJaxRL's run in a subprocess: ``repeats`` timed calls after one compile."""
    cfg = {**CONFIG, "total": total}
    cfg.pop("hidden_sizes")  # PureJaxRL's network is fixed at 64x64
    proc = subprocess.run(
        [str(python), "-c", PJR_SCRIPT, str(path), json.dumps(cfg), str(repeats)],
        capture_output=True, text=True, timeout=3600,
        env={**os.environ, "JAX_PLATFORMS": os.environ.get("JAX_PLATFORMS", "")},
    )
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT ")]
    if proc.returncode or not lines:
        raise RuntimeError(f"PureJaxRL run failed (rc {proc.returncode}):\n{proc.stderr[-3000:]}")
    r = json.loads(lines[-1][len("RESULT "):])
    return {**_pjr_summary([r]), "raw": r}


def _pjr_summary(runs: list[dict]) -> dict:
    """Merge PureJaxRL subprocess results (each its own compile and timed calls)."""
    r = runs[-1]
    times = [t for x in runs for t in x["times"]]
    med = float(np.median(times))
    return {
        "env_steps": r["env_steps"],
        "compile_s": r["compile_s"],
        "seconds": med,
        "steps_per_s": r["env_steps"] / med,
        "final_return": r["final_return"],
        "timing": {"median": med, "min": min(times), "max": max(times),
                   "repeats": len(times)},
    }


def bolted_breakout():
    """Breakout-MinAtar behind a bolt: DFA "two bricks hit" over the fluent ``hit``."""
    import gymnax
    import jax.numpy as jnp

    from rbil_jax.automata.dfa import DFA
    from rbil_jax.bolt import BoltWrapper, RestrainingBolt

    genv, gparams = gymnax.make("Breakout-MinAtar")
    two_hits = DFA.create(np.array([[0, 1], [1, 2], [2, 2]]), [False, False, True], 0, ("hit",))
    bolt = RestrainingBolt([(two_hits, 1.0)], shaping=True, terminate_on="never", gamma=0.99)
    env = BoltWrapper(genv, bolt, fluents_fn=lambda s: jnp.array([s.strike]),
                      fluent_names=("hit",))
    return env, gparams


def run(quick: bool, purejaxrl: str | None = None, competitor_python: str | None = None,
        smoke: bool = False, repeats: int = REPEATS) -> dict:
    import gymnax

    quick = quick or smoke
    total = _steps(quick, smoke)
    if repeats < 1:
        raise ValueError(f"repeats must be >= 1, got {repeats}")
    repeats = 1 if smoke else repeats
    genv, gparams = gymnax.make("Breakout-MinAtar")
    benv, bparams = bolted_breakout()
    bare, bolted = _Ours(genv, gparams, total), _Ours(benv, bparams, total)
    pjr_path = Path(purejaxrl or os.environ.get("PUREJAXRL_PATH") or DEFAULT_PJR)
    pjr_py = Path(competitor_python or os.environ.get("PUREJAXRL_PYTHON") or DEFAULT_PJR_PY)
    have_pjr = (pjr_path / "ppo.py").exists() and pjr_py.exists()
    pjr_runs = []
    # the three runs take turns, so that a drift of the machine's speed (other jobs, clock)
    # falls on all of them alike: each round times bare, bolted and PureJaxRL once
    for _ in range(repeats):
        bare.time_once()
        bolted.time_once()
        if have_pjr:
            pjr_runs.append(_time_purejaxrl(pjr_path, pjr_py, total, 1)["raw"])
    ours, bolt = bare.result(), bolted.result()
    result = {"quick": quick, "smoke": smoke, "config": {**CONFIG, "total_timesteps": total},
              "ours": ours, "ours_bolt": bolt, "interleaved": True}
    if have_pjr:
        result["purejaxrl"] = _pjr_summary(pjr_runs)
        result["purejaxrl"]["path"] = str(pjr_path)
        # paired by round (the runs of a round follow each other): a drift of the machine's
        # speed between rounds cancels in these, not in the ratio of the medians
        result["round_speedups"] = [
            p["times"][0] / o for p, o in zip(pjr_runs, bare.times, strict=True)
        ]
    else:
        print(f"PureJaxRL anchor skipped: need {pjr_path}/ppo.py and {pjr_py} "
              "(see this module's docstring; --purejaxrl / --competitor-python)", file=sys.stderr)
        result["purejaxrl"] = None
    result["bolt_overhead"] = 1.0 - bolt["steps_per_s"] / ours["steps_per_s"]
    result["round_bolt_overheads"] = round_overheads(result)
    if result["purejaxrl"]:
        result["speedup_vs_purejaxrl"] = ours["steps_per_s"] / result["purejaxrl"]["steps_per_s"]
    return result


def round_overheads(result: dict) -> list[float]:
    """The bolt's overhead per round, ``1 - t_bare / t_bolted`` (the bolted run follows the bare
    one in each round), from the runs' stored times."""
    bare, bolted = result["ours"]["timing"]["times"], result["ours_bolt"]["timing"]["times"]
    return [1.0 - o / b for o, b in zip(bare, bolted, strict=True)]


def markdown(result: dict) -> str:
    info = machine_info()
    rows = []
    for label, key in (("rbil_jax PPO", "ours"), ("rbil_jax PPO + bolt", "ours_bolt"),
                       ("PureJaxRL ppo.py", "purejaxrl")):
        r = result.get(key)
        if r:
            rows.append([label, r["env_steps"], r["compile_s"], r["seconds"], r["steps_per_s"],
                         r["final_return"] if r["final_return"] is not None else "n/a"])
        else:
            rows.append([label, "not run", "", "", "", ""])
    sp = result.get("speedup_vs_purejaxrl")
    ov = result["bolt_overhead"]
    rounds = result.get("round_speedups")
    goals = [
        "- speed-up vs PureJaxRL: "
        + (f"{sp:.2f}x (goal >= 1.2x at comparable return: {'met' if sp >= 1.2 else 'not met'})"
           if sp is not None else "not measured (PureJaxRL not available)"),
        *([f"- per round (PureJaxRL's run time / ours, the same round): median "
           f"{np.median(rounds):.2f}x, {min(rounds):.2f}-{max(rounds):.2f}x over {len(rounds)}"]
          if rounds else []),
        f"- bolt overhead: {100 * ov:.1f}% (goal <= 10%: {'met' if ov <= 0.10 else 'not met'})",
        *([f"- bolt overhead per round (the bolted run after the bare one): median "
           f"{100 * np.median(per):.1f}%, {100 * min(per):.1f}% to {100 * max(per):.1f}%"]
          if (per := result.get("round_bolt_overheads")) else []),
    ]
    mode = "quick, 1e5 steps" if result["quick"] else "1e6 steps"
    return "\n".join([
        f"### PPO throughput, gymnax Breakout-MinAtar ({mode})",
        "",
        "PureJaxRL's MinAtar config (64 envs x 128 steps, 4 epochs, 8 minibatches, lr 5e-3, "
        "relu 64x64); compile excluded, median of "
        f"{result['ours']['timing']['repeats']} runs, the three runs taking turns.",
        "",
        md_table(["run", "env steps", "compile s", "run s", "env steps/s", "final return"],
                 rows),
        "",
        *goals,
        "",
        f"Machine: {info['cpu']}, {info['cores']} cores, jax {info.get('jax')} "
        f"({info.get('backend')}). Command: `python -m benchmarks.{NAME}"
        + (" --quick`" if result["quick"] else "`"),
    ])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="1e5 env steps instead of 1e6")
    ap.add_argument("--smoke", action="store_true", help="2 updates, 1 repeat (harness check)")
    ap.add_argument("--repeats", type=int, default=REPEATS,
                    help=f"rounds of the three runs (default {REPEATS})")
    ap.add_argument("--purejaxrl", default=None,
                    help="folder holding PureJaxRL's ppo.py (env PUREJAXRL_PATH)")
    ap.add_argument("--competitor-python", default=None,
                    help="python with distrax for PureJaxRL (env PUREJAXRL_PYTHON)")
    args = ap.parse_args()
    result = run(args.quick, args.purejaxrl, args.competitor_python, smoke=args.smoke,
                 repeats=args.repeats)
    md = markdown(result)
    write_result(NAME, result, md)
    print(md)


if __name__ == "__main__":
    main()

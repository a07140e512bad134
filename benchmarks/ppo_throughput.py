"""PPO throughput on gymnax Breakout-MinAtar: ours vs PureJaxRL, and the bolt's overhead.

Config: PureJaxRL's MinAtar PPO (64 envs x 128 steps, 4 epochs, 8 minibatches, lr 5e-3 annealed,
relu 64x64, gamma 0.99, GAE 0.95, clip 0.2, ent 0.01, vf 0.5, grad norm 0.5), 1e6 env steps
(``--quick``: 1e5). Env-steps/s exclude compilation (each train is lowered and compiled first,
then the compiled call is timed; median of ``--repeats`` rounds, default 9; the three runs take
turns, one call each per round, so a drift of the machine's speed falls on all alike; the
per-round ratios are shown too). Final return = mean return of the episodes finished in the
last update.

Three runs: (1) ``rbil_jax.learners.ppo`` on the raw gymnax env; (2) the same behind a
``BoltWrapper`` with a 3-state DFA "two bricks hit" (reward 1, shaping on, never terminates) over
the user fluent ``hit = state.strike`` (a brick was hit on this step, i.e. env reward > 0); (3) the
anchor, PureJaxRL's own ``purejaxrl/ppo.py`` ``make_train`` at the same config, run in a subprocess
with gymnax 1.0's six-value ``step`` adapted by ``gymnax.wrappers.LegacyStepAPIWrapper`` (applied
at runtime around ``gymnax.make``; PureJaxRL's file is not edited or copied).

Goals ``ppo_vs_purejaxrl`` (our env-steps/s over PureJaxRL's at equal final return) and
``bolt_overhead``; their thresholds are ``benchmarks.common.PPO_VS_PUREJAXRL``,
``EQUAL_RETURN_FRACTION`` and ``BOLT_OVERHEAD_MAX``.

PureJaxRL is not part of the repository; ``$BENCH`` below is a folder of your choice outside it.
Set up (needs distrax; brax importable; navix is stood in for if missing, as only PureJaxRL's
navix wrapper uses it)::

    git clone https://github.com/luchris429/purejaxrl "$BENCH/purejaxrl"
    python -m venv "$BENCH/purejaxrl/venv"
    # let that venv see this project's packages (jax, gymnax, brax): a .pth file naming the
    # project venv's site-packages (the first python is the project's)
    SITE='import site; print(site.getsitepackages()[0])'
    python -c "$SITE" > "$("$BENCH/purejaxrl/venv/bin/python" -c "$SITE")/project.pth"
    "$BENCH/purejaxrl/venv/bin/pip" install distrax tfp-nightly dm-tree   # tfp-nightly, not 0.25
    export RBIL_PUREJAXRL_PATH="$BENCH/purejaxrl/purejaxrl"
    export RBIL_PUREJAXRL_PYTHON="$BENCH/purejaxrl/venv/bin/python"

A fourth run, optional, compares this project with itself at an earlier commit (a refactoring
must keep PPO's speed): ``--baseline-tree DIR`` (or ``$RBIL_BASELINE_TREE``), a checkout made
with e.g. ``git worktree add DIR <commit>``; its ``rbil_jax`` PPO runs on the bare env in a
subprocess with this project's python, one call per round like PureJaxRL's.

Run: ``python -m benchmarks.ppo_throughput [--quick] [--repeats N] [--purejaxrl FOLDER]
[--purejaxrl-python PY] [--baseline-tree DIR]``; the options override ``$RBIL_PUREJAXRL_PATH``
(the folder holding PureJaxRL's ``ppo.py``), ``$RBIL_PUREJAXRL_PYTHON`` and
``$RBIL_BASELINE_TREE``. Without them (or where they point at nothing) that run is not made,
its goal reads "not measured", and the benchmark still succeeds.
The result names PureJaxRL by its commit, not its path.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from benchmarks.common import (
    BASELINE,
    PUREJAXRL,
    PUREJAXRL_PYTHON,
    add_competitor_option,
    bench_parser,
    describe_competitor,
    goal_lines,
    locate,
    md_table,
    timing_summary,
    write_result,
)

NAME = "ppo_throughput"
# rounds of the three runs: this 2-core VM's speed drifts by up to 20% between minutes, so
# an odd number well above 3 for the medians
REPEATS = 9
QUICK_REPEATS = 5  # --quick: rounds sized for the quick harness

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

        from rbil_jax.learners.networks import Network
        from rbil_jax.learners.ppo import PPOConfig, make_train

        flat = dict(CONFIG)
        net = Network(flat.pop("hidden_sizes"), flat.pop("activation"))
        self.cfg = PPOConfig(total_timesteps=total, network=net, **flat)
        self.key = jax.random.PRNGKey(0)
        t0 = time.perf_counter()
        train = make_train(self.cfg, env, params).train
        self.compiled = jax.jit(train).lower(self.key).compile()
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
        return run_summary(steps, self.compile_s, self.times, float(ret[-1]))


def run_summary(env_steps: int, compile_s: float, times: list[float],
                final_return: float | None) -> dict:
    """One run's figures from its timed calls (ours or PureJaxRL's): env steps, compile
    seconds, the median call's seconds and steps/s, the final return, and ``timing``
    (:func:`benchmarks.common.timing_summary` plus every call's ``times``)."""
    timing = {**timing_summary(times), "times": list(times)}
    return {
        "env_steps": env_steps,
        "compile_s": compile_s,
        "seconds": timing["median"],
        "steps_per_s": env_steps / timing["median"],
        "final_return": final_return,
        "timing": timing,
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
    "times": times, "final_return": float(rets[done].mean()) if done.any() else None,
    "jax": jax.__version__}))
"""


BASELINE_SCRIPT = r"""
import json, sys, time
sys.path.insert(0, sys.argv[1])
import gymnax, jax, numpy as np
cfg = json.loads(sys.argv[2])
total = cfg.pop("total")
try:  # the layout since the redesign: rbil_jax.learners
    from rbil_jax.learners.networks import Network
    from rbil_jax.learners.ppo import PPOConfig, make_train
    net = Network(tuple(cfg.pop("hidden_sizes")), cfg.pop("activation"))
    config = PPOConfig(total_timesteps=total, network=net, **cfg)
    train = make_train(config, *gymnax.make("Breakout-MinAtar")).train
except ImportError:  # before it: rbil_jax.ppo, make_train returning the train function
    from rbil_jax.ppo import PPOConfig, make_train
    cfg["hidden_sizes"] = tuple(cfg["hidden_sizes"])
    config = PPOConfig(total_timesteps=total, **cfg)
    train = make_train(config, *gymnax.make("Breakout-MinAtar"))
key = jax.random.PRNGKey(0)
t0 = time.perf_counter()
compiled = jax.jit(train).lower(key).compile()
compile_s = time.perf_counter() - t0
t0 = time.perf_counter()
out = jax.block_until_ready(compiled(key))
times = [time.perf_counter() - t0]
ret = np.asarray(out.metrics["episode_return"])
print("RESULT " + json.dumps({"env_steps": int(config.num_updates * config.batch_size),
    "compile_s": compile_s, "times": times, "final_return": float(ret[-1])}))
"""


def _time_baseline(tree: Path, total: int) -> dict:
    """One timed call of the PPO of the checkout ``tree`` (:data:`BASELINE_SCRIPT`, this
    python, a subprocess); its raw result as :func:`_time_purejaxrl`'s."""
    cfg = {**CONFIG, "total": total}
    proc = subprocess.run([sys.executable, "-c", BASELINE_SCRIPT, str(tree), json.dumps(cfg)],
                          capture_output=True, text=True, timeout=3600, cwd=str(tree),
                          env={k: v for k, v in os.environ.items() if k != "PYTHONPATH"})
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT ")]
    if proc.returncode or not lines:
        raise RuntimeError(f"baseline run failed (rc {proc.returncode}):\n"
                           f"{proc.stderr[-3000:]}")
    return json.loads(lines[-1][len("RESULT "):])


@dataclass(frozen=True)
class PureJaxRLInstall:
    """Where PureJaxRL is: ``folder`` holds its ``ppo.py``; ``python`` runs it."""

    folder: Path
    python: Path


def find_purejaxrl(folder: str | None = None,
                   python: str | None = None) -> PureJaxRLInstall | None:
    """PureJaxRL from ``--purejaxrl`` / ``--purejaxrl-python`` (``folder``, ``python``), else
    ``$RBIL_PUREJAXRL_PATH`` / ``$RBIL_PUREJAXRL_PYTHON``; ``None`` (with a message on stderr)
    when either is not given, does not exist, or the folder holds no ``ppo.py``."""
    where, py = locate(PUREJAXRL, folder), locate(PUREJAXRL_PYTHON, python)
    if where is None or py is None:
        return None
    if not (where / "ppo.py").is_file():
        print(f"PureJaxRL: not measured ({where} holds no ppo.py: give the clone's purejaxrl/ "
              "folder)", file=sys.stderr)
        return None
    return PureJaxRLInstall(where, py)


def _time_purejaxrl(pjr: PureJaxRLInstall, total: int, repeats: int) -> dict:
    """PureJaxRL's run in a subprocess: ``repeats`` timed calls after one compile; its raw
    result (``env_steps``, ``compile_s``, ``times``, ``final_return``, ``jax``)."""
    cfg = {**CONFIG, "total": total}
    cfg.pop("hidden_sizes")  # PureJaxRL's network is fixed at 64x64
    proc = subprocess.run(
        [str(pjr.python), "-c", PJR_SCRIPT, str(pjr.folder), json.dumps(cfg), str(repeats)],
        capture_output=True, text=True, timeout=3600,
        env={**os.environ, "JAX_PLATFORMS": os.environ.get("JAX_PLATFORMS", "")},
    )
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT ")]
    if proc.returncode or not lines:
        raise RuntimeError(f"PureJaxRL run failed (rc {proc.returncode}):\n{proc.stderr[-3000:]}")
    return json.loads(lines[-1][len("RESULT "):])


def _pjr_summary(runs: list[dict]) -> dict:
    """Merge PureJaxRL subprocess results (each its own compile and timed calls)."""
    r = runs[-1]
    return run_summary(r["env_steps"], r["compile_s"], [t for x in runs for t in x["times"]],
                       r["final_return"])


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


def run(quick: bool, purejaxrl: str | None = None, purejaxrl_python: str | None = None,
        smoke: bool = False, repeats: int = REPEATS, baseline_tree: str | None = None) -> dict:
    """The runs taking turns, ``repeats`` rounds (1 in smoke mode). ``purejaxrl`` /
    ``purejaxrl_python``: PureJaxRL's folder and python (:func:`find_purejaxrl`); without it
    ``result["purejaxrl"]`` is ``None`` and its goal is not measured. ``baseline_tree``: an
    earlier checkout of this project (``result["baseline"]``, ``None`` without it)."""
    import gymnax

    quick = quick or smoke
    total = _steps(quick, smoke)
    if repeats < 1:
        raise ValueError(f"repeats must be >= 1, got {repeats}")
    repeats = 1 if smoke else repeats
    genv, gparams = gymnax.make("Breakout-MinAtar")
    benv, bparams = bolted_breakout()
    bare, bolted = _Ours(genv, gparams, total), _Ours(benv, bparams, total)
    pjr = find_purejaxrl(purejaxrl, purejaxrl_python)
    base_tree = locate(BASELINE, baseline_tree)
    pjr_runs, base_runs = [], []
    # the runs take turns, so that a drift of the machine's speed (other jobs, clock)
    # falls on all of them alike: each round times bare, bolted and PureJaxRL once
    for _ in range(repeats):
        bare.time_once()
        bolted.time_once()
        if pjr is not None:
            pjr_runs.append(_time_purejaxrl(pjr, total, 1))
        if base_tree is not None:
            base_runs.append(_time_baseline(base_tree, total))
    ours, bolt = bare.result(), bolted.result()
    result = {"quick": quick, "smoke": smoke, "config": {**CONFIG, "total_timesteps": total},
              "ours": ours, "ours_bolt": bolt, "interleaved": True, "purejaxrl": None,
              "baseline": None}
    if base_tree is not None:
        result["baseline"] = _pjr_summary(base_runs)
        result["baseline"]["source"] = describe_competitor(BASELINE, base_tree)
        result["round_speedups_vs_baseline"] = [
            b["times"][0] / o for b, o in zip(base_runs, bare.times, strict=True)]
        result["speedup_vs_baseline"] = (ours["steps_per_s"]
                                         / result["baseline"]["steps_per_s"])
    if pjr is not None:
        result["purejaxrl"] = _pjr_summary(pjr_runs)
        # named by commit (and its jax), never by the path it has on this machine
        result["purejaxrl"]["source"] = {**describe_competitor(PUREJAXRL, pjr.folder),
                                         "jax": pjr_runs[-1].get("jax")}
        # paired by round (the runs of a round follow each other): a drift of the machine's
        # speed between rounds cancels in these, not in the ratio of the medians
        result["round_speedups"] = [
            p["times"][0] / o for p, o in zip(pjr_runs, bare.times, strict=True)
        ]
        result["speedup_vs_purejaxrl"] = ours["steps_per_s"] / result["purejaxrl"]["steps_per_s"]
    result["bolt_overhead"] = 1.0 - bolt["steps_per_s"] / ours["steps_per_s"]
    result["round_bolt_overheads"] = round_overheads(result)
    return result


def round_overheads(result: dict) -> list[float]:
    """The bolt's overhead per round, ``1 - t_bare / t_bolted`` (the bolted run follows the bare
    one in each round), from the runs' stored times."""
    bare, bolted = result["ours"]["timing"]["times"], result["ours_bolt"]["timing"]["times"]
    return [1.0 - o / b for o, b in zip(bare, bolted, strict=True)]


def markdown(result: dict) -> str:
    rows = []
    for label, key in (("rbil_jax PPO", "ours"), ("rbil_jax PPO + bolt", "ours_bolt"),
                       ("PureJaxRL ppo.py", "purejaxrl"),
                       ("rbil_jax PPO at the baseline commit", "baseline")):
        r = result.get(key)
        if r:
            rows.append([label, r["env_steps"], r["compile_s"], r["seconds"], r["steps_per_s"],
                         r["final_return"] if r["final_return"] is not None else "n/a"])
        else:
            rows.append([label, "not run", "", "", "", ""])
    commit = ((result.get("purejaxrl") or {}).get("source") or {}).get("commit")
    mode = "quick, 1e5 steps" if result["quick"] else "1e6 steps"
    return "\n".join([
        f"### PPO throughput, gymnax Breakout-MinAtar ({mode})",
        "",
        "PureJaxRL's MinAtar config (64 envs x 128 steps, 4 epochs, 8 minibatches, lr 5e-3, "
        "relu 64x64); compile excluded, median of "
        f"{result['ours']['timing']['repeats']} runs, the three runs taking turns"
        + (f"; PureJaxRL at commit `{commit[:12]}`" if commit else "") + ".",
        "",
        md_table(["run", "env steps", "compile s", "run s", "env steps/s", "final return"],
                 rows),
        "",
        *_baseline_lines(result),
        *goal_lines(NAME, result),
    ])


def _baseline_lines(result: dict) -> list[str]:
    """The speed-up over the baseline commit, per round and of the medians (none without it)."""
    base = result.get("baseline")
    if not base:
        return []
    commit = (base.get("source") or {}).get("commit") or "?"
    per = result["round_speedups_vs_baseline"]
    return [f"Against this project at commit `{commit[:12]}` (the same config, bare env): "
            f"{result['speedup_vs_baseline']:.3f}x the baseline's env steps/s (per round "
            f"{min(per):.3f}-{max(per):.3f}x, median {float(np.median(per)):.3f}x); final "
            f"return {result['ours']['final_return']:.2f} vs {base['final_return']:.2f}.", ""]


def main() -> None:
    ap = bench_parser(__doc__, NAME, quick_help=f"1e5 env steps instead of 1e6, {QUICK_REPEATS} "
                      "rounds",
                      smoke_help="2 updates, 1 repeat (harness check)")
    ap.add_argument("--repeats", type=int, default=None,
                    help=f"rounds of the three runs (default {REPEATS}; --quick "
                         f"{QUICK_REPEATS})")
    add_competitor_option(ap, PUREJAXRL)
    add_competitor_option(ap, PUREJAXRL_PYTHON)
    add_competitor_option(ap, BASELINE)
    args = ap.parse_args()
    result = run(args.quick, args.purejaxrl, args.purejaxrl_python, smoke=args.smoke,
                 repeats=(QUICK_REPEATS if args.quick else REPEATS) if args.repeats is None
                 else args.repeats,
                 baseline_tree=args.baseline_tree)
    md = markdown(result)
    write_result(NAME, result, md)
    print(md)


if __name__ == "__main__":
    main()

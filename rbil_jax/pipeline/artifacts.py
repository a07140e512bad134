"""A run's artifacts beside ``report.json``: the learned DFA's picture, the learning curves, a
GIF of the learner, and the one-screen summary."""

from __future__ import annotations

import io
import shutil
import subprocess
from pathlib import Path
from typing import Any

import jax
import numpy as np

from rbil_jax.io import atomic_write_bytes, atomic_write_text
from rbil_jax.pipeline.rollout import rollout


def write_artifacts(report: Any, key: jax.Array) -> None:
    """``learned_dfa.dot`` (+ ``.svg`` with Graphviz), ``curves.png`` and ``learner.gif`` in
    ``report.out_dir``; the GIF only when the learner was trained in this call and its env
    renders."""
    out = report.out_dir
    dot = report.learned_dfa.to_dot("learned")
    atomic_write_text(out / "learned_dfa.dot", dot)
    if shutil.which("dot"):
        svg = subprocess.run(["dot", "-Tsvg"], input=dot.encode(), capture_output=True)
        if svg.returncode == 0:
            atomic_write_bytes(out / "learned_dfa.svg", svg.stdout)
    plot_curves(report.data, out / "curves.png")
    if report.learner is not None:
        try:
            write_gif(report.learner, key, out / "learner.gif")
        except NotImplementedError:
            pass


def plot_curves(data: dict, path: Path) -> None:
    """Expert and learner goal success and return against env steps, as a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    for who in ("expert", "learner"):
        part = data.get(who) or {}
        c = part.get("curve") or {}
        if not c:
            continue
        steps = c["env_steps"]
        for ax, k in zip(axes, ("goal_success", "episode_return"), strict=True):
            ax.plot(steps, [np.nan if v is None else v for v in c[k]],
                    label=f"{who} ({part['env']})")
    axes[0].set_title("goal success (training bolt)")
    axes[1].set_title("episode return")
    for ax in axes:
        ax.set_xlabel("env steps")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(f"{data['game']} / {data['task']['name']}")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90)
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())


def write_gif(trained: Any, key: jax.Array, path: Path, episodes: int = 3) -> None:
    """A GIF of ``episodes`` episodes of the trained policy (sampled actions)."""
    episodes_gif(trained.env, trained.params, trained.actor(False), key, path, episodes)


def episodes_gif(env: Any, params: Any, act: Any, key: jax.Array, path: Path,
                 episodes: int = 3, fps: int = 8) -> None:
    """A GIF of ``episodes`` episodes of the actor ``act`` (the pipeline's one rollout), one
    after the other, rendered by ``env.render(state, params)``, written atomically.

    Raises:
      NotImplementedError: the env does not render.
    """
    import imageio.v2 as imageio

    eps = rollout(env, params, act, key, episodes, keep_states=True)
    frames = []
    for i in range(episodes):
        for t in range(int(eps.lengths[i]) + 1):
            state = jax.tree.map(lambda x, t=t, i=i: x[t, i], eps.states)
            frames.append(np.asarray(env.render(state, params)))
        frames.extend([frames[-1]] * 4)
    buf = io.BytesIO()
    imageio.mimsave(buf, frames, format="GIF", duration=1.0 / fps, loop=0)
    atomic_write_bytes(path, buf.getvalue())


def summary(report: Any) -> str:
    """A one-screen summary table of a run."""
    d = report.data
    ex, tr, dfa, lr = d.get("expert") or {}, d.get("traces") or {}, d["dfa"], d["learner"]
    oracle = f" ({dfa['oracle']} oracle)" if dfa["oracle"] else ""
    rows = [
        ("game / task", f"{d['game']} / {d['task']['name']}"),
        ("expert success (true DFA)", _fmt(ex.get("success_rate"))),
        ("traces positive / negative",
         f"{tr.get('n_positive', '-')} / {tr.get('n_negative', '-')}"),
        ("DFA learner", f"{dfa['algorithm']}{oracle}"),
        ("learned DFA states", f"{dfa['n_states']} (true: {report.true_dfa.n_states})"),
        ("equivalent to true DFA", f"{dfa['equivalent']} (on the symbols the game produces: "
                                   f"{dfa['equivalent_on_seen_symbols']}; and up to the first "
                                   f"acceptance: {dfa['equivalent_until_accept']})"),
        ("held-out accuracy", _fmt(dfa["heldout_accuracy"])),
        ("learner success (true DFA)", _fmt(lr["success_rate"])
         + f"  (greedy {_fmt(lr.get('success_rate_greedy'))}, by the learned DFA "
         f"{_fmt(lr.get('success_rate_learned_dfa'))})"),
        ("learner mean steps to success", _fmt(lr["evaluation"].get("mean_steps_to_success"))),
        ("wall time per stage (s)", ", ".join(f"{k} {v:.1f}" for k, v in
                                              d["timings_s"].items())),
    ]
    width = max(len(k) for k, _ in rows)
    lines = ["", "=" * (width + 40)]
    lines += [f"{k.ljust(width)}  {v}" for k, v in rows]
    lines.append("=" * (width + 40))
    return "\n".join(lines)


def _fmt(x: Any) -> str:
    if x is None:
        return "-"
    return f"{x:.3f}" if isinstance(x, float) else str(x)

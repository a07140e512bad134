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
    """A one-screen summary table of a run (:func:`summary_rows` as plain text)."""
    from rbil_jax.pipeline.monitor import summary_text

    return summary_text(summary_rows(report))


def summary_rows(report: Any) -> list[tuple[str, str]]:
    """The rows of a run's summary: ``(name, value)`` pairs of text."""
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
    return rows


def _fmt(x: Any) -> str:
    if x is None:
        return "-"
    return f"{x:.3f}" if isinstance(x, float) else str(x)


def dfa_png(dfa: Any, name: str = "learned") -> bytes:
    """A PNG picture of ``dfa``: Graphviz's layout of :meth:`DFA.to_dot` when the ``dot``
    program exists, else :func:`dfa_figure` drawn by matplotlib. Returns the PNG's bytes."""
    if shutil.which("dot"):
        png = subprocess.run(["dot", "-Tpng"], input=dfa.to_dot(name).encode(),
                             capture_output=True)
        if png.returncode == 0:
            return png.stdout
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = dfa_figure(dfa)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90)
    plt.close(fig)
    return buf.getvalue()


def _layers(table: np.ndarray, initial: int) -> dict[int, tuple[float, float]]:
    """Node positions: x the breadth-first depth from ``initial``, the nodes of one depth
    spread over y (unreachable states in a last column)."""
    depth, frontier = {initial: 0}, [initial]
    while frontier:
        nxt = []
        for q in frontier:
            for r in map(int, table[q]):
                if r not in depth:
                    depth[r] = depth[q] + 1
                    nxt.append(r)
        frontier = nxt
    last = max(depth.values()) + 1
    cols: dict[int, list[int]] = {}
    for q in range(table.shape[0]):
        cols.setdefault(depth.get(q, last), []).append(q)
    return {q: (2.2 * x, 1.6 * (i - (len(qs) - 1) / 2))
            for x, qs in cols.items() for i, q in enumerate(qs)}


def dfa_figure(dfa: Any) -> Any:
    """``dfa`` drawn with matplotlib (a ``Figure``): states in breadth-first columns from the
    initial one, accepting ones double-circled, each edge labelled with its minimised fluent
    formula (self-loops on the empty valuation alone left out, as in :meth:`DFA.to_dot`)."""
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle, FancyArrowPatch

    from rbil_jax.automata.dfa import formula_of_symbols

    table, acc = np.asarray(dfa.transitions), np.asarray(dfa.accepting)
    init = int(np.asarray(dfa.initial))
    pos = _layers(table, init)
    xs, ys = zip(*pos.values(), strict=True)
    fig, ax = plt.subplots(figsize=(min(3 + 1.6 * (max(xs) - min(xs)), 16),
                                    min(2.5 + 1.2 * (max(ys) - min(ys)), 12)))
    for q, (x, y) in pos.items():
        ax.add_patch(Circle((x, y), 0.32, fill=False, lw=1.5))
        if acc[q]:
            ax.add_patch(Circle((x, y), 0.25, fill=False, lw=1.2))
        ax.text(x, y, str(q), ha="center", va="center", fontsize=11)
    x0, y0 = pos[init]
    ax.add_patch(FancyArrowPatch((x0 - 1.0, y0), (x0 - 0.32, y0), arrowstyle="-|>",
                                 mutation_scale=14))
    for q in range(table.shape[0]):
        by_target: dict[int, list[int]] = {}
        for s, r in enumerate(map(int, table[q])):
            by_target.setdefault(r, []).append(s)
        for r, syms in sorted(by_target.items()):
            if r == q and syms == [0]:
                continue
            label = formula_of_symbols(syms, dfa.fluents)
            label = label if len(label) <= 28 else label[:25] + "..."
            _edge(ax, pos[q], pos[r], label, FancyArrowPatch)
    ax.set_xlim(min(xs) - 1.2, max(xs) + 1.0)
    ax.set_ylim(min(ys) - 0.9, max(ys) + 1.1)
    ax.set_aspect("equal")
    ax.axis("off")
    fig.tight_layout()
    return fig


def _edge(ax: Any, a: tuple[float, float], b: tuple[float, float], label: str,
          arrow: Any) -> None:
    """One labelled edge: an arc from ``a`` to ``b``, a loop above ``a`` where they meet."""
    (xa, ya), (xb, yb) = a, b
    if a == b:
        ax.add_patch(arrow((xa - 0.15, ya + 0.3), (xa + 0.15, ya + 0.3), arrowstyle="-|>",
                           connectionstyle="arc3,rad=-1.8", mutation_scale=10, lw=1))
        ax.text(xa, ya + 0.72, label, ha="center", va="bottom", fontsize=7)
        return
    ax.add_patch(arrow((xa, ya), (xb, yb), arrowstyle="-|>", connectionstyle="arc3,rad=0.2",
                       shrinkA=14, shrinkB=14, mutation_scale=12, lw=1))
    mx, my = (xa + xb) / 2, (ya + yb) / 2
    nx, ny = yb - ya, xa - xb  # the arc bulges to the right of a -> b
    norm = max((nx ** 2 + ny ** 2) ** 0.5, 1e-9)
    ax.text(mx + 0.12 * nx / norm * 2, my + 0.12 * ny / norm * 2, label, ha="center",
            va="center", fontsize=7, bbox={"fc": "white", "ec": "none", "pad": 0.5})

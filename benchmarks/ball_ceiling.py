"""The best success ANY policy can reach on ``breakout-ball``'s task: an exhaustive search.

``breakout-ball`` is deterministic once its start is drawn: ``reset`` puts the ball at one of
``W`` columns moving down-left or down-right (``2 W`` starts, 18 with the default 3x3 wall,
drawn uniformly). For each start a breadth-first search over the product of the env's state
and the true task DFA's state (the env stepped by its own ``step_env``, batched over the
frontier; the DFA by its table) finds the shortest action sequence whose episode the true DFA
accepts within the horizon, or proves there is none: every branch loses the ball, enters a
rejecting sink or repeats a state already seen. The fraction of solvable starts is therefore
the success rate of the best possible policy, the ceiling for ``rbil_jax.learners.presets.PRESETS
["breakout-ball"]`` (its goal: ``benchmarks.common.PRESET_GOALS``). Each path found is
replayed through the env and the DFA and checked accepting.

    python -m benchmarks.ball_ceiling           # the default 3x3 game
    python -m benchmarks.ball_ceiling --smoke   # a 1x2 wall (plumbing only)
"""

from __future__ import annotations

import time

import numpy as np

from benchmarks.common import md_table, quick_smoke_main

NAME = "ball_ceiling"
SMOKE_GEOMETRY = {"rows": 1, "cols": 2, "brick_width": 2, "gap": 2}


def _codes(env, s, q: np.ndarray) -> np.ndarray:
    """``int64[N]``: one integer per (env state, DFA state) of the batch ``s`` (time left out:
    the search wants the shortest path, so a state seen earlier never needs a second visit)."""
    n = len(q)
    bricks = np.asarray(s.bricks).reshape(n, -1).astype(np.int64)
    b = (bricks << np.arange(bricks.shape[1], dtype=np.int64)).sum(1)
    code = np.asarray(s.paddle).astype(np.int64)
    for v, size in ((s.ball_x, env.width), (s.ball_y, env.height), (s.ball_dx + 1, 3),
                    ((s.ball_dy + 1) // 2, 2)):
        code = code * size + np.asarray(v)
    code = code * (1 << bricks.shape[1]) + b
    return code * 64 + q  # DFAs of this task have < 64 states (checked by the caller)


def _take(tree, index):
    """Every leaf of ``tree`` (host arrays) indexed by ``index`` on its leading axis: numpy, so
    that a frontier of a new size costs no compile."""
    import jax

    return jax.tree.map(lambda a: np.asarray(a)[index], tree)


def shortest_accepting_path(env, params, dfa, start, step) -> list[int] | None:
    """The shortest action list from ``start`` (a ``BallState``) whose episode ``dfa`` accepts
    within ``params.max_steps_in_episode`` steps, or ``None`` when none exists.

    ``step``: a jitted ``(states[N], actions int32[N]) -> (states, terminated bool[N],
    symbols int32[N])``, the symbol being the bitmask of the fluents true after the step."""
    import jax

    from rbil_jax.automata.dfa import is_sink

    delta = np.asarray(dfa.transitions)
    accepting = np.asarray(dfa.accepting, bool)
    sink = is_sink(dfa)
    n_act = int(env.action_space(params).n)
    front = jax.tree.map(lambda a: np.asarray(a)[None], start)
    qs = np.array([int(dfa.initial)])
    seen = _codes(env, front, qs)
    levels: list[tuple[np.ndarray, np.ndarray]] = []  # per depth: (parent index, action)
    for _ in range(int(params.max_steps_in_episode)):
        n = len(qs)
        actions = np.tile(np.arange(n_act, dtype=np.int32), n)
        # pad the batch to a power of two: one compile per size class, not per frontier size
        m = n * n_act
        pad = np.concatenate([np.repeat(np.arange(n), n_act),
                              np.zeros((1 << (m - 1).bit_length()) - m, np.int64)])
        states = _take(front, pad)
        nxt, term, sym = jax.device_get(step(states, np.resize(actions, len(pad))))
        nxt = _take(nxt, slice(0, m))
        term, sym = term[:m], sym[:m]
        nq = delta[np.repeat(qs, n_act), sym]
        hit = np.flatnonzero(accepting[nq])
        if hit.size:  # a child accepts: walk the parents back
            i = int(hit[0])
            path = [int(actions[i])]
            parent = i // n_act
            for par, act in reversed(levels):
                path.append(int(act[parent]))
                parent = int(par[parent])
            return path[::-1]
        live = np.flatnonzero(~np.asarray(term) & ~sink[nq])
        codes = _codes(env, nxt, nq)[live]
        codes, first = np.unique(codes, return_index=True)
        new = ~np.isin(codes, seen, assume_unique=True)
        keep = live[first[new]]
        if keep.size == 0:
            return None
        seen = np.union1d(seen, codes[new])
        levels.append((keep // n_act, actions[keep]))
        front = _take(nxt, keep)
        qs = nq[keep]
    return None


def replay_accepts(env, params, dfa, start, path: list[int]) -> bool:
    """Whether stepping ``path`` from ``start`` gives an episode ``dfa`` accepts at its end,
    without the ball being lost before."""
    import jax

    from rbil_jax.bolt import fluent_bits

    q = int(dfa.initial)
    delta = np.asarray(dfa.transitions)
    s = start
    for t, a in enumerate(path):
        _, s, _, term, _ = env.step_env(jax.random.key(0), s, a, params)
        q = int(delta[q, int(fluent_bits(env.fluents(s)))])
        if bool(term) and t < len(path) - 1:
            return False
    return bool(np.asarray(dfa.accepting)[q])


def batched_step(env, params):
    """The search's ``step``: jitted ``(states[N], actions int32[N]) -> (states, terminated
    bool[N], symbols int32[N])``, the env's own ``step_env`` (deterministic: no key used)."""
    import jax

    from rbil_jax.bolt import fluent_bits

    def one(s, a):
        _, s2, _, term, _ = env.step_env(jax.random.key(0), s, a, params)
        return s2, term, fluent_bits(env.fluents(s2))

    return jax.jit(jax.vmap(one))


def starts(env) -> list[tuple[int, int]]:
    """Every ``(ball_x, ball_dx)`` that ``reset`` can draw (module docstring)."""
    return [(x, dx) for x in range(env.width) for dx in (-1, 1)]


def run(quick: bool, smoke: bool = False) -> dict:
    """``quick`` runs the same search (one size: the game as the preset plays it)."""
    import jax
    import jax.numpy as jnp

    from rbil_jax.envs.base import make
    from rbil_jax.envs.breakout import left_to_right_task

    geometry = SMOKE_GEOMETRY if smoke else {}
    env, params = make("breakout-ball", **geometry)
    dfa = left_to_right_task(env.cols).dfa()
    if dfa.n_states >= 64:
        raise ValueError(f"the search packs DFA states in 6 bits; this DFA has {dfa.n_states}")

    step = batched_step(env, params)
    _, s0 = env.reset_env(jax.random.key(0), params)
    rows = []
    t0 = time.perf_counter()
    for x, dx in starts(env):
        start = s0.replace(ball_x=jnp.int32(x), ball_dx=jnp.int32(dx))
        t1 = time.perf_counter()
        path = shortest_accepting_path(env, params, dfa, start, step)
        ok = path is not None
        if ok and not replay_accepts(env, params, dfa, start, path):
            raise AssertionError(f"start {(x, dx)}: the path found does not replay accepting")
        rows.append({"ball_x": x, "ball_dx": dx, "solvable": ok,
                     "shortest_steps": len(path) if ok else None,
                     "search_s": time.perf_counter() - t1})
        print(f"start x={x} dx={dx:+d}: {'solvable in ' + str(len(path)) if ok else 'unsolvable'}"
              f" ({rows[-1]['search_s']:.1f} s)", flush=True)
    solvable = sum(r["solvable"] for r in rows)
    return {
        "quick": quick, "smoke": smoke, "geometry": {f: getattr(env, f) for f in
                                     ("rows", "cols", "brick_width", "paddle_width", "gap")},
        "horizon": int(params.max_steps_in_episode), "task": "left_to_right",
        "starts": rows, "n_starts": len(rows), "n_solvable": solvable,
        "ceiling": solvable / len(rows), "wall_s": time.perf_counter() - t0,
    }


def markdown(result: dict) -> str:
    g = result["geometry"]
    unsolvable = [f"x={r['ball_x']} dx={r['ball_dx']:+d}" for r in result["starts"]
                  if not r["solvable"]]
    steps = [r["shortest_steps"] for r in result["starts"] if r["solvable"]]
    rows = [[f"{g['rows']}x{g['cols']}", result["n_starts"], result["n_solvable"],
             f"{result['ceiling']:.3f}", ", ".join(unsolvable) or "none",
             f"{min(steps)}–{max(steps)}" if steps else "-", f"{result['wall_s']:.0f}"]]
    return "\n".join([
        "## breakout-ball: the best success any policy can reach", "",
        md_table(["wall", "starts", "solvable", "ceiling (uniform starts)", "unsolvable starts",
                  "shortest solution (steps)", "search s"], rows), "",
        "Exhaustive breadth-first search per start over (env state, true-DFA state), the env "
        "stepped by its own `step_env`, within the horizon "
        f"({result['horizon']} steps); each path found replays accepting. A start is "
        "unsolvable when every branch loses the ball or empties a column out of order. The "
        "ceiling is the share of solvable starts: no policy, PPO or other, scores above it "
        "(up to the sampling noise of 1000 evaluation episodes).",
    ])


def main() -> None:
    quick_smoke_main(NAME, __doc__, run, markdown)


if __name__ == "__main__":
    main()

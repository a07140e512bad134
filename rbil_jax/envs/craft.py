"""Craft world: Toro Icarte et al.'s grid of the reward-machine experiments, in JAX.

The craft world of "Reward Machines: Exploiting Reward Function Structure in Reinforcement
Learning" (Toro Icarte, Klassen, Valenzano, McIlraith, JAIR 2022; the repository
RodrigoToroIcarte/reward_machines, ``envs/grids/craft_world.py``):

- a 41 x 41 map with walls (``X``) all around, resources and tools on some cells, the agent's
  start ``A``; maps ``"M0"`` ... ``"M10"`` are his ``maps/map_0.txt`` ... ``map_10.txt``,
  converted to :mod:`~rbil_jax.envs.minecraft`'s item letters (``craft_maps/``, see
  :func:`convert_map`), or any such ASCII map;
- four actions: up, right, down, left (his order); a move into a wall leaves the agent where
  it is;
- an item's fluent is true on every step that ends with the agent on one of its cells (no GET
  or USE); the fluents are the map's items in :data:`rbil_jax.envs.minecraft.ITEMS` order;
- reward 0 (all reward comes from the task's automaton), never terminates, truncated after
  1000 steps (his ``max_episode_steps``);
- observation: one-hot column, one-hot row (his features are the agent's row and column).

**Tasks.** His ten craft reward machines are :data:`TASKS` (t1 ... t10, the Minecraft tasks of
the same names: :data:`rbil_jax.envs.minecraft.TASKS`). **Multi-task episodes** (his
``Craft-M*-v0``): with ``n_tasks > 0`` each episode draws a task uniformly at random at reset
(his cycle through the tasks in order), the observation at the episode's start also holds the
task (one-hot), and the episode's first transition also sets the task's bits (fluents
``task1, task2, task4, task8``: the binary digits of the task's number plus one).
:func:`multitask_dfa` joins the tasks' DFAs behind a start state that reads those bits, so a
bolt on it follows the episode's task; the tabular index of the start (``tabular_index``)
holds the task too, as his first observation holds its reward machine's initial state.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from rbil_jax.automata.dfa import DFA
from rbil_jax.envs import grid as G
from rbil_jax.envs import render as R
from rbil_jax.envs.base import Discrete, Environment, one_hot_index, register
from rbil_jax.envs.minecraft import CHAR_TO_ITEM, ITEM_COLORS, ITEM_TO_CHAR, ITEMS
from rbil_jax.envs.minecraft import TASKS as MINECRAFT_TASKS

MAP_DIR = Path(__file__).resolve().parent / "craft_maps"
MAP_NAMES = tuple(f"M{i}" for i in range(11))
#: his map letters -> ours (:data:`rbil_jax.envs.minecraft.CHAR_TO_ITEM`): a wood, b toolshed,
#: c workbench, d grass, e factory, f iron, g gold, h gem (the meaning of his ten tasks)
HIS_LETTERS = {"a": "w", "b": "t", "c": "b", "d": "g", "e": "f", "f": "i", "g": "G", "h": "E"}
#: his tasks t1 ... t10 in order (names of :data:`rbil_jax.envs.minecraft.TASKS`)
TASK_ORDER = ("make_plank", "make_stick", "make_cloth", "make_rope", "make_bridge", "make_bed",
              "make_axe", "make_shears", "get_gold", "get_gem")
TASKS = {name: MINECRAFT_TASKS[name] for name in TASK_ORDER}
DEFAULT_TASK = "get_gem"
TASK_BITS = ("task1", "task2", "task4", "task8")
MAX_TASKS = 15
ACTIONS = ("UP", "RIGHT", "DOWN", "LEFT")


def convert_map(text: str) -> str:
    """His map text (``X`` wall, ``A`` agent, letters ``a``-``h`` items, spaces) in our letters:
    ``.`` for an empty cell, items as :data:`HIS_LETTERS`.

    Raises:
      ValueError: a character his craft maps do not use.
    """
    rows = [ln.rstrip("\n") for ln in text.split("\n") if ln.strip()]
    table = {" ": ".", "X": "X", "A": "A", **HIS_LETTERS}
    bad = sorted({c for r in rows for c in r} - set(table))
    if bad:
        raise ValueError(f"unknown craft map character(s) {bad}; valid: {sorted(table)}")
    return "\n".join("".join(table[c] for c in r) for r in rows) + "\n"


@functools.lru_cache(maxsize=32)
def parse_map(grid_map: str) -> tuple[np.ndarray, tuple[int, int]]:
    """``(int32[rows, cols] cell codes, (start row, start column))`` of a map name of
    :data:`MAP_NAMES` or an ASCII map: codes ``-1`` wall, ``0`` empty, ``1 + ITEMS.index(it)``
    an item; ``.``/space empty, ``X`` wall, ``A`` the start (once), items as
    :data:`rbil_jax.envs.minecraft.CHAR_TO_ITEM` (any number of each).

    Raises:
      ValueError: an unknown name or character, ragged rows, no or several starts.
    """
    if grid_map in MAP_NAMES:
        text = (MAP_DIR / f"{grid_map}.txt").read_text()
    elif "\n" in grid_map:
        text = grid_map
    else:
        raise ValueError(f"unknown craft map {grid_map!r}; valid names: {list(MAP_NAMES)} "
                         "(or an ASCII map with one line per row)")
    lines = G.map_lines(text, "craft", drop_inner_blank=True)
    codes = np.zeros((len(lines), len(lines[0])), np.int32)
    starts = []
    for r, c, ch in G.iter_cells(lines, "craft"):
        if ch == "X":
            codes[r, c] = -1
        elif ch == "A":
            starts.append((r, c))
        elif ch in CHAR_TO_ITEM:
            codes[r, c] = 1 + ITEMS.index(CHAR_TO_ITEM[ch])
        elif ch not in ". ":
            raise G.unknown_char_error("craft", ch, r, c,
                                       f"'.', ' ', 'X', 'A', {sorted(CHAR_TO_ITEM)}")
    if len(starts) != 1:
        raise ValueError(f"a craft map needs exactly one start 'A', got {len(starts)}")
    codes.setflags(write=False)
    return codes, starts[0]


def map_items(grid_map: str) -> tuple[str, ...]:
    """The items of a map in :data:`rbil_jax.envs.minecraft.ITEMS` order."""
    codes, _ = parse_map(grid_map)
    present = set(np.unique(codes).tolist()) - {-1, 0}
    return tuple(ITEMS[i - 1] for i in sorted(present))


@struct.dataclass
class CraftState:
    """``row``, ``col`` int32[] the agent's cell; ``task`` int32[] the episode's task (0 with
    one task); ``last_fluents`` bool[k] the fluents of the transition that led here;
    ``time`` int32[]."""

    row: jax.Array
    col: jax.Array
    task: jax.Array
    last_fluents: jax.Array
    time: jax.Array


@struct.dataclass
class CraftParams:
    """``max_steps_in_episode`` (his 1000); static: ``map`` (a name of :data:`MAP_NAMES` or an
    ASCII map), ``n_tasks`` (0: one task, no task bits; else tasks drawn per episode)."""

    max_steps_in_episode: int = 1000
    map: str = struct.field(pytree_node=False, default="M1")
    n_tasks: int = struct.field(pytree_node=False, default=0)


class CraftEnv(Environment):
    """The craft world (see the module docstring); ``CraftEnv(map=..., n_tasks=...)``.

    Raises:
      ValueError: a bad map, ``n_tasks`` outside ``[0, 15]``, a non-positive horizon.
    """

    def __init__(self, **overrides: Any):
        params = G.apply_overrides(CraftParams(), overrides)
        self.validate_params(params)
        self._default_params = params
        self.codes, self.start = parse_map(params.map)
        self.items = map_items(params.map)
        self.n_tasks = int(params.n_tasks)
        self.fluent_names = self.items + (TASK_BITS if self.n_tasks else ())
        self.exclusive_fluents = not self.n_tasks  # the first step also sets the task bits

    @property
    def name(self) -> str:
        return "craft"

    @property
    def default_params(self) -> CraftParams:
        return self._default_params

    def validate_params(self, params: CraftParams) -> None:
        parse_map(params.map)
        if not (isinstance(params.n_tasks, int | np.integer) and 0 <= params.n_tasks
                <= MAX_TASKS):
            raise ValueError(f"n_tasks must be an int in [0, {MAX_TASKS}], got {params.n_tasks!r}")
        if int(params.max_steps_in_episode) < 1:
            raise ValueError(f"max_steps_in_episode must be >= 1, got "
                             f"{params.max_steps_in_episode}")

    def action_space(self, params: Any = None) -> Discrete:
        return Discrete(4)

    def observation_space(self, params: Any = None):
        from rbil_jax.envs.base import Box

        rows, cols = self.codes.shape
        return Box(0.0, 1.0, (cols + rows + self.n_tasks,), jnp.float32)

    # ------------------------------------------------------------------- tabular protocol
    @property
    def tabular_size(self) -> int:
        """``rows * cols`` cells, plus one start row per task with ``n_tasks``."""
        return int(self.codes.size) + self.n_tasks

    def tabular_index(self, obs: jax.Array) -> jax.Array:
        """``int32[...]``: ``col + cols * row``; at an episode's start with ``n_tasks``,
        ``rows * cols + task``."""
        rows, cols = self.codes.shape
        cell = one_hot_index(obs, (cols, rows))
        if not self.n_tasks:
            return cell
        block = obs[..., cols + rows:]
        start = jnp.any(block > 0.5, axis=-1)
        return jnp.where(start, rows * cols + jnp.argmax(block, axis=-1), cell).astype(jnp.int32)

    # ------------------------------------------------------------------- dynamics
    def _obs(self, state: CraftState) -> jax.Array:
        rows, cols = self.codes.shape
        parts = [jnp.arange(cols) == state.col, jnp.arange(rows) == state.row]
        if self.n_tasks:
            parts.append((jnp.arange(self.n_tasks) == state.task) & (state.time == 0))
        return jnp.concatenate(parts).astype(jnp.float32)

    def reset_env(self, key: jax.Array, params: CraftParams) -> tuple[jax.Array, CraftState]:
        task = (jax.random.randint(key, (), 0, self.n_tasks, dtype=jnp.int32) if self.n_tasks
                else jnp.int32(0))
        state = CraftState(row=jnp.int32(self.start[0]), col=jnp.int32(self.start[1]),
                           task=task, last_fluents=jnp.zeros(len(self.fluent_names), bool),
                           time=jnp.int32(0))
        return self._obs(state), state

    def step_env(self, key: jax.Array, state: CraftState, action: jax.Array,
                 params: CraftParams):
        action = jnp.asarray(action, jnp.int32)
        dr = (action == 2).astype(jnp.int32) - (action == 0).astype(jnp.int32)
        dc = (action == 1).astype(jnp.int32) - (action == 3).astype(jnp.int32)
        codes = jnp.asarray(self.codes)
        r2, c2 = state.row + dr, state.col + dc
        wall = codes[r2, c2] < 0
        row, col = jnp.where(wall, state.row, r2), jnp.where(wall, state.col, c2)
        code = codes[row, col]
        present = jnp.asarray([1 + ITEMS.index(it) for it in self.items], jnp.int32)
        fluents = code == present
        if self.n_tasks:
            bits = (state.task + 1) >> jnp.arange(len(TASK_BITS))
            first = state.time == 0
            fluents = jnp.concatenate([fluents, first & (bits % 2 == 1)])
        new = CraftState(row=row, col=col, task=state.task, last_fluents=fluents,
                         time=state.time + 1)
        return (self._obs(new), new, jnp.float32(0.0), jnp.bool_(False),
                {"task": state.task, "bumped": wall})

    def fluents(self, state: CraftState) -> jax.Array:
        """``bool[k]``: the item under the agent after the last transition (and the task bits
        on an episode's first transition)."""
        return state.last_fluents

    def render(self, state: CraftState, params: Any = None, scale: int = 12) -> np.ndarray:
        """``uint8[rows * scale, cols * scale, 3]``: walls, items with their letters, the
        agent as a black square."""
        cells = np.empty(self.codes.shape + (3,), np.uint8)
        cells[:] = R.PALETTE["blank"]
        cells[self.codes < 0] = R.PALETTE["wall"]
        for it, color in ITEM_COLORS.items():
            cells[self.codes == 1 + ITEMS.index(it)] = color
        img = R.paint_grid(cells, scale=scale)
        for (r, c), code in np.ndenumerate(self.codes):
            if code > 0:
                R.draw_text(img, ITEM_TO_CHAR[ITEMS[code - 1]], int(r), int(c), scale)
        R.draw_marker(img, int(state.row), int(state.col), scale, R.PALETTE["agent"])
        return img


@G.structural_factory
def _factory(**overrides: Any) -> tuple[CraftEnv, CraftParams]:
    env = CraftEnv(**overrides)
    return env, env.default_params


register("craft", _factory)


# --------------------------------------------------------------------------------------------
# the tasks' automata
# --------------------------------------------------------------------------------------------


def task_dfas(items: Sequence[str], names: Sequence[str] = TASK_ORDER) -> list[DFA]:
    """The DFAs of tasks ``names`` (compiled, minimal), over the fluents ``items``."""
    from rbil_jax.automata.logic import compile_ltlf

    return [compile_ltlf(TASKS[n].formula, tuple(items)) for n in names]


def multitask_dfa(dfas: Sequence[DFA], items: Sequence[str]) -> DFA:
    """One DFA over ``items + TASK_BITS`` that follows the task an episode draws.

    State 0 reads the first transition's task bits ``t`` (task ``t - 1``) and moves as that
    task's DFA moves from its initial state on the item part of the symbol; states
    ``1 + offset_i + q`` are task ``i``'s states, which read the item part only (the task bits
    are ignored). Accepting: each task's accepting states.

    Args:
      dfas: the tasks' DFAs, each over exactly ``items`` (:func:`task_dfas`); at most
        :data:`MAX_TASKS`.

    Raises:
      ValueError: too many tasks or a DFA over other fluents.
    """
    items = tuple(items)
    if not 1 <= len(dfas) <= MAX_TASKS:
        raise ValueError(f"multitask_dfa takes 1 to {MAX_TASKS} DFAs, got {len(dfas)}")
    for i, d in enumerate(dfas):
        if tuple(d.fluents) != items:
            raise ValueError(f"task DFA {i} is over {d.fluents}, not the items {items}")
    k = len(items)
    sym = np.arange(1 << (k + len(TASK_BITS)))
    item_part, task_part = sym & ((1 << k) - 1), sym >> k
    offsets = np.concatenate([[1], 1 + np.cumsum([d.n_states for d in dfas])])
    trans = np.zeros((int(offsets[-1]), sym.size), np.int64)
    accepting = np.zeros(int(offsets[-1]), bool)
    for i, d in enumerate(dfas):
        t = np.asarray(d.transitions)
        trans[offsets[i]: offsets[i + 1]] = offsets[i] + t[:, item_part]
        accepting[offsets[i]: offsets[i + 1]] = np.asarray(d.accepting)
        start = task_part == i + 1
        trans[0, start] = offsets[i] + t[int(d.initial), item_part[start]]
    unknown = (task_part == 0) | (task_part > len(dfas))
    trans[0, unknown] = 0
    return DFA.create(trans, accepting, 0, items + TASK_BITS)


# --------------------------------------------------------------------------------------------
# optimal policies and their reward per step (host; the normalisation of Toro Icarte et al.)
# --------------------------------------------------------------------------------------------


def cell_model(env: CraftEnv) -> tuple[np.ndarray, np.ndarray]:
    """``(next_cell int64[C, 4], symbol int64[C])`` of the map's cells ``C = rows * cols``
    (index ``col + cols * row``, walls included and never entered): the cell each action leads
    to and the item symbol (``1 << fluent``, 0 for none) a step onto a cell emits."""
    rows, cols = env.codes.shape
    r, c = np.divmod(np.arange(rows * cols), cols)
    nxt = np.empty((rows * cols, 4), np.int64)
    for a, (dr, dc) in enumerate(((-1, 0), (0, 1), (1, 0), (0, -1))):
        r2, c2 = np.clip(r + dr, 0, rows - 1), np.clip(c + dc, 0, cols - 1)
        wall = env.codes[r2, c2] < 0
        nxt[:, a] = np.where(wall, r * cols + c, r2 * cols + c2)
    code = env.codes.reshape(-1)
    symbol = np.zeros(code.size, np.int64)
    for j, it in enumerate(env.items):
        symbol[code == 1 + ITEMS.index(it)] = 1 << j
    return nxt, symbol


def _task_model(env: CraftEnv, dfa: DFA):
    nxt, symbol = cell_model(env)
    trans, acc = np.asarray(dfa.transitions), np.asarray(dfa.accepting)
    q_next = trans[:, symbol[nxt]]  # [Q, C, 4]
    return nxt, q_next, acc


def optimal_policy(env: CraftEnv, dfa: DFA, gamma: float) -> np.ndarray:
    """``int64[Q, C]``: an optimal action per (DFA state, cell) by value iteration with reward 1
    on entering acceptance (which ends the episode), as his ``value_iteration`` (ties: the
    largest action index, as his ``max((x, i) ...)``); iterated until the values stop
    changing."""
    nxt, q_next, acc = _task_model(env, dfa)
    v = np.zeros((dfa.n_states, nxt.shape[0]))
    for _ in range(100_000):
        q_val = np.where(acc[q_next], 1.0, gamma * v[q_next, nxt[None]])
        new = np.where(acc[:, None], 0.0, q_val.max(axis=-1))
        if np.array_equal(new, v):
            break
        v = new
    return 3 - np.argmax(q_val[..., ::-1], axis=-1)


def reward_per_step(env: CraftEnv, dfa: DFA, policy: np.ndarray, epsilon: float,
                    horizon: int) -> float:
    """The expected reward per step ``E[r / l]`` of an episode (reward 1 when the task is
    done, 0 when it is cut off at ``horizon`` steps) of ``policy`` with a uniformly random
    action instead with probability ``epsilon``, from the start cell and the DFA's initial
    state: exact, by carrying the state distribution forward step by step (his
    ``test_optimal_policies`` estimates it from 10^6 episodes)."""
    nxt, q_next, acc = _task_model(env, dfa)
    n_q, n_c = dfa.n_states, nxt.shape[0]
    rows, cols = env.codes.shape
    p = np.zeros(n_q * n_c)
    p[int(dfa.initial) * n_c + env.start[0] * cols + env.start[1]] = 1.0
    q_idx = np.repeat(np.arange(n_q), n_c)
    c_idx = np.tile(np.arange(n_c), n_q)
    total = 0.0
    for t in range(1, horizon + 1):
        new, done = np.zeros_like(p), 0.0
        for a in range(4):
            w = p * (epsilon / 4 + (1 - epsilon) * (policy.reshape(-1) == a))
            q2, c2 = q_next[q_idx, c_idx, a], nxt[c_idx, a]
            end = acc[q2]
            done += w[end].sum()
            new += np.bincount((q2 * n_c + c2)[~end], w[~end], minlength=p.size)
        total += done / t
        p = new
    return float(total)

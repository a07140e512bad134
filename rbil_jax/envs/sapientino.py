"""Sapientino: a robot on a grid of coloured cells BEEPs on colours in the task's order.

A pure-JAX port of the grid game of gym-sapientino (Favorito, Iocchi; the game of the ICAPS
2020 Restraining Bolts paper), with the paper's defaults:

- a 7 x 5 grid (columns x rows) of 21 coloured cells, 3 each of red, green, blue, pink,
  brown, gray and purple, the others blank (:data:`DEFAULT_MAP`, gym-sapientino's default map);
- the robot starts at ``(x, y) = (3, 2)`` facing north; the horizon is 50 steps;
- rewards: -1 on bumping the border, -1 on a duplicate beep on the same cell, -0.01 per step;
  the env never terminates (it is truncated at the horizon); the bolt terminates episodes.

**Coordinates.** ``x`` is the column (0 at the left), ``y`` the row (0 at the top, as the rows of
the ASCII map are written); north is ``y - 1``. Headings: 0 north, 1 east, 2 south, 3 west.

**Variants.** ``sapientino-omni`` (variant A): actions LEFT, UP, RIGHT, DOWN, BEEP, NOP, features
one-hot ``x`` and ``y``. ``sapientino-diff`` (variant B): actions TURN_LEFT, FORWARD,
TURN_RIGHT, BACKWARD, BEEP, NOP, features one-hot ``x``, ``y`` and heading.

**Fluents.** The task colours in order (default ``red, green, blue``), then ``bad_beep``: a
BEEP on a cell of a task colour makes that colour's fluent true, a BEEP on a blank cell makes
``bad_beep`` true, a BEEP on any other colour makes none true (nor do moves).

The number and names of task colours are params (static): ``make("sapientino-omni",
n_colors=4)`` uses red, green, blue, pink; ``make(..., n_colors=3, task_colors=("blue",
"red", "gray"))`` any 3 to 7 distinct colours of the map. The registered factories are
structural (:func:`rbil_jax.envs.base.structural_factory`): ``make`` passes the overrides to
the constructor, ``SapientinoEnv("omni", n_colors=4)``, which validates them and builds an env
whose ``fluent_names`` and ``default_params`` follow them. The fluent *values* always follow
the params given to ``step`` (they live in the state).
"""

from __future__ import annotations

import functools
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from rbil_jax.envs import grid as G
from rbil_jax.envs import render as R
from rbil_jax.envs.base import Discrete, Task, register

# --------------------------------------------------------------------------------------------
# map
# --------------------------------------------------------------------------------------------

#: gym-sapientino's default map: one line per row (top row first), ``|`` ends a row.
DEFAULT_MAP = "P bB g |\n bp G r|\nG   pg |\n rpG PB|\nrP Bg b|"

#: all colour names, by colour id (0 is blank)
COLORS: tuple[str, ...] = (
    "blank", "red", "green", "blue", "pink", "brown", "gray", "purple", "yellow", "orange",
)
#: map characters (gym-sapientino's): ' ' blank, r red, g green, b blue, p pink, B brown,
#: G gray, P purple, y yellow, o orange
CHAR_TO_COLOR: dict[str, str] = {
    " ": "blank", "r": "red", "g": "green", "b": "blue", "p": "pink", "B": "brown",
    "G": "gray", "P": "purple", "y": "yellow", "o": "orange",
}
#: default order of task colours (``n_colors=k`` takes the first k)
TASK_COLOR_ORDER: tuple[str, ...] = ("red", "green", "blue", "pink", "brown", "gray", "purple")

MIN_COLORS, MAX_COLORS = 3, 7


@functools.lru_cache(maxsize=64)
def parse_map(grid_map: str) -> np.ndarray:
    """Parse an ASCII map into ``int32[rows, cols]`` colour ids (index into :data:`COLORS`).

    One line per row, top row first; ``|`` characters are ignored (use them to keep trailing
    blanks visible); blank lines at the ends are dropped.

    Raises:
      ValueError: unknown character, ragged rows or an empty map.
    """
    lines = G.map_lines(grid_map, "Sapientino")
    ids = np.zeros((len(lines), len(lines[0])), np.int32)
    for r, c, ch in G.iter_cells(lines, "Sapientino"):
        if ch not in CHAR_TO_COLOR:
            raise G.unknown_char_error("Sapientino", ch, r, c, str(sorted(CHAR_TO_COLOR)))
        ids[r, c] = COLORS.index(CHAR_TO_COLOR[ch])
    ids.setflags(write=False)
    return ids


def map_to_ascii(grid: np.ndarray) -> str:
    """Inverse of :func:`parse_map` (rows end with ``|``)."""
    inv = {v: k for k, v in CHAR_TO_COLOR.items()}
    return "\n".join("".join(inv[COLORS[int(c)]] for c in row) + "|" for row in np.asarray(grid))


def paint_map(grid: np.ndarray, beeped: Any, scale: int) -> np.ndarray:
    """``uint8[rows * scale, cols * scale, 3]``: the cells of ``grid`` (``int32[rows, cols]``
    colour ids) in their palette colours, the cells of ``beeped`` (``bool[rows * cols]``,
    row-major) marked by a white dot."""
    rows, cols = grid.shape
    cells = np.array([[R.PALETTE[COLORS[int(c)]] for c in row] for row in grid], np.uint8)
    img = R.paint_grid(cells, scale=scale)
    marked = np.asarray(beeped).reshape(rows, cols)
    for r, c in zip(*np.nonzero(marked), strict=True):
        R.draw_dot(img, int(r), int(c), scale, (255, 255, 255))
    return img


# --------------------------------------------------------------------------------------------
# state, params
# --------------------------------------------------------------------------------------------


@struct.dataclass
class SapientinoState:
    """Env state (all ``int32[]`` unless noted).

    Attributes:
      x, y: the robot's cell (column, row).
      heading: 0 north, 1 east, 2 south, 3 west (constant in the omni variant).
      beeped: ``bool[rows * cols]``, cells beeped so far this episode (row-major).
      last_fluents: ``bool[n_colors + 1]``, fluents of the transition that led here.
      time: steps taken in the episode.
    """

    x: jax.Array
    y: jax.Array
    heading: jax.Array
    beeped: jax.Array
    last_fluents: jax.Array
    time: jax.Array


@struct.dataclass
class SapientinoParams:
    """Game parameters; ``grid_map``, ``n_colors`` and ``task_colors`` are static.

    Attributes:
      max_steps_in_episode: horizon (truncation).
      reward_outside_grid: reward for bumping the border (per axis).
      reward_duplicate_beep: reward for beeping a cell already beeped this episode.
      reward_per_step: added on every step.
      start_x, start_y, start_heading: the robot's initial pose.
      grid_map: ASCII map (see :func:`parse_map`).
      n_colors: number of task colours (3 to 7).
      task_colors: their names in task order; empty means the first ``n_colors`` of
        :data:`TASK_COLOR_ORDER`.
    """

    max_steps_in_episode: int = 50
    reward_outside_grid: float = -1.0
    reward_duplicate_beep: float = -1.0
    reward_per_step: float = -0.01
    start_x: int = 3
    start_y: int = 2
    start_heading: int = 0
    grid_map: str = struct.field(pytree_node=False, default=DEFAULT_MAP)
    n_colors: int = struct.field(pytree_node=False, default=3)
    task_colors: tuple[str, ...] = struct.field(pytree_node=False, default=())


def resolved_task_colors(params: SapientinoParams) -> tuple[str, ...]:
    """The task colours of ``params`` (``task_colors`` or the default order)."""
    if params.task_colors:
        return tuple(params.task_colors)
    return TASK_COLOR_ORDER[: int(params.n_colors)]


def fluent_names_for(params: SapientinoParams) -> tuple[str, ...]:
    """``task colours + ("bad_beep",)``."""
    return resolved_task_colors(params) + ("bad_beep",)


@functools.lru_cache(maxsize=64)
def _cell_fluent(grid_map: str, colors: tuple[str, ...]) -> np.ndarray:
    """``int32[rows * cols]``: the fluent index a BEEP on each cell makes true (row-major):
    ``i`` for task colour ``colors[i]``, ``len(colors)`` (``bad_beep``) for blank, -1 for
    other colours."""
    grid = parse_map(grid_map).reshape(-1)
    table = np.full(len(COLORS), -1, np.int32)
    table[COLORS.index("blank")] = len(colors)
    for i, c in enumerate(colors):
        table[COLORS.index(c)] = i
    out = table[grid]
    out.setflags(write=False)
    return out


# --------------------------------------------------------------------------------------------
# tasks
# --------------------------------------------------------------------------------------------


def sequence_task(colors: tuple[str, ...], name: str | None = None) -> Task:
    """The paper's task generalised to ``colors``: beep them in order, with no bad beep and no
    task colour beeped in between (LDLf)."""
    colors = tuple(colors)
    fluents = colors + ("bad_beep",)
    idle = "(" + " & ".join("!" + f for f in ("bad_beep",) + colors) + ")*"
    formula = "<" + f"{idle}; " + f"; {idle}; ".join(colors) + ">tt"
    overrides: dict[str, Any] = {}
    if colors != TASK_COLOR_ORDER[:3]:  # the env's default colours
        overrides = {"n_colors": len(colors)}
        if colors != TASK_COLOR_ORDER[: len(colors)]:
            overrides["task_colors"] = colors
    return Task(
        name=name or "seq_" + "_".join(colors),
        formula=formula,
        logic="ldlf",
        fluents=fluents,
        description=f"beep {', '.join(colors)} in this order, no bad beep nor other task "
        "colour in between",
        env_overrides=overrides,
    )


TASKS: dict[str, Task] = {"rgb": sequence_task(("red", "green", "blue"), "rgb")}
for _n in range(4, MAX_COLORS + 1):
    TASKS[f"seq{_n}"] = sequence_task(TASK_COLOR_ORDER[:_n], f"seq{_n}")
DEFAULT_TASK = "rgb"


# --------------------------------------------------------------------------------------------
# the environment
# --------------------------------------------------------------------------------------------

OMNI_ACTIONS = ("LEFT", "UP", "RIGHT", "DOWN", "BEEP", "NOP")
DIFF_ACTIONS = ("TURN_LEFT", "FORWARD", "TURN_RIGHT", "BACKWARD", "BEEP", "NOP")
BEEP = 4


#: ``(dx, dy)`` of one step forward with a heading (shared with the other grid games)
heading_delta = G.heading_delta


class SapientinoEnv(G.GridEnv):
    """Sapientino, variant ``"omni"`` (A) or ``"diff"`` (B); see the module docstring.

    Observations are ``float32[cols + rows]`` (omni) or ``float32[cols + rows + 4]`` (diff):
    one-hot ``x``, one-hot ``y`` (and one-hot heading).
    """

    GAME = "Sapientino"
    VARIANTS = ("omni", "diff")
    PARAMS = SapientinoParams

    def __init__(self, variant: str = "omni", **param_overrides: Any):
        super().__init__(variant, **param_overrides)
        self.fluent_names = fluent_names_for(self.default_params)

    # ------------------------------------------------------------------- configuration
    @property
    def action_names(self) -> tuple[str, ...]:
        return OMNI_ACTIONS if self.variant == "omni" else DIFF_ACTIONS

    def validate_params(self, params: SapientinoParams) -> None:
        """Check ``params`` (the constructor and ``make`` call it).

        Raises:
          ValueError: bad map, colour count or names, start pose, horizon.
        """
        grid = parse_map(params.grid_map)
        rows, cols = grid.shape
        n = params.n_colors
        if not isinstance(n, int | np.integer) or not MIN_COLORS <= int(n) <= MAX_COLORS:
            raise ValueError(
                f"n_colors must be an int in [{MIN_COLORS}, {MAX_COLORS}], got {n!r}"
            )
        colors = resolved_task_colors(params)
        if len(colors) != int(n):
            raise ValueError(
                f"task_colors {colors} has {len(colors)} colours but n_colors={n}; pass "
                f"n_colors=len(task_colors)"
            )
        valid = [c for c in COLORS if c != "blank"]
        for c in colors:
            if c not in valid:
                raise ValueError(f"unknown task colour {c!r}; valid: {valid}")
        if len(set(colors)) != len(colors):
            raise ValueError(f"task colours must be distinct, got {colors}")
        present = {COLORS[int(i)] for i in np.unique(grid)}
        missing = [c for c in colors if c not in present]
        if missing:
            raise ValueError(
                f"task colour(s) {missing} do not appear in the map; present: "
                f"{sorted(present - {'blank'})}"
            )
        G.validate_pose_and_horizon(params, rows, cols)

    # ------------------------------------------------------------------- spaces
    def action_space(self, params: SapientinoParams | None = None) -> Discrete:
        return Discrete(6)

    def grid_shape(self, params: SapientinoParams) -> tuple[int, int]:
        """``(rows, cols)`` of the map of ``params``."""
        return parse_map(params.grid_map).shape

    # ------------------------------------------------------------------- dynamics
    def reset_env(
        self, key: jax.Array, params: SapientinoParams
    ) -> tuple[jax.Array, SapientinoState]:
        rows, cols = parse_map(params.grid_map).shape
        k = int(params.n_colors) + 1
        x, y, heading = G.start_pose(params)
        state = SapientinoState(
            x=x, y=y, heading=heading,
            beeped=jnp.zeros((rows * cols,), bool),
            last_fluents=jnp.zeros((k,), bool),
            time=jnp.zeros((), jnp.int32),
        )
        return self.get_obs(state, params), state

    def step_env(
        self, key: jax.Array, state: SapientinoState, action: jax.Array, params: SapientinoParams
    ) -> tuple[jax.Array, SapientinoState, jax.Array, jax.Array, dict[str, Any]]:
        grid = parse_map(params.grid_map)
        rows, cols = grid.shape
        action = jnp.asarray(action, jnp.int32)
        # the dynamics are comparisons and one gather, no per-action tables (cheap under vmap)
        if self.variant == "omni":  # LEFT, UP, RIGHT, DOWN, BEEP, NOP
            heading = state.heading
            nx, ny, out_x, out_y = G.omni_move(state.x, state.y, action, rows, cols)
        else:  # TURN_LEFT, FORWARD, TURN_RIGHT, BACKWARD, BEEP, NOP
            nx, ny, heading, out_x, out_y = G.diff_drive_move(
                state.x, state.y, state.heading, action, rows, cols
            )

        is_beep = action == BEEP
        cell = ny * cols + nx
        beeped, duplicate = G.beep_cell(state.beeped, cell, is_beep)
        colors = resolved_task_colors(params)
        column = jnp.asarray(_cell_fluent(params.grid_map, colors))[cell]
        fluents = G.one_hot_fluent(is_beep, column, len(colors) + 1)

        reward = (
            params.reward_outside_grid * G.bump_count(out_x, out_y)
            + params.reward_duplicate_beep * duplicate.astype(jnp.float32)
            + params.reward_per_step
        ).astype(jnp.float32)
        new_state = SapientinoState(
            x=nx, y=ny, heading=heading, beeped=beeped, last_fluents=fluents,
            time=state.time + 1,
        )
        info = {"bumped": out_x | out_y, "duplicate_beep": duplicate}
        return self.get_obs(new_state, params), new_state, reward, jnp.zeros((), bool), info

    def fluents(self, state: SapientinoState) -> jax.Array:
        """``bool[n_colors + 1]``: the task colours beeped by the last transition, then
        ``bad_beep``."""
        return state.last_fluents

    # ------------------------------------------------------------------- picture
    def render(self, state: SapientinoState, params: SapientinoParams | None = None,
               scale: int = 32) -> np.ndarray:
        """``uint8[rows * scale, cols * scale, 3]``: coloured cells, beeped cells marked by a
        white dot, the robot as a black square (with a heading notch in the diff variant)."""
        params = self.default_params if params is None else params
        img = paint_map(parse_map(params.grid_map), state.beeped, scale)
        heading = int(state.heading) if self.variant == "diff" else None
        R.draw_marker(img, int(state.y), int(state.x), scale, R.PALETTE["agent"], heading)
        return img


register("sapientino-omni", G.variant_factory(SapientinoEnv, "omni"))
register("sapientino-diff", G.variant_factory(SapientinoEnv, "diff"))

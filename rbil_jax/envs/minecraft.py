"""Minecraft (craft world): a robot GETs resources and USEs tools in the order of a recipe.

A pure-JAX port of gym-minecraft-pygame (Iocchi; the Minecraft game of the ICAPS 2020
Restraining Bolts paper), with its defaults:

- a 10 x 10 grid with wood (1, 1), grass (4, 3), iron (5, 5), toolshed (2, 4), workbench
  (6, 3), factory (4, 7) (:data:`MAPS` ``"default"``); start (3, 2) facing north; horizon 100;
- rewards: -1 for a GET on a cell that is not a resource or a USE on a cell that is not a tool,
  -1 on bumping the border, -0.01 per step; the env never terminates (truncated at the horizon).

``map="craft"`` is a 12 x 12 map with the same six items plus **gold** and **gem**, for the
``get_gold`` and ``get_gem`` tasks of Icarte et al. (2018). ``map`` may also be an ASCII map
(see :func:`parse_map`).

**Coordinates.** ``x`` is the column (0 at the left), ``y`` the row (0 at the top, as the ASCII
map is written); north is ``y - 1``. (gym-minecraft-pygame drew ``y`` upwards, so our pictures
are its pictures mirrored top-bottom; the dynamics are the same.) Headings: 0 north, 1 east,
2 south, 3 west.

**Variants.** ``minecraft-teleport`` (variant A): NOP, ``GOTO_<item>`` for each item of the map
(in :data:`ITEMS` order), GET, USE; features one-hot ``x``, ``y``. ``minecraft-diff``
(variant B): NOP, TURN_LEFT, FORWARD, TURN_RIGHT, BACKWARD, GET, USE; features one-hot ``x``,
``y``, heading.

**Fluents.** The items of the map in :data:`ITEMS` order (``wood, grass, iron, toolshed,
workbench, factory`` on the default map, plus ``gold, gem`` on the craft map): an item's fluent
is true when GET is done on it (resources: wood, grass, iron, gold, gem) or USE on it (tools:
toolshed, workbench, factory). As for Sapientino, ``make`` passes the overrides to the
constructor (a structural factory), so the env's ``fluent_names``, ``default_params`` and
action space follow the map.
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
# items and maps
# --------------------------------------------------------------------------------------------

#: item names by item id - 1 (id 0 is an empty cell)
ITEMS: tuple[str, ...] = (
    "wood", "grass", "iron", "toolshed", "workbench", "factory", "gold", "gem",
)
RESOURCES = frozenset({"wood", "grass", "iron", "gold", "gem"})
TOOLS = frozenset({"toolshed", "workbench", "factory"})
#: map characters: '.' (or ' ') empty, w wood, g grass, i iron, t toolshed, b workbench,
#: f factory, G gold, E gem
CHAR_TO_ITEM: dict[str, str] = {
    "w": "wood", "g": "grass", "i": "iron", "t": "toolshed", "b": "workbench", "f": "factory",
    "G": "gold", "E": "gem",
}
ITEM_TO_CHAR = {v: k for k, v in CHAR_TO_ITEM.items()}
ITEM_COLORS: dict[str, tuple[int, int, int]] = {
    "wood": (150, 100, 45),
    "grass": (70, 200, 70),
    "iron": (165, 165, 175),
    "toolshed": (95, 65, 20),
    "workbench": (20, 105, 40),
    "factory": (85, 85, 95),
    "gold": (235, 200, 40),
    "gem": (40, 200, 215),
}


def _ascii(width: int, height: int, items: dict[str, tuple[int, int]]) -> str:
    rows = [["."] * width for _ in range(height)]
    for item, (x, y) in items.items():
        rows[y][x] = ITEM_TO_CHAR[item]
    return "\n".join("".join(r) for r in rows)


_DEFAULT_ITEMS = {
    "wood": (1, 1), "grass": (4, 3), "iron": (5, 5),
    "toolshed": (2, 4), "workbench": (6, 3), "factory": (4, 7),
}
#: named maps: ``"default"`` (the original 10 x 10) and ``"craft"`` (12 x 12, with gold, gem)
MAPS: dict[str, str] = {
    "default": _ascii(10, 10, _DEFAULT_ITEMS),
    "craft": _ascii(12, 12, {**_DEFAULT_ITEMS, "gold": (10, 10), "gem": (10, 1)}),
}


@functools.lru_cache(maxsize=64)
def parse_map(grid_map: str) -> np.ndarray:
    """``int32[rows, cols]`` item ids (0 empty, ``1 + ITEMS.index(item)``) of a named map
    (:data:`MAPS`) or an ASCII map (one line per row, top row first, ``|`` ignored; see
    :data:`CHAR_TO_ITEM`; each item at most once).

    Raises:
      ValueError: unknown map name or character, ragged rows, a repeated item, no item.
    """
    text = MAPS.get(grid_map, grid_map)
    if "\n" not in text and grid_map not in MAPS:
        raise ValueError(
            f"unknown Minecraft map {grid_map!r}; valid names: {sorted(MAPS)} (or an ASCII map "
            "with one line per row)"
        )
    lines = G.map_lines(text, "Minecraft", drop_inner_blank=True)
    ids = np.zeros((len(lines), len(lines[0])), np.int32)
    seen: set[str] = set()
    for r, c, ch in G.iter_cells(lines, "Minecraft"):
        if ch in ". ":
            continue
        if ch not in CHAR_TO_ITEM:
            raise G.unknown_char_error(
                "Minecraft", ch, r, c, f"'.', ' ', {sorted(CHAR_TO_ITEM)}"
            )
        item = CHAR_TO_ITEM[ch]
        if item in seen:
            raise ValueError(f"item {item!r} appears more than once in the Minecraft map")
        seen.add(item)
        ids[r, c] = 1 + ITEMS.index(item)
    if not seen:
        raise ValueError("Minecraft map has no item")
    ids.setflags(write=False)
    return ids


def map_items(grid_map: str) -> tuple[str, ...]:
    """The items of a map, in :data:`ITEMS` order (= the env's fluent names)."""
    present = set(np.unique(parse_map(grid_map)).tolist()) - {0}
    return tuple(ITEMS[i - 1] for i in sorted(present))


@functools.lru_cache(maxsize=64)
def _tables(grid_map: str) -> dict[str, np.ndarray]:
    """Static tables of a map.

    ``cell_code``: int32[rows * cols], per cell (row-major) ``kind * 16 + column + 1`` with
    ``kind`` 0 empty, 1 resource, 2 tool and ``column`` the item's fluent index (-1 if empty);
    ``goto_cell``: int32[k], the cell of each of the map's items (the teleport targets).
    """
    grid = parse_map(grid_map)
    items = map_items(grid_map)
    code = np.zeros(grid.size, np.int32)
    goto = np.zeros(len(items), np.int32)
    for cell, iid in enumerate(grid.reshape(-1)):
        if iid:
            it = ITEMS[iid - 1]
            kind = 1 if it in RESOURCES else 2
            code[cell] = kind * 16 + items.index(it) + 1
            goto[items.index(it)] = cell
    out = {"cell_code": code, "goto_cell": goto}
    for v in out.values():
        v.setflags(write=False)
    return out


# --------------------------------------------------------------------------------------------
# state, params
# --------------------------------------------------------------------------------------------


@struct.dataclass
class MinecraftState:
    """Env state (all ``int32[]`` unless noted).

    Attributes:
      x, y: the robot's cell (column, row).
      heading: 0 north, 1 east, 2 south, 3 west (constant in the teleport variant).
      last_fluents: ``bool[k]``, fluents (the map's items) of the transition that led here.
      time: steps taken in the episode.
    """

    x: jax.Array
    y: jax.Array
    heading: jax.Array
    last_fluents: jax.Array
    time: jax.Array


@struct.dataclass
class MinecraftParams:
    """Game parameters; ``map`` is static.

    Attributes:
      max_steps_in_episode: horizon (truncation).
      reward_outside_grid: reward for bumping the border.
      reward_bad_get: reward for GET on a cell without a resource.
      reward_bad_use: reward for USE on a cell without a tool.
      reward_per_step: added on every step.
      start_x, start_y, start_heading: the robot's initial pose.
      map: a name of :data:`MAPS` or an ASCII map.
    """

    max_steps_in_episode: int = 100
    reward_outside_grid: float = -1.0
    reward_bad_get: float = -1.0
    reward_bad_use: float = -1.0
    reward_per_step: float = -0.01
    start_x: int = 3
    start_y: int = 2
    start_heading: int = 0
    map: str = struct.field(pytree_node=False, default="default")


# --------------------------------------------------------------------------------------------
# tasks (Icarte, Klassen, Valenzano, McIlraith 2018, craft domain; any-order sub-goals)
# --------------------------------------------------------------------------------------------

_BASE = ITEMS[:6]
_CRAFT = ITEMS

_TASK_SPECS: dict[str, tuple[str, tuple[str, ...], str]] = {
    "make_plank": ("F(wood & F(toolshed))", _BASE, "get wood, then use the toolshed"),
    "make_stick": ("F(wood & F(workbench))", _BASE, "get wood, then use the workbench"),
    "make_cloth": ("F(grass & F(factory))", _BASE, "get grass, then use the factory"),
    "make_rope": ("F(grass & F(toolshed))", _BASE, "get grass, then use the toolshed"),
    "make_bridge": (
        "F(iron & F(factory)) & F(wood & F(factory))", _BASE,
        "get iron and wood (either order), then use the factory",
    ),
    "make_bed": (
        "F(wood & F(toolshed & F(workbench))) & F(grass & F(workbench))", _BASE,
        "get wood then use the toolshed (a plank), and get grass (any time before), "
        "then use the workbench",
    ),
    "make_axe": (
        "F(wood & F(workbench & F(toolshed))) & F(iron & F(toolshed))", _BASE,
        "get wood then use the workbench (a stick), and get iron (any time before), "
        "then use the toolshed",
    ),
    "make_shears": (
        "F(wood & F(workbench)) & F(iron & F(workbench))", _BASE,
        "get wood and iron (either order), then use the workbench",
    ),
    "get_gold": (
        "F(iron & F(factory & F(gold))) & F(wood & F(factory & F(gold)))", _CRAFT,
        "make a bridge (iron and wood in either order, then the factory), then get gold "
        "(map='craft')",
    ),
    "get_gem": (
        "F(wood & F(workbench & F(toolshed & F(gem)))) & F(iron & F(toolshed & F(gem)))",
        _CRAFT,
        "make an axe (wood then workbench, and iron, then the toolshed), then get the gem "
        "(map='craft')",
    ),
}

#: the map each task is meant for (its ``fluents`` are that map's items)
TASK_MAPS: dict[str, str] = {
    name: ("craft" if fl == _CRAFT else "default") for name, (_, fl, _) in _TASK_SPECS.items()
}
TASKS: dict[str, Task] = {
    name: Task(name=name, formula=f, logic="ltlf", fluents=fl, description=d,
               env_overrides={} if TASK_MAPS[name] == "default" else {"map": TASK_MAPS[name]})
    for name, (f, fl, d) in _TASK_SPECS.items()
}
DEFAULT_TASK = "make_bridge"


# --------------------------------------------------------------------------------------------
# the environment
# --------------------------------------------------------------------------------------------

DIFF_ACTIONS = ("NOP", "TURN_LEFT", "FORWARD", "TURN_RIGHT", "BACKWARD", "GET", "USE")


class MinecraftEnv(G.GridEnv):
    """Minecraft, variant ``"teleport"`` (A) or ``"diff"`` (B); see the module docstring.

    Observations are ``float32[cols + rows]`` (teleport) or ``float32[cols + rows + 4]``
    (diff): one-hot ``x``, one-hot ``y`` (and one-hot heading).
    """

    GAME = "Minecraft"
    VARIANTS = ("teleport", "diff")
    PARAMS = MinecraftParams

    def __init__(self, variant: str = "teleport", **param_overrides: Any):
        super().__init__(variant, **param_overrides)
        self.fluent_names = map_items(self.default_params.map)

    # ------------------------------------------------------------------- configuration
    def action_names(self, params: MinecraftParams | None = None) -> tuple[str, ...]:
        """Names of the actions, by index."""
        params = self.default_params if params is None else params
        if self.variant == "diff":
            return DIFF_ACTIONS
        items = map_items(params.map)
        return ("NOP",) + tuple(f"GOTO_{it.upper()}" for it in items) + ("GET", "USE")

    def validate_params(self, params: MinecraftParams) -> None:
        """Check ``params`` (the constructor and ``make`` call it).

        Raises:
          ValueError: bad map, start pose or horizon.
        """
        if not isinstance(params.map, str):
            raise ValueError(f"map must be a name in {sorted(MAPS)} or an ASCII map string")
        grid = parse_map(params.map)
        rows, cols = grid.shape
        G.validate_pose_and_horizon(params, rows, cols)

    # ------------------------------------------------------------------- spaces
    def action_space(self, params: MinecraftParams | None = None) -> Discrete:
        params = self.default_params if params is None else params
        if self.variant == "diff":
            return Discrete(len(DIFF_ACTIONS))
        return Discrete(len(map_items(params.map)) + 3)

    def grid_shape(self, params: MinecraftParams) -> tuple[int, int]:
        """``(rows, cols)`` of the map of ``params``."""
        return parse_map(params.map).shape

    # ------------------------------------------------------------------- dynamics
    def reset_env(
        self, key: jax.Array, params: MinecraftParams
    ) -> tuple[jax.Array, MinecraftState]:
        k = len(map_items(params.map))
        x, y, heading = G.start_pose(params)
        state = MinecraftState(
            x=x, y=y, heading=heading,
            last_fluents=jnp.zeros((k,), bool),
            time=jnp.zeros((), jnp.int32),
        )
        return self.get_obs(state, params), state

    def step_env(
        self, key: jax.Array, state: MinecraftState, action: jax.Array, params: MinecraftParams
    ) -> tuple[jax.Array, MinecraftState, jax.Array, jax.Array, dict[str, Any]]:
        t = _tables(params.map)
        rows, cols = parse_map(params.map).shape
        k = t["goto_cell"].shape[0]
        action = jnp.asarray(action, jnp.int32)
        # comparisons and at most two gathers per step (cheap under vmap)
        if self.variant == "teleport":  # NOP, GOTO_<item> * k, GET, USE
            get_a, use_a = k + 1, k + 2
            heading = state.heading
            is_goto = (action >= 1) & (action <= k)
            target = jnp.asarray(t["goto_cell"])[jnp.clip(action - 1, 0, k - 1)]
            nx = jnp.where(is_goto, target % cols, state.x)
            ny = jnp.where(is_goto, target // cols, state.y)
            bumped = jnp.zeros((), bool)
            bump_count = jnp.zeros((), jnp.float32)
        else:  # NOP, TURN_LEFT, FORWARD, TURN_RIGHT, BACKWARD, GET, USE
            get_a, use_a = 5, 6
            nx, ny, heading, out_x, out_y = G.diff_drive_move(
                state.x, state.y, state.heading, action, rows, cols, first=1
            )
            bumped = out_x | out_y
            bump_count = G.bump_count(out_x, out_y)

        code = jnp.asarray(t["cell_code"])[ny * cols + nx]
        kind, column = code >> 4, (code & 15) - 1
        is_get, is_use = action == get_a, action == use_a
        good_get = is_get & (kind == 1)
        good_use = is_use & (kind == 2)
        fluents = G.one_hot_fluent(good_get | good_use, column, k)
        bad_get = is_get & ~good_get
        bad_use = is_use & ~good_use
        reward = (
            params.reward_outside_grid * bump_count
            + params.reward_bad_get * bad_get.astype(jnp.float32)
            + params.reward_bad_use * bad_use.astype(jnp.float32)
            + params.reward_per_step
        ).astype(jnp.float32)
        new_state = MinecraftState(
            x=nx, y=ny, heading=heading, last_fluents=fluents, time=state.time + 1
        )
        info = {"bumped": bumped, "bad_action": bad_get | bad_use}
        return self.get_obs(new_state, params), new_state, reward, jnp.zeros((), bool), info

    def fluents(self, state: MinecraftState) -> jax.Array:
        """``bool[k]``: the item got or used by the last transition (the map's items)."""
        return state.last_fluents

    # ------------------------------------------------------------------- picture
    def render(self, state: MinecraftState, params: MinecraftParams | None = None,
               scale: int = 32) -> np.ndarray:
        """``uint8[rows * scale, cols * scale, 3]``: items as coloured cells with their map
        letter, the item got/used by the last step marked with a white dot, the robot as a
        black square (with a heading notch in the diff variant)."""
        params = self.default_params if params is None else params
        grid = parse_map(params.map)
        cells = np.empty(grid.shape + (3,), np.uint8)
        cells[:] = R.PALETTE["blank"]
        for it, col in ITEM_COLORS.items():
            cells[grid == 1 + ITEMS.index(it)] = col
        img = R.paint_grid(cells, scale=scale)
        for (r, c), iid in np.ndenumerate(grid):
            if iid:
                R.draw_text(img, ITEM_TO_CHAR[ITEMS[iid - 1]], int(r), int(c), scale)
        if bool(np.asarray(state.last_fluents).any()):
            R.draw_dot(img, int(state.y), int(state.x), scale, (255, 255, 255))
        heading = int(state.heading) if self.variant == "diff" else None
        R.draw_marker(img, int(state.y), int(state.x), scale, R.PALETTE["agent"], heading)
        return img


register("minecraft-teleport", G.variant_factory(MinecraftEnv, "teleport"))
register("minecraft-diff", G.variant_factory(MinecraftEnv, "diff"))

"""Shared pieces of the grid games (:mod:`~rbil_jax.envs.sapientino`,
:mod:`~rbil_jax.envs.minecraft`, and the cell bookkeeping of
:mod:`~rbil_jax.envs.continuous`).

**Conventions** (both games): ``x`` is the column (0 at the left), ``y`` the row (0 at the top,
as the rows of an ASCII map are written); north is ``y - 1``. Headings: 0 north, 1 east,
2 south, 3 west. Cells are indexed row-major, ``y * cols + x``.

The jnp functions are pure, jittable and vmappable (shapes below are per env; ``[]`` is a
scalar); the host helpers (map text, parameter checks, ``make`` factories) run once per env.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from rbil_jax.envs.base import Box, Environment, one_hot_index, structural_factory

N_HEADINGS = 4


# --------------------------------------------------------------------------------------------
# jnp: features and motion
# --------------------------------------------------------------------------------------------


def as_int(b: jax.Array) -> jax.Array:
    """``b`` (``bool[...]``) as ``int32[...]``."""
    return b.astype(jnp.int32)


def heading_delta(heading: jax.Array) -> tuple[jax.Array, jax.Array]:
    """``(dx, dy)``, two ``int32[]``: one step forward with ``heading`` (0 N, 1 E, 2 S, 3 W)."""
    return as_int(heading == 1) - as_int(heading == 3), as_int(heading == 2) - as_int(heading == 0)


def feature_dim(rows: int, cols: int, with_heading: bool) -> int:
    """Length of :func:`one_hot_features`: ``cols + rows (+ 4)``."""
    return cols + rows + (N_HEADINGS if with_heading else 0)


def one_hot_space(rows: int, cols: int, with_heading: bool) -> Box:
    """The observation space of :func:`one_hot_features`: ``Box(0, 1, (D,), float32)``."""
    return Box(0.0, 1.0, (feature_dim(rows, cols, with_heading),), jnp.float32)


def one_hot_features(
    x: jax.Array, y: jax.Array, heading: jax.Array, rows: int, cols: int, with_heading: bool
) -> jax.Array:
    """``float32[D]``, ``D = cols + rows (+ 4)``: one-hot ``x`` (``int32[]``), one-hot ``y``
    (``int32[]``) and, if ``with_heading``, one-hot ``heading`` (``int32[]``, 0..3)."""
    parts = [jnp.arange(cols) == x, jnp.arange(rows) == y]
    if with_heading:
        parts.append(jnp.arange(N_HEADINGS) == heading)
    return jnp.concatenate(parts).astype(jnp.float32)


def clip_to_grid(
    x: jax.Array, y: jax.Array, rows: int, cols: int
) -> tuple[jax.Array, jax.Array, jax.Array, jax.Array]:
    """Clip a target cell (``int32[]`` each) to the grid: ``(x, y, out_x, out_y)``, the clipped
    ``int32[]`` coordinates and ``bool[]`` whether each axis left the grid (a bump)."""
    out_x = (x < 0) | (x >= cols)
    out_y = (y < 0) | (y >= rows)
    return jnp.clip(x, 0, cols - 1), jnp.clip(y, 0, rows - 1), out_x, out_y


def bump_count(out_x: jax.Array, out_y: jax.Array) -> jax.Array:
    """``float32[]``: the number of bumped axes (0, 1 or 2) of :func:`clip_to_grid`'s flags."""
    return out_x.astype(jnp.float32) + out_y.astype(jnp.float32)


def omni_move(
    x: jax.Array, y: jax.Array, action: jax.Array, rows: int, cols: int, first: int = 0
) -> tuple[jax.Array, jax.Array, jax.Array, jax.Array]:
    """Omnidirectional move: actions ``first .. first + 3`` are LEFT, UP, RIGHT, DOWN (any other
    action stays). ``x, y, action``: ``int32[]``. Returns :func:`clip_to_grid`'s
    ``(x, y, out_x, out_y)``."""
    a = action - first
    dx = as_int(a == 2) - as_int(a == 0)
    dy = as_int(a == 3) - as_int(a == 1)
    return clip_to_grid(x + dx, y + dy, rows, cols)


def diff_drive_move(
    x: jax.Array, y: jax.Array, heading: jax.Array, action: jax.Array, rows: int, cols: int,
    first: int = 0,
) -> tuple[jax.Array, jax.Array, jax.Array, jax.Array, jax.Array]:
    """Differential-drive move: actions ``first .. first + 3`` are TURN_LEFT, FORWARD,
    TURN_RIGHT, BACKWARD (any other action stays). Forward/backward move along the heading
    *before* the step; turning does not move. ``x, y, heading, action``: ``int32[]``.

    Returns:
      ``(x, y, heading, out_x, out_y)``: the clipped cell and new heading (``int32[]``), and the
      ``bool[]`` bump flags of :func:`clip_to_grid`.
    """
    a = action - first
    new_heading = (heading + as_int(a == 2) - as_int(a == 0)) % N_HEADINGS
    sign = as_int(a == 1) - as_int(a == 3)
    hx, hy = heading_delta(heading)
    nx, ny, out_x, out_y = clip_to_grid(x + sign * hx, y + sign * hy, rows, cols)
    return nx, ny, new_heading, out_x, out_y


def one_hot_fluent(active: jax.Array, column: jax.Array, k: int) -> jax.Array:
    """``bool[k]``: fluent ``column`` (``int32[]``; out of range: none) if ``active``
    (``bool[]``), else all false."""
    return active & (jnp.arange(k) == column)


def beep_cell(
    beeped: jax.Array, cell: jax.Array, beep: jax.Array
) -> tuple[jax.Array, jax.Array]:
    """Record a beep on ``cell`` (``int32[]``, row-major) in ``beeped`` (``bool[rows * cols]``)
    if ``beep`` (``bool[]``). Returns ``(beeped', duplicate)``: the updated ``bool[rows *
    cols]`` and ``bool[]`` whether that cell was beeped before (a duplicate beep)."""
    here = jnp.arange(beeped.shape[0]) == cell
    duplicate = beep & jnp.any(beeped & here)
    return beeped | (beep & here), duplicate


# --------------------------------------------------------------------------------------------
# host: maps, parameters, factories
# --------------------------------------------------------------------------------------------


def map_lines(text: str, game: str, drop_inner_blank: bool = False) -> list[str]:
    """The rows of an ASCII map: one line per row, top row first, ``|`` removed; blank lines
    at the ends are dropped (all blank lines if ``drop_inner_blank``). Row lengths are
    checked by :func:`iter_cells`.

    Raises:
      ValueError: an empty map (the message names ``game``).
    """
    lines = text.replace("|", "").split("\n")
    if drop_inner_blank:
        lines = [ln for ln in lines if ln != ""]
    while lines and lines[-1] == "":
        lines.pop()
    while lines and lines[0] == "":
        lines.pop(0)
    if not lines or not lines[0]:
        raise ValueError(f"{game} map is empty")
    return lines


def iter_cells(lines: list[str], game: str) -> Iterator[tuple[int, int, str]]:
    """``(row, column, character)`` of the map rows ``lines``, row by row; each row's length
    is checked against row 0's when the row is reached.

    Raises:
      ValueError: ragged rows (the message names ``game``).
    """
    width = len(lines[0])
    for r, line in enumerate(lines):
        if len(line) != width:
            raise ValueError(
                f"{game} map rows must have the same length: row {r} has {len(line)}, "
                f"row 0 has {width}"
            )
        for c, ch in enumerate(line):
            yield r, c, ch


def unknown_char_error(game: str, ch: str, r: int, c: int, valid: str) -> ValueError:
    """The error for an unknown map character ``ch`` at row ``r``, column ``c``."""
    return ValueError(
        f"unknown {game} map character {ch!r} at row {r}, column {c}; valid: {valid}"
    )


def validate_pose_and_horizon(params: Any, rows: int, cols: int) -> None:
    """Check ``params.start_x, start_y, start_heading`` (in the ``cols x rows`` grid, heading
    0..3) and ``params.max_steps_in_episode`` (>= 1).

    Raises:
      ValueError: naming the bad value and the valid range.
    """
    sx, sy, sh = int(params.start_x), int(params.start_y), int(params.start_heading)
    if not (0 <= sx < cols and 0 <= sy < rows):
        raise ValueError(
            f"start ({sx}, {sy}) is outside the {cols} x {rows} map (x in [0, {cols - 1}], "
            f"y in [0, {rows - 1}])"
        )
    if not 0 <= sh < N_HEADINGS:
        raise ValueError(f"start_heading must be 0..3 (N, E, S, W), got {sh}")
    if int(params.max_steps_in_episode) < 1:
        raise ValueError(
            f"max_steps_in_episode must be >= 1, got {params.max_steps_in_episode}"
        )


def check_overrides(fields: set[str], overrides: dict[str, Any]) -> None:
    """Raise ``ValueError`` naming the keys of ``overrides`` not in ``fields`` (and those)."""
    bad = sorted(set(overrides) - fields)
    if bad:
        raise ValueError(f"unknown parameter(s) {bad}; valid: {sorted(fields)}")


def apply_overrides(params: Any, overrides: dict[str, Any]) -> Any:
    """``params.replace(**overrides)`` (a flax struct dataclass), unknown fields rejected by
    :func:`check_overrides`."""
    if not overrides:
        return params
    check_overrides(set(params.__dataclass_fields__), overrides)
    return params.replace(**overrides)


def start_pose(params: Any) -> tuple[jax.Array, jax.Array, jax.Array]:
    """``(x, y, heading)``, ``int32[]`` each, from ``params.start_x, start_y, start_heading``."""
    return (
        jnp.asarray(params.start_x, jnp.int32),
        jnp.asarray(params.start_y, jnp.int32),
        jnp.asarray(params.start_heading, jnp.int32),
    )


def variant_factory(cls: Callable[..., Any], variant: str) -> Callable[..., Any]:
    """``make``'s structural factory for ``cls(variant, **overrides)``: returns ``(env,
    env.default_params)`` with the overrides applied (validated by the constructor)."""

    @structural_factory
    def factory(**overrides: Any) -> tuple[Any, Any]:
        env = cls(variant, **overrides)
        return env, env.default_params

    return factory


# --------------------------------------------------------------------------------------------
# the shared env skeleton
# --------------------------------------------------------------------------------------------


class GridEnv(Environment):
    """Base of the grid games: a robot at ``state.x, state.y`` (``int32[]``) with
    ``state.heading`` (``int32[]``), observed as :func:`one_hot_features`, the heading
    included in the variant :attr:`HEADING_VARIANT`.

    Subclasses set :attr:`GAME` (``"Sapientino"``: messages; its lower case prefixes
    :attr:`name`), :attr:`VARIANTS` and :attr:`PARAMS` (a flax struct dataclass of the
    defaults), and implement :meth:`validate_params` and :meth:`grid_shape`.

    Raises:
      ValueError: an unknown variant or parameter, or what :meth:`validate_params` rejects.
    """

    GAME: str = ""
    VARIANTS: tuple[str, ...] = ()
    HEADING_VARIANT: str = "diff"
    PARAMS: type = object
    exclusive_fluents = True  # one GET/USE/BEEP event per step

    def __init__(self, variant: str, **param_overrides: Any):
        if variant not in self.VARIANTS:
            valid = " or ".join(repr(v) for v in self.VARIANTS)
            raise ValueError(f"{self.GAME} variant must be {valid}, got {variant!r}")
        self.variant = variant
        params = apply_overrides(self.PARAMS(), param_overrides)
        self.validate_params(params)
        self._default_params = params

    @property
    def name(self) -> str:
        return f"{self.GAME.lower()}-{self.variant}"

    @property
    def default_params(self) -> Any:
        return self._default_params

    def validate_params(self, params: Any) -> None:
        """Check ``params`` (the constructor and ``make`` call it); raise ``ValueError``."""
        raise NotImplementedError

    def grid_shape(self, params: Any) -> tuple[int, int]:
        """``(rows, cols)`` of the map of ``params``."""
        raise NotImplementedError

    def observation_space(self, params: Any = None) -> Box:
        params = self.default_params if params is None else params
        rows, cols = self.grid_shape(params)
        return one_hot_space(rows, cols, self.variant == self.HEADING_VARIANT)

    def _feature_sizes(self) -> tuple[int, ...]:
        rows, cols = self.grid_shape(self.default_params)
        with_heading = self.variant == self.HEADING_VARIANT
        return (cols, rows) + ((N_HEADINGS,) if with_heading else ())

    @property
    def tabular_size(self) -> int:
        """Discrete states of :meth:`tabular_index`: ``cols * rows`` (``* 4`` with heading)."""
        return int(np.prod(self._feature_sizes()))

    def tabular_index(self, obs: jax.Array) -> jax.Array:
        """``int32[...]`` of observations ``[..., D]``: ``x + cols * (y + rows * heading)``
        (no heading term without one), from the one-hot blocks of :meth:`get_obs`."""
        return one_hot_index(obs, self._feature_sizes())

    def get_obs(self, state: Any, params: Any) -> jax.Array:
        """``float32[obs_dim]``: one-hot x, one-hot y (and one-hot heading for diff)."""
        rows, cols = self.grid_shape(params)
        return one_hot_features(
            state.x, state.y, state.heading, rows, cols, self.variant == self.HEADING_VARIANT
        )

"""Grid Breakout, two variants: ``breakout-bullets`` (expert, variant A) and ``breakout-ball``
(learner, variant B).

Geometry and coordinates (all integers, ``int32``):

- the grid is ``W x H`` cells with ``W = cols * brick_width`` and ``H = rows + gap + 2``;
  ``x`` grows left to right (``0..W-1``), ``y`` grows top to bottom (``0..H-1``);
- row ``y = 0`` is empty (the ball can get behind the wall through an emptied column);
- the wall is ``rows x cols`` bricks: brick ``(r, c)`` covers the cells
  ``y = 1 + r``, ``x in [c * brick_width, (c + 1) * brick_width)``; ``r = 0`` is the top row;
  column ``c`` of bricks is the set of bricks ``(., c)``;
- ``gap`` empty rows below the wall, then the paddle row ``y = H - 1``;
- the paddle covers ``x in [paddle, paddle + paddle_width)``, ``paddle in [0, W - paddle_width]``,
  it starts centred (``(W - paddle_width) // 2``) and moves one cell per LEFT / RIGHT.

Defaults: 3 x 3 bricks, ``brick_width = 3``, ``paddle_width = 3``, ``gap = 5``: a 9 x 10 grid.

Fluents (the bolt's sensors) ``c0 .. c{cols-1}``: ``ci`` is true on the transition that removes
the last brick of column ``i`` (an event, not a state). At most one brick is removed per step
in both variants, so at most one fluent is true per step.

Rewards (the original's): ``+brick_reward`` (5) per removed brick, ``+step_reward`` (-0.01)
every step. An episode terminates when all bricks are gone (and, with the ball, when the ball
is lost); it is truncated after ``max_steps_in_episode`` steps.

**Variant A, ``breakout-bullets``.** No ball. Actions ``NOP, LEFT, RIGHT, FIRE``. FIRE, when no
bullet is in flight at the start of the step, launches a bullet from the paddle's centre cell
``x = paddle + paddle_width // 2`` in the paddle row; every step (including the launch step) a
bullet in flight moves up ``bullet_speed`` cells; when it reaches or passes the lowest remaining
brick of its column, that brick is removed and the bullet is gone; above row 0 it is gone too.
FIRE with a bullet in flight does nothing. Observation: the one-hot paddle position,
``float32[W - paddle_width + 1]``.

**Variant B, ``breakout-ball``.** Actions ``NOP, LEFT, RIGHT``. The ball has a position and a
velocity ``dx in {-1, 0, 1}``, ``dy in {-1, 1}``; it starts in the first empty row below the
wall (``y = rows + 1``) at a random ``x``, moving down with a random ``dx = +-1`` (``2 * W``
starts; ``BallParams(random_start=False)``: the original's one start, ``x = W // 2``,
``dx = +1``). Each step the paddle moves first, then the ball, towards the target cell
``(x + dx, y + dy)``:

1. side walls: a target outside ``[0, W)`` flips ``dx`` and the target becomes ``x + dx``;
2. top wall: a target above row 0 makes ``dy = +1`` and the target row ``y + 1``;
3. a brick in the target cell is removed; the ball stays where it is and ``dy`` flips;
4. a target in the paddle row on the paddle: the ball stays, ``dy = -1`` and ``dx`` is set by
   where it hits: the left ``paddle_width // 3`` cells give ``dx = -1``, the right
   ``paddle_width // 3`` cells ``dx = +1``, the middle ones ``dx = 0`` (straight up);
   with the default width 3: left cell, centre cell, right cell;
5. a target in the paddle row off the paddle: the ball moves there and is lost (terminates);
6. otherwise the ball moves to the target.

(The ball moves diagonally through a corner between two bricks, as in MinAtar.) Observation:
``float32[(W - paddle_width + 1) + W + H + 3 + 2 + rows * cols]`` (40 with the defaults), all in
``{0, 1}``: one-hots of the paddle position, ball ``x``, ball ``y``, ``dx + 1`` and
``(dy + 1) // 2``, then the remaining bricks (row-major). One-hot positions make catching the
ball on a chosen paddle cell a near-tabular decision for an MLP, and the bricks tell the learner
how close each column is to empty (which the bolt's state, only telling which column is next,
does not). With the earlier five scaled scalars and no bricks the ball preset reached 0.04
success; with these features, a smaller entropy bonus, 10M steps and 3M of polishing,
0.66-0.76 over 4 seeds (median 0.69): its policies learn the starts whose plans take 77 steps
and few of those that take 98-107. With a count-based novelty bonus and 16M + 4M steps,
0.80-0.94 (median 0.87) at ``novelty_coef = 1``, 0.645-0.924 (median 0.903) at 2 and
0.856-0.935 (median 0.925) at 4 (the preset); seeds that find the long plans solve 16 or 17
of the 17 solvable starts (``benchmarks/ball_seeds.py``, figures in
``benchmarks/RESULTS.md``).

The task (``TASKS``): empty the columns from left to right; see :func:`left_to_right_task`.
"""

from __future__ import annotations

import math
from functools import partial
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from rbil_jax.envs.base import (
    Box,
    Discrete,
    Environment,
    Task,
    one_hot_index,
    register,
    structural_factory,
)
from rbil_jax.envs.render import PALETTE

NOP, LEFT, RIGHT, FIRE = 0, 1, 2, 3

#: valid ranges of the structural parameters (inclusive)
LIMITS: dict[str, tuple[int, int]] = {
    "rows": (1, 8),
    "cols": (1, 10),
    "brick_width": (1, 8),
    "gap": (1, 32),
}
GEOMETRY = ("rows", "cols", "brick_width", "paddle_width", "gap")


# --------------------------------------------------------------------------------------------
# params and states
# --------------------------------------------------------------------------------------------


@struct.dataclass
class BreakoutParams:
    """Params shared by both variants. Geometry fields are static (they fix array shapes).

    Attributes:
      rows, cols: the wall has ``rows x cols`` bricks (1..8 rows, 1..10 columns).
      brick_width: cells per brick (1..8); the grid width is ``cols * brick_width``.
      paddle_width: paddle cells (1..W).
      gap: empty rows between the wall and the paddle row (1..32).
      brick_reward: reward per removed brick.
      step_reward: reward added every step.
      max_steps_in_episode: truncation horizon.
    """

    rows: int = struct.field(pytree_node=False, default=3)
    cols: int = struct.field(pytree_node=False, default=3)
    brick_width: int = struct.field(pytree_node=False, default=3)
    paddle_width: int = struct.field(pytree_node=False, default=3)
    gap: int = struct.field(pytree_node=False, default=5)
    brick_reward: float = 5.0
    step_reward: float = -0.01
    max_steps_in_episode: int = 200

    @property
    def width(self) -> int:
        return self.cols * self.brick_width

    @property
    def height(self) -> int:
        return self.rows + self.gap + 2


@struct.dataclass
class BulletParams(BreakoutParams):
    """Variant A params: adds ``bullet_speed`` (cells per step, >= 1)."""

    bullet_speed: int = 1


@struct.dataclass
class BallParams(BreakoutParams):
    """Variant B params: adds ``random_start``.

    Attributes:
      random_start: ``True`` (the default): the ball starts at a random ``x`` with a random
        ``dx = +-1`` (``2 * W`` starts); ``False``: the original's one fixed start, the centre
        ``x = W // 2`` moving down and right (``dx = +1``), as gym-breakout-pygame's
        deterministic default starts the ball at the window's centre with ``speed_x > 0``.
    """

    random_start: bool = True


@struct.dataclass
class BulletState:
    """Variant A state.

    Attributes:
      paddle: ``int32[]`` leftmost paddle cell.
      bullet_x, bullet_y: ``int32[]`` bullet cell (meaningful when ``bullet_active``).
      bullet_active: ``bool[]`` a bullet is in flight.
      bricks: ``bool[rows, cols]`` remaining bricks.
      events: ``bool[cols]`` fluents of the transition that led here.
      time: ``int32[]`` steps in the episode.
    """

    paddle: jax.Array
    bullet_x: jax.Array
    bullet_y: jax.Array
    bullet_active: jax.Array
    bricks: jax.Array
    events: jax.Array
    time: jax.Array


@struct.dataclass
class BallState:
    """Variant B state.

    Attributes:
      paddle: ``int32[]`` leftmost paddle cell.
      ball_x, ball_y: ``int32[]`` ball cell.
      ball_dx: ``int32[]`` in ``{-1, 0, 1}``; ball_dy: ``int32[]`` in ``{-1, 1}`` (+1 = down).
      bricks: ``bool[rows, cols]`` remaining bricks.
      events: ``bool[cols]`` fluents of the transition that led here.
      time: ``int32[]`` steps in the episode.
    """

    paddle: jax.Array
    ball_x: jax.Array
    ball_y: jax.Array
    ball_dx: jax.Array
    ball_dy: jax.Array
    bricks: jax.Array
    events: jax.Array
    time: jax.Array


# --------------------------------------------------------------------------------------------
# shared pieces
# --------------------------------------------------------------------------------------------


def _check_int(name: str, value: Any, lo: int, hi: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        raise ValueError(f"{name} must be an int in [{lo}, {hi}], got {value!r}")
    if not lo <= int(value) <= hi:
        raise ValueError(f"{name} must be in [{lo}, {hi}], got {value}")
    return int(value)


def _hash_key(key: jax.Array) -> jax.Array:
    """``uint32[]``: the key's bits through an integer hash (murmur3's finaliser).

    The auto-reset runs ``reset_env`` on every step, so drawing the initial ball with
    ``jax.random.randint`` (two threefry blocks) would cost more than the whole ball step; the
    key handed to ``reset_env`` is already a fresh split, and the hash also spreads raw seeds
    (``jax.random.key(0)``, ``key(1)``...) over the starts.
    """
    d = jax.random.key_data(key).reshape(-1).astype(jnp.uint32)
    h = d[0] * jnp.uint32(0x9E3779B1)
    for i in range(1, d.shape[0]):
        h = (h ^ d[i]) * jnp.uint32(0x9E3779B1)
    h = h ^ (h >> 16)
    h = h * jnp.uint32(0x85EBCA6B)
    h = h ^ (h >> 13)
    h = h * jnp.uint32(0xC2B2AE35)
    return h ^ (h >> 16)


class _Breakout(Environment):
    """Shared geometry, validation, fluents and rendering of the two variants."""

    params_cls: type = BreakoutParams
    actions: tuple[str, ...] = ()

    def __init__(
        self, rows: int = 3, cols: int = 3, brick_width: int = 3, paddle_width: int = 3,
        gap: int = 5,
    ):
        self.rows = _check_int("rows", rows, *LIMITS["rows"])
        self.cols = _check_int("cols", cols, *LIMITS["cols"])
        self.brick_width = _check_int("brick_width", brick_width, *LIMITS["brick_width"])
        self.width = self.cols * self.brick_width
        self.paddle_width = _check_int("paddle_width", paddle_width, 1, self.width)
        self.gap = _check_int("gap", gap, *LIMITS["gap"])
        self.height = self.rows + self.gap + 2
        self.fluent_names = tuple(f"c{i}" for i in range(self.cols))
        self.exclusive_fluents = True  # at most one brick (one column) goes per step
        self.once_fluents = True  # a column empties once: bricks never come back

    # equal geometry -> equal env: jitted methods (static self) share their compile cache
    def _key(self) -> tuple:
        return (type(self), self.rows, self.cols, self.brick_width, self.paddle_width, self.gap)

    def __hash__(self) -> int:
        return hash(self._key())

    def __eq__(self, other: object) -> bool:
        return isinstance(other, _Breakout) and self._key() == other._key()

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(rows={self.rows}, cols={self.cols}, "
            f"brick_width={self.brick_width}, paddle_width={self.paddle_width}, gap={self.gap})"
        )

    def default_horizon(self) -> int:
        raise NotImplementedError

    @property
    def default_params(self) -> Any:
        return self.params_cls(
            rows=self.rows, cols=self.cols, brick_width=self.brick_width,
            paddle_width=self.paddle_width, gap=self.gap,
            max_steps_in_episode=self.default_horizon(),
        )

    def validate_params(self, params: Any) -> None:
        """Raise ``ValueError`` if ``params`` does not match this env or is out of range."""
        if not isinstance(params, self.params_cls):
            raise ValueError(
                f"{self.name} needs {self.params_cls.__name__}, got {type(params).__name__}"
            )
        for f in GEOMETRY:
            if getattr(params, f) != getattr(self, f):
                raise ValueError(
                    f"params.{f}={getattr(params, f)} does not match the env's {f}="
                    f"{getattr(self, f)}; build both with make(name, {f}=...)"
                )
        if isinstance(params.max_steps_in_episode, int | np.integer) and (
            params.max_steps_in_episode < 1
        ):
            raise ValueError(
                f"max_steps_in_episode must be >= 1, got {params.max_steps_in_episode}"
            )

    def _check_static(self, params: Any) -> None:
        # static fields are Python values at trace time: a mismatch is a Python error
        if (params.rows, params.cols, params.brick_width, params.paddle_width, params.gap) != (
            self.rows, self.cols, self.brick_width, self.paddle_width, self.gap
        ):
            self.validate_params(params)

    def action_space(self, params: Any = None) -> Discrete:
        return Discrete(len(self.actions))

    def fluents(self, state: Any) -> jax.Array:
        """``bool[cols]``: ``ci`` = column ``i`` became empty on the last transition."""
        return state.events

    def _move_paddle(self, paddle: jax.Array, action: jax.Array) -> jax.Array:
        move = (action == RIGHT).astype(jnp.int32) - (action == LEFT).astype(jnp.int32)
        return jnp.clip(paddle + move, 0, self.width - self.paddle_width)

    def _events(self, before: jax.Array, col_hot: jax.Array, hit: jax.Array) -> jax.Array:
        """``bool[cols]``: the column emptied by a step that removes at most one brick, in the
        ``col_hot`` column when ``hit``: it held exactly that one brick before. The column
        counts are summed row by row (elementwise, so they fuse with the step), not reduced."""
        count = before[0].astype(jnp.int32)
        for row in before[1:]:
            count = count + row.astype(jnp.int32)
        return col_hot & hit & (count == 1)

    def _initial_bricks(self) -> jax.Array:
        return jnp.ones((self.rows, self.cols), dtype=jnp.bool_)

    # ------------------------------------------------------------------ rendering
    def _cells(self, state: Any) -> np.ndarray:
        """``uint8[H, W, 3]`` cell colours: background, bricks coloured by row, paddle."""
        row_colors = ["red", "orange", "yellow", "green", "cyan", "blue", "purple", "pink"]
        cells = np.empty((self.height, self.width, 3), np.uint8)
        cells[:] = PALETTE["black"]
        bricks = np.asarray(state.bricks)
        for r in range(self.rows):
            for c in range(self.cols):
                if bricks[r, c]:
                    x0 = c * self.brick_width
                    cells[1 + r, x0 : x0 + self.brick_width] = PALETTE[row_colors[r % 8]]
        p = int(state.paddle)
        cells[self.height - 1, p : p + self.paddle_width] = PALETTE["gray"]
        return cells

    def _upscale(self, cells: np.ndarray, state: Any, scale: int) -> np.ndarray:
        img = np.repeat(np.repeat(cells, scale, axis=0), scale, axis=1)
        # dark seams between bricks so they read as separate blocks
        bricks = np.asarray(state.bricks)
        for r in range(self.rows):
            for c in range(self.cols):
                if bricks[r, c]:
                    y0, x0 = (1 + r) * scale, c * self.brick_width * scale
                    y1, x1 = y0 + scale, x0 + self.brick_width * scale
                    img[y0, x0:x1] = img[y1 - 1, x0:x1] = (30, 30, 30)
                    img[y0:y1, x0] = img[y0:y1, x1 - 1] = (30, 30, 30)
        return img

    @staticmethod
    def _disc(img: np.ndarray, x: int, y: int, scale: int, color, radius: float) -> None:
        yy, xx = np.mgrid[0:scale, 0:scale]
        c = (scale - 1) / 2
        mask = (yy - c) ** 2 + (xx - c) ** 2 <= (radius * scale) ** 2
        img[y * scale : (y + 1) * scale, x * scale : (x + 1) * scale][mask] = color


# --------------------------------------------------------------------------------------------
# variant A: bullets
# --------------------------------------------------------------------------------------------


class BreakoutBullets(_Breakout):
    """Variant A (``breakout-bullets``): the paddle shoots bullets; see the module docstring."""

    params_cls = BulletParams
    actions = ("NOP", "LEFT", "RIGHT", "FIRE")

    def __init__(self, **geometry: int):
        super().__init__(**geometry)
        # the bullet leaves from the paddle's centre: every column must be reachable
        if self.paddle_width // 2 >= self.brick_width:
            raise ValueError(
                f"paddle_width={self.paddle_width} is too wide for brick_width="
                f"{self.brick_width}: the paddle centre cannot reach the outer columns; "
                f"use paddle_width <= {2 * self.brick_width - 1}"
            )

    @property
    def name(self) -> str:
        return "breakout-bullets"

    def default_horizon(self, bullet_speed: int = 1) -> int:
        # twice the time of a clean sweep: every brick needs a full flight, plus crossing over
        flight = math.ceil((self.height - 1) / bullet_speed)
        return 2 * (self.rows * self.cols * flight + self.width)

    def validate_params(self, params: Any) -> None:
        super().validate_params(params)
        if isinstance(params.bullet_speed, int | np.integer) and params.bullet_speed < 1:
            raise ValueError(f"bullet_speed must be >= 1, got {params.bullet_speed}")

    def observation_space(self, params: Any = None) -> Box:
        return Box(0.0, 1.0, (self.width - self.paddle_width + 1,), jnp.float32)

    @property
    def tabular_size(self) -> int:
        """Discrete states of :meth:`tabular_index`: the paddle positions."""
        return self.width - self.paddle_width + 1

    def tabular_index(self, obs: jax.Array) -> jax.Array:
        """``int32[...]`` of observations ``[..., D]``: the paddle position."""
        return one_hot_index(obs, (self.tabular_size,))

    def get_obs(self, state: BulletState) -> jax.Array:
        """``float32[W - paddle_width + 1]``: one-hot paddle position."""
        n = self.width - self.paddle_width + 1
        return jax.nn.one_hot(state.paddle, n, dtype=jnp.float32)

    def reset_env(self, key: jax.Array, params: BulletParams) -> tuple[jax.Array, BulletState]:
        self._check_static(params)
        zero = jnp.zeros((), jnp.int32)
        state = BulletState(
            paddle=jnp.asarray((self.width - self.paddle_width) // 2, jnp.int32),
            bullet_x=zero,
            bullet_y=zero,
            bullet_active=jnp.zeros((), jnp.bool_),
            bricks=self._initial_bricks(),
            events=jnp.zeros((self.cols,), jnp.bool_),
            time=zero,
        )
        return self.get_obs(state), state

    def step_env(
        self, key: jax.Array, state: BulletState, action: jax.Array, params: BulletParams
    ) -> tuple[jax.Array, BulletState, jax.Array, jax.Array, dict[str, Any]]:
        self._check_static(params)
        action = jnp.asarray(action, jnp.int32)
        # launch (only with no bullet in flight at the start of the step)
        launch = jnp.logical_and(action == FIRE, jnp.logical_not(state.bullet_active))
        active = jnp.logical_or(state.bullet_active, launch)
        bx = jnp.where(launch, state.paddle + self.paddle_width // 2, state.bullet_x)
        by = jnp.where(launch, self.height - 1, state.bullet_y)
        # fly
        by = by - jnp.asarray(params.bullet_speed, jnp.int32)
        col = bx // self.brick_width
        col_hot = jnp.arange(self.cols, dtype=jnp.int32) == col  # bool[cols]
        column = jnp.any(jnp.logical_and(state.bricks, col_hot[None, :]), axis=1)  # bool[rows]
        r_idx = jnp.arange(self.rows, dtype=jnp.int32)
        lowest = jnp.max(jnp.where(column, r_idx, -1))  # -1: empty column
        hit = jnp.logical_and(active, jnp.logical_and(lowest >= 0, by <= 1 + lowest))
        gone = jnp.logical_or(hit, by < 0)
        removed = jnp.logical_and(hit, (r_idx == lowest)[:, None] & col_hot[None, :])
        bricks = jnp.logical_and(state.bricks, jnp.logical_not(removed))
        paddle = self._move_paddle(state.paddle, action)
        new = BulletState(
            paddle=paddle,
            bullet_x=bx,
            bullet_y=jnp.where(active, by, state.bullet_y),
            bullet_active=jnp.logical_and(active, jnp.logical_not(gone)),
            bricks=bricks,
            events=self._events(state.bricks, col_hot, hit),
            time=state.time + 1,
        )
        reward = (
            jnp.asarray(params.brick_reward, jnp.float32) * hit.astype(jnp.float32)
            + jnp.asarray(params.step_reward, jnp.float32)
        )
        terminated = jnp.logical_not(jnp.any(bricks))
        return self.get_obs(new), new, reward, terminated, {}

    def render(self, state: BulletState, params: Any = None, scale: int = 16) -> np.ndarray:
        """``uint8[H*scale, W*scale, 3]``: bricks coloured by row, grey paddle, white bullet."""
        img = self._upscale(self._cells(state), state, scale)
        if bool(state.bullet_active):
            x, y = int(state.bullet_x), int(state.bullet_y)
            w = max(1, scale // 6)
            c0 = x * scale + scale // 2 - w
            img[y * scale + 2 : (y + 1) * scale - 2, c0 : c0 + 2 * w] = PALETTE["white"]
        return img


# --------------------------------------------------------------------------------------------
# variant B: ball
# --------------------------------------------------------------------------------------------


class BreakoutBall(_Breakout):
    """Variant B (``breakout-ball``): the ball game; see the module docstring."""

    params_cls = BallParams
    actions = ("NOP", "LEFT", "RIGHT")

    @property
    def name(self) -> str:
        return "breakout-ball"

    def default_horizon(self) -> int:
        return 64 * self.rows * self.cols

    def validate_params(self, params: Any) -> None:
        super().validate_params(params)
        if not isinstance(params.random_start, bool | np.bool_ | jax.Array):
            raise ValueError(f"random_start must be a bool, got {params.random_start!r}")

    def observation_space(self, params: Any = None) -> Box:
        n = (self.width - self.paddle_width + 1) + self.width + self.height + 5
        return Box(0.0, 1.0, (n + self.rows * self.cols,), jnp.float32)

    def _feature_sizes(self) -> tuple[int, ...]:
        return (self.width - self.paddle_width + 1, self.width, self.height, 3, 2)

    @property
    def tabular_size(self) -> int:
        """Discrete states of :meth:`tabular_index`: paddle x ball x x ball y x dx x dy."""
        return int(np.prod(self._feature_sizes()))

    def tabular_index(self, obs: jax.Array) -> jax.Array:
        """``int32[...]`` of observations ``[..., D]``: the paper's features, paddle, ball
        position and ball direction (``paddle + P * (x + W * (y + H * (dx + 1 + 3 *
        (dy + 1) // 2)))``, ``P = W - paddle_width + 1``); the bricks are left out."""
        return one_hot_index(obs, self._feature_sizes())

    @property
    def markov_size(self) -> int:
        """States of :meth:`markov_index`: :attr:`tabular_size` x ``2 ** (rows * cols)``."""
        return self.tabular_size << (self.rows * self.cols)

    def markov_index(self, obs: jax.Array) -> jax.Array:
        """``int32[...]``: the whole state of observations ``[..., D]``, ``tabular_index *
        2 ** (rows * cols) + bricks`` (brick ``i`` of the row-major wall, bit ``i``); with
        ``time`` left out, the next state depends on nothing else."""
        nb = self.rows * self.cols
        bricks = jnp.asarray(obs[..., -nb:] > 0.5, jnp.int32)
        bits = jnp.sum(bricks << jnp.arange(nb, dtype=jnp.int32), axis=-1)
        return self.tabular_index(obs) * (1 << nb) + bits

    def get_obs(self, state: BallState) -> jax.Array:
        """``float32[(W - paddle_width + 1) + W + H + 5 + rows * cols]`` in ``{0, 1}``: one-hot
        paddle, ball x, ball y, ``dx + 1``, ``(dy + 1) // 2``, then the bricks (row-major)."""
        one_hot = partial(jax.nn.one_hot, dtype=jnp.float32)
        return jnp.concatenate([
            one_hot(state.paddle, self.width - self.paddle_width + 1),
            one_hot(state.ball_x, self.width),
            one_hot(state.ball_y, self.height),
            one_hot(state.ball_dx + 1, 3),
            one_hot((state.ball_dy + 1) // 2, 2),
            state.bricks.reshape(-1).astype(jnp.float32),
        ])

    def reset_env(self, key: jax.Array, params: BallParams) -> tuple[jax.Array, BallState]:
        self._check_static(params)
        u = (_hash_key(key) % jnp.uint32(2 * self.width)).astype(jnp.int32)
        u = jnp.where(params.random_start, u, 2 * (self.width // 2) + 1)
        zero = jnp.zeros((), jnp.int32)
        state = BallState(
            paddle=jnp.asarray((self.width - self.paddle_width) // 2, jnp.int32),
            ball_x=u // 2,
            ball_y=jnp.asarray(self.rows + 1, jnp.int32),
            ball_dx=2 * (u % 2) - 1,
            ball_dy=jnp.ones((), jnp.int32),
            bricks=self._initial_bricks(),
            events=jnp.zeros((self.cols,), jnp.bool_),
            time=zero,
        )
        return self.get_obs(state), state

    def paddle_dx(self, offset: jax.Array) -> jax.Array:
        """``int32``: the ``dx`` after a bounce at ``offset`` cells from the paddle's left end."""
        third = self.paddle_width // 3
        left = (offset < third).astype(jnp.int32)
        right = (offset >= self.paddle_width - third).astype(jnp.int32)
        return right - left

    def step_env(
        self, key: jax.Array, state: BallState, action: jax.Array, params: BallParams
    ) -> tuple[jax.Array, BallState, jax.Array, jax.Array, dict[str, Any]]:
        self._check_static(params)
        action = jnp.asarray(action, jnp.int32)
        w, h = self.width, self.height
        paddle = self._move_paddle(state.paddle, action)
        x, y, dx, dy = state.ball_x, state.ball_y, state.ball_dx, state.ball_dy
        # 1. side walls
        nx = x + dx
        side = jnp.logical_or(nx < 0, nx >= w)
        dx = jnp.where(side, -dx, dx)
        nx = jnp.where(side, x + dx, nx)
        # 2. top wall
        ny = y + dy
        top = ny < 0
        dy = jnp.where(top, 1, dy)
        ny = jnp.where(top, y + 1, ny)
        # 3. brick in the target cell (one-hot masks: no gather, no grid)
        row_hot = jnp.arange(self.rows, dtype=jnp.int32) == ny - 1
        col_hot = jnp.arange(self.cols, dtype=jnp.int32) == nx // self.brick_width
        target = row_hot[:, None] & col_hot[None, :]
        removed = jnp.logical_and(state.bricks, target)
        hit_brick = jnp.any(removed)
        bricks = jnp.logical_and(state.bricks, jnp.logical_not(removed))
        # 4./5. paddle row
        offset = nx - paddle
        at_bottom = ny == h - 1
        on_paddle = at_bottom & (offset >= 0) & (offset < self.paddle_width)
        lost = at_bottom & jnp.logical_not(on_paddle)
        blocked = jnp.logical_or(hit_brick, on_paddle)
        new = BallState(
            paddle=paddle,
            ball_x=jnp.where(blocked, x, nx),
            ball_y=jnp.where(blocked, y, ny),
            ball_dx=jnp.where(on_paddle, self.paddle_dx(offset), dx),
            ball_dy=jnp.where(blocked, -dy, dy),
            bricks=bricks,
            events=self._events(state.bricks, col_hot, hit_brick),
            time=state.time + 1,
        )
        reward = (
            jnp.asarray(params.brick_reward, jnp.float32) * hit_brick.astype(jnp.float32)
            + jnp.asarray(params.step_reward, jnp.float32)
        )
        terminated = jnp.logical_or(lost, jnp.logical_not(jnp.any(bricks)))
        return self.get_obs(new), new, reward, terminated, {}

    def render(self, state: BallState, params: Any = None, scale: int = 16) -> np.ndarray:
        """``uint8[H*scale, W*scale, 3]``: bricks coloured by row, grey paddle, white ball."""
        img = self._upscale(self._cells(state), state, scale)
        self._disc(img, int(state.ball_x), int(state.ball_y), scale, PALETTE["white"], 0.4)
        return img


# --------------------------------------------------------------------------------------------
# registry
# --------------------------------------------------------------------------------------------


def _factory(cls: type[_Breakout], name: str):
    @structural_factory
    def factory(**overrides: Any) -> tuple[_Breakout, Any]:
        fields = set(cls.params_cls.__dataclass_fields__)
        bad = sorted(set(overrides) - fields)
        if bad:
            raise ValueError(f"unknown parameter(s) {bad} for {name!r}; valid: {sorted(fields)}")
        geometry = {k: overrides[k] for k in GEOMETRY if k in overrides}
        env = cls(**geometry)
        rest = {k: v for k, v in overrides.items() if k not in GEOMETRY}
        params = env.default_params
        if cls is BreakoutBullets and "max_steps_in_episode" not in rest:
            speed = rest.get("bullet_speed", 1)
            if isinstance(speed, int | np.integer) and speed >= 1:
                rest["max_steps_in_episode"] = env.default_horizon(int(speed))
        params = params.replace(**rest)
        env.validate_params(params)
        return env, params

    return factory


register("breakout-bullets", _factory(BreakoutBullets, "breakout-bullets"))
register("breakout-ball", _factory(BreakoutBall, "breakout-ball"))


# --------------------------------------------------------------------------------------------
# the task
# --------------------------------------------------------------------------------------------


def left_to_right_formula(cols: int) -> str:
    """LDLf: the columns are emptied in the order ``c0, c1, ..., c{cols-1}``.

    ``<none*; only(c0); none*; only(c1); ...; none*; only(c{cols-1})>tt`` where ``none`` is
    ``!c0 & ... & !c{cols-1}`` and ``only(ci)`` is ``ci`` with every other fluent false.
    Each event is required to be the only fluent of its step and nothing else may happen
    between two events; see ``docs/breakout.md`` for why this is the strict reading.
    """
    cols = _check_int("cols", cols, *LIMITS["cols"])
    names = [f"c{i}" for i in range(cols)]
    none = " & ".join(f"!{n}" for n in names)
    none = f"({none})" if cols > 1 else none

    def only(i: int) -> str:
        lits = [n if j == i else f"!{n}" for j, n in enumerate(names)]
        return f"({' & '.join(lits)})" if cols > 1 else lits[0]

    parts = []
    for i in range(cols):
        parts += [f"{none}*", only(i)]
    return f"<{'; '.join(parts)}>tt"


def left_to_right_task(cols: int = 3, name: str = "left_to_right") -> Task:
    """The Breakout task for ``cols`` columns (fluents ``c0..c{cols-1}``; the env's
    ``cols`` set to match)."""
    return Task(
        name=name,
        formula=left_to_right_formula(cols),
        logic="ldlf",
        fluents=tuple(f"c{i}" for i in range(cols)),
        description=f"remove the {cols} columns of bricks from left to right",
        env_overrides={} if cols == 3 else {"cols": cols},
    )


TASKS: dict[str, Task] = {"left_to_right": left_to_right_task(3),
                          "left_to_right4": left_to_right_task(4, "left_to_right4")}
DEFAULT_TASK = "left_to_right"

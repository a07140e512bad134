"""``sapientino-continuous``: a unicycle robot in the Sapientino plane, as a brax ``Env``.

The heterogeneous learner of the paper's point: it shares no state or action representation with
the grid expert (``sapientino-omni``), only the bolt's fluents. Pure jnp, no physics engine.

**Plane and cells.** The map (a :mod:`rbil_jax.envs.sapientino` ASCII map, default
:data:`~rbil_jax.envs.sapientino.DEFAULT_MAP`, 7 columns x 5 rows) covers the rectangle
``[0, cols] x [0, rows]``; ``x`` grows to the right and ``y`` downwards, so the point ``(x, y)``
lies in grid cell ``(col, row) = (min(floor(x), cols - 1), min(floor(y), rows - 1))`` — the
cell ``(x, y)`` of the grid game (row 0 at the top). The heading ``theta`` (radians, in
``(-pi, pi]``) is measured from the ``+x`` axis towards ``+y``: 0 east, ``pi/2`` south,
``-pi/2`` north. The robot starts at the centre of the grid game's start cell, ``(3.5, 2.5)``,
facing north, at rest.

**Dynamics** (one step, ``action`` ``float32[3]`` clipped to ``[-1, 1]``):

1. ``speed' = clip(speed + max_accel * a[0], 0, max_speed)`` (no reversing);
2. ``theta' = wrap(theta + max_turn * a[1])``;
3. ``p' = p + speed' * (cos theta', sin theta')``; a coordinate that leaves the plane is
   clipped to the border, the robot stops (``speed' = 0``) and each bumped axis costs
   ``reward_outside_grid`` (-1, as the grid game's border bump);
4. beep: ``a[2] > beep_threshold`` (0.5) beeps on the cell of ``p'`` if the robot is *armed*.
   At most one beep per cell visit: a beep disarms, entering another cell re-arms (the robot
   is armed at reset). A trigger while disarmed does nothing. Beeping a cell already beeped
   this episode costs ``reward_duplicate_beep`` (-1), as in the grid game.

Every step costs ``reward_per_step`` (-0.01). The episode ends (``done = 1``) at the horizon
(``horizon`` steps, default 200); the env itself never terminates earlier (the bolt does).
brax's ``EpisodeWrapper`` should be given ``episode_length = horizon``
(:mod:`rbil_jax.learners.brax_ppo` does); the horizon is then a terminal step, as the project's
PPO treats truncation.

**Fluents** (as the grid game's): the task colours in order, then ``bad_beep``; a beep on a
cell of a task colour makes that colour's fluent true, on a blank cell ``bad_beep``, on another
colour none. ``fluents(state)`` returns those of the last transition.

**Observation** ``float32[5]``, the robot's proprioception only: ``x / cols``, ``y / rows``,
``cos theta``, ``sin theta``, ``speed / max_speed`` (no cell colour, no beep memory).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from brax.envs.base import Env, State
from flax import struct

from rbil_jax.envs import grid as G
from rbil_jax.envs import render as R
from rbil_jax.envs import sapientino as S

OBS_DIM = 5
ACTION_DIM = 3


@struct.dataclass
class RobotState:
    """The robot (brax ``State.pipeline_state``); scalars unless noted.

    Attributes:
      pos: ``float32[2]`` position ``(x, y)`` in the plane ``[0, cols] x [0, rows]``.
      theta: ``float32[]`` heading in ``(-pi, pi]`` (0 east, ``pi/2`` south).
      speed: ``float32[]`` in ``[0, max_speed]``.
      cell: ``int32[]`` row-major index ``row * cols + col`` of the current cell.
      armed: ``bool[]`` whether a beep would take effect (one beep per cell visit).
      beeped: ``bool[rows * cols]`` cells beeped this episode (row-major).
      last_fluents: ``bool[n_colors + 1]`` fluents of the transition that led here.
      bumped: ``bool[]`` whether that transition hit the border.
      time: ``int32[]`` steps taken in the episode.
    """

    pos: jax.Array
    theta: jax.Array
    speed: jax.Array
    cell: jax.Array
    armed: jax.Array
    beeped: jax.Array
    last_fluents: jax.Array
    bumped: jax.Array
    time: jax.Array


@dataclasses.dataclass(frozen=True)
class ContinuousParams:
    """Parameters of :class:`ContinuousSapientino` (host, static).

    Attributes:
      grid_map, n_colors, task_colors: the map and task colours, as
        :class:`~rbil_jax.envs.sapientino.SapientinoParams` (validated the same way).
      horizon: episode length in steps.
      max_speed: cells per step; max_accel: speed change per step at ``|a[0]| = 1``;
      max_turn: radians per step at ``|a[1]| = 1``.
      beep_threshold: ``a[2]`` above it triggers a beep.
      reward_outside_grid, reward_duplicate_beep, reward_per_step: as the grid game.
      start_x, start_y, start_theta: initial pose (default: centre of cell (3, 2), north).
      random_start: if true, ``reset`` draws the position uniformly in the plane and the
        heading uniformly (an exploration aid for training; evaluate with the fixed start).
    """

    grid_map: str = S.DEFAULT_MAP
    n_colors: int = 3
    task_colors: tuple[str, ...] = ()
    horizon: int = 200
    max_speed: float = 0.5
    max_accel: float = 0.25
    max_turn: float = math.pi / 4
    beep_threshold: float = 0.5
    reward_outside_grid: float = -1.0
    reward_duplicate_beep: float = -1.0
    reward_per_step: float = -0.01
    start_x: float = 3.5
    start_y: float = 2.5
    start_theta: float = -math.pi / 2
    random_start: bool = False


def _wrap_angle(theta: jax.Array) -> jax.Array:
    """``theta`` wrapped to ``(-pi, pi]``."""
    return jnp.pi - jnp.mod(jnp.pi - theta, 2 * jnp.pi)


class ContinuousSapientino(Env):
    """``sapientino-continuous`` (see the module docstring); a ``brax.envs.base.Env``.

    Args:
      grid_params: take ``grid_map``, ``n_colors``, ``task_colors`` and the start pose (centre
        of the start cell, its heading) from a grid game's
        :class:`~rbil_jax.envs.sapientino.SapientinoParams` (e.g. ``env.default_params`` of
        ``make("sapientino-omni", grid_map=...)``); keyword overrides win.
      **overrides: fields of :class:`ContinuousParams`.

    Raises:
      ValueError: unknown parameter, bad map/colours (as the grid game), start outside the
        plane, non-positive horizon/speeds.
    """

    def __init__(self, grid_params: S.SapientinoParams | None = None, **overrides: Any):
        G.check_overrides({f.name for f in dataclasses.fields(ContinuousParams)}, overrides)
        base: dict[str, Any] = {}
        if grid_params is not None:
            base = {
                "grid_map": grid_params.grid_map,
                "n_colors": int(grid_params.n_colors),
                "task_colors": tuple(grid_params.task_colors),
                # the centre of the grid game's start cell, facing its start heading
                "start_x": float(grid_params.start_x) + 0.5,
                "start_y": float(grid_params.start_y) + 0.5,
                "start_theta": (int(grid_params.start_heading) - 1) * math.pi / 2,
            }
        params = ContinuousParams(**{**base, **overrides})
        # the grid game validates map and colours
        grid = S.SapientinoEnv(
            "omni", grid_map=params.grid_map, n_colors=params.n_colors,
            task_colors=tuple(params.task_colors), start_x=0, start_y=0,
        ).default_params
        self.params = params
        self.grid_params = grid
        self.grid = S.parse_map(params.grid_map)
        self.rows, self.cols = (int(v) for v in self.grid.shape)
        colors = S.resolved_task_colors(grid)
        self.fluent_names: tuple[str, ...] = S.fluent_names_for(grid)
        self.exclusive_fluents = True  # at most one beep event per step
        self._cell_fluent = np.asarray(S._cell_fluent(params.grid_map, colors))
        if not (0 <= params.start_x <= self.cols and 0 <= params.start_y <= self.rows):
            raise ValueError(
                f"start ({params.start_x}, {params.start_y}) is outside the plane "
                f"[0, {self.cols}] x [0, {self.rows}]"
            )
        for name in ("horizon", "max_speed", "max_accel", "max_turn"):
            if not getattr(params, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(params, name)!r}")

    # ------------------------------------------------------------------ brax Env API
    @property
    def name(self) -> str:
        return "sapientino-continuous"

    @property
    def observation_size(self) -> int:
        return OBS_DIM

    @property
    def action_size(self) -> int:
        return ACTION_DIM

    @property
    def backend(self) -> str:
        return "jnp"

    def cell_of(self, pos: jax.Array) -> jax.Array:
        """``int32[...]`` row-major cell index of ``float32[..., 2]`` positions (see module
        docstring for the mapping)."""
        col = jnp.clip(jnp.floor(pos[..., 0]).astype(jnp.int32), 0, self.cols - 1)
        row = jnp.clip(jnp.floor(pos[..., 1]).astype(jnp.int32), 0, self.rows - 1)
        return row * self.cols + col

    def get_obs(self, robot: RobotState) -> jax.Array:
        """``float32[5]``: ``x / cols, y / rows, cos theta, sin theta, speed / max_speed``."""
        p = self.params
        return jnp.stack([
            robot.pos[0] / self.cols,
            robot.pos[1] / self.rows,
            jnp.cos(robot.theta),
            jnp.sin(robot.theta),
            robot.speed / p.max_speed,
        ]).astype(jnp.float32)

    def reset(self, rng: jax.Array) -> State:
        """The start pose (``rng`` is used only with ``random_start``); reward/done 0."""
        p = self.params
        pos = jnp.array([p.start_x, p.start_y], jnp.float32)
        theta = jnp.float32(p.start_theta)
        if p.random_start:
            k1, k2 = jax.random.split(rng)
            hi = jnp.array([self.cols, self.rows], jnp.float32)
            pos = jax.random.uniform(k1, (2,), jnp.float32, 0.0, 1.0) * hi * 0.999
            theta = jax.random.uniform(k2, (), jnp.float32, -jnp.pi, jnp.pi)
        robot = RobotState(
            pos=pos,
            theta=theta,
            speed=jnp.float32(0.0),
            cell=self.cell_of(pos),
            armed=jnp.bool_(True),
            beeped=jnp.zeros((self.rows * self.cols,), bool),
            last_fluents=jnp.zeros((len(self.fluent_names),), bool),
            bumped=jnp.bool_(False),
            time=jnp.int32(0),
        )
        zero = jnp.float32(0.0)
        metrics = {"bumps": zero, "beeps": zero}
        return State(robot, self.get_obs(robot), zero, zero, metrics, {})

    def step(self, state: State, action: jax.Array) -> State:
        """One step of the dynamics (module docstring); ``action`` ``float32[3]``."""
        robot = self.step_robot(state.pipeline_state, action)
        p = self.params
        reward = (
            p.reward_outside_grid * robot.bumped_axes
            + p.reward_duplicate_beep * robot.duplicate
            + p.reward_per_step
        ).astype(jnp.float32)
        new = robot.state
        done = (new.time >= p.horizon).astype(jnp.float32)
        metrics = {
            "bumps": robot.bumped_axes.astype(jnp.float32),
            "beeps": robot.beep.astype(jnp.float32),
        }
        return state.replace(
            pipeline_state=new, obs=self.get_obs(new), reward=reward, done=done,
            metrics={**state.metrics, **metrics},
        )

    def step_robot(self, robot: RobotState, action: jax.Array) -> _Step:
        """The pure transition of :class:`RobotState` (no reward bookkeeping)."""
        p = self.params
        a = jnp.clip(jnp.asarray(action, jnp.float32).reshape(ACTION_DIM), -1.0, 1.0)
        speed = jnp.clip(robot.speed + p.max_accel * a[0], 0.0, p.max_speed)
        theta = _wrap_angle(robot.theta + p.max_turn * a[1])
        raw = robot.pos + speed * jnp.stack([jnp.cos(theta), jnp.sin(theta)])
        hi = jnp.array([self.cols, self.rows], jnp.float32)
        out = (raw < 0.0) | (raw > hi)
        pos = jnp.clip(raw, 0.0, hi)
        bumped = jnp.any(out)
        speed = jnp.where(bumped, 0.0, speed)
        cell = self.cell_of(pos)
        armed = robot.armed | (cell != robot.cell)
        beep = (a[2] > p.beep_threshold) & armed
        beeped, duplicate = G.beep_cell(robot.beeped, cell, beep)
        column = jnp.asarray(self._cell_fluent)[cell]
        fluents = G.one_hot_fluent(beep, column, len(self.fluent_names))
        new = RobotState(
            pos=pos, theta=theta, speed=speed, cell=cell, armed=armed & ~beep,
            beeped=beeped, last_fluents=fluents, bumped=bumped,
            time=robot.time + 1,
        )
        return _Step(new, jnp.sum(out.astype(jnp.float32)), duplicate.astype(jnp.float32), beep)

    # ------------------------------------------------------------------ bolt sensors
    def fluents(self, state: State | RobotState) -> jax.Array:
        """``bool[n_colors + 1]`` fluents of the last transition (task colours, ``bad_beep``)."""
        robot = state.pipeline_state if isinstance(state, State) else state
        return robot.last_fluents

    # ------------------------------------------------------------------ picture
    def render(self, state: State | RobotState, scale: int = 48) -> np.ndarray:
        """``uint8[rows * scale, cols * scale, 3]``: the map (beeped cells dotted), the robot as
        a black disc at its position with a white heading line."""
        robot = state.pipeline_state if isinstance(state, State) else state
        # a bolt wrapper's pipeline state holds the robot in .env
        robot = getattr(robot, "env", robot)
        img = S.paint_map(self.grid, robot.beeped, scale)
        x, y = (float(v) * scale for v in np.asarray(robot.pos))
        th = float(robot.theta)
        h, w = img.shape[:2]
        yy, xx = np.mgrid[0:h, 0:w]
        rad = scale * 0.22
        img[(xx + 0.5 - x) ** 2 + (yy + 0.5 - y) ** 2 <= rad**2] = R.PALETTE["agent"]
        for t in np.linspace(0.0, rad * 1.6, int(rad * 3)):
            px, py = int(x + t * math.cos(th)), int(y + t * math.sin(th))
            img[max(py - 1, 0): py + 1, max(px - 1, 0): px + 1] = (255, 255, 255)
        return img


@struct.dataclass
class _Step:
    state: RobotState
    bumped_axes: jax.Array
    duplicate: jax.Array
    beep: jax.Array


try:  # brax's registry: brax.envs.get_environment("sapientino-continuous")
    from brax import envs as _brax_envs

    _brax_envs.register_environment("sapientino-continuous", ContinuousSapientino)
except Exception:  # noqa: BLE001 - registry layout of another brax version: not essential
    pass

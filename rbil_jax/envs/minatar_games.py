"""gymnax's own MinAtar Breakout as a learner: the game ``"minatar-breakout"``.

Importing this module registers the game through the public registry
(:func:`~rbil_jax.pipeline.games.register_game`); the registry imports it the first time the
game ``"minatar-breakout"`` is asked for, so ``rbil_jax.imitate("minatar-breakout", {"quick":
True})`` and ``rbil run minatar-breakout --quick`` need nothing more. gymnax is in the ``envs``
extra (``pip install -e ".[envs]"``); without it, importing this module or asking for the game
says so.

**The wall.** gymnax's ``Breakout-MinAtar`` (``gymnax.make``, its dynamics unchanged) is a
``10 x 10`` grid: row 0 empty, three rows of ten bricks in rows 1-3, five empty rows, the
one-cell paddle in row 9. Our ``breakout-bullets`` with ``rows=3, cols=10, brick_width=1,
paddle_width=1, gap=5`` has the same wall in the same cells (``H = rows + gap + 2 = 10``,
brick ``(r, c)`` in row ``1 + r``, column ``c``), so brick ``(r, c)`` of the one is
``brick_map[1 + r, c]`` of the other.

**Fluents** (events of one transition), the same in both envs, read from the wall by
:func:`minatar_labeller` and :func:`bullets_labeller`:

- ``left_clear``: the transition removes the last brick of the left half (columns 0-4);
- ``right_clear``: the same for the right half (columns 5-9).

Both envs remove at most one brick per step, so at most one fluent is true per step. (MinAtar
refills the wall once it is empty and the ball reaches the bottom row; a half cleared again
fires again.)

**Variants.** The expert (``breakout-bullets-wall``) is our ``breakout-bullets`` on that wall:
no ball, the paddle fires bullets that remove the lowest brick of their column; it sees the
one-hot paddle position and the wall (``float32[10 + 30]``). The learner is MinAtar's ball game:
it sees MinAtar's ``10 x 10 x 4`` channels (paddle, ball, trail, bricks), flattened to
``float32[400]``; actions no-op, left, right (gymnax's minimal set).

**Tasks** (:data:`TASKS`): ``left_then_right`` (default), LTLf
``!right_clear U (left_clear & F right_clear)``: clear the left half first, then the right
half; and ``right_then_left``, the mirror.

**The DFA learner.** RPNI with ``sinks`` (the game's ``defaults``): a prefix that no trace
continues to acceptance goes to a rejecting sink. The expert's wall does not refill, so no
expert episode shows the wrong half, then the other, then the wrong one again; plain RPNI then
folds "the wrong half first" into the initial state, a bolt that never penalises the wrong
half.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp

from rbil_jax.envs.base import Box, Task
from rbil_jax.envs.breakout import BreakoutBullets
from rbil_jax.envs.wrappers import Labelled

try:
    import gymnax
except ModuleNotFoundError as e:  # the optional extra: say which
    raise ModuleNotFoundError(
        'rbil_jax.envs.minatar_games needs gymnax, the envs extra: pip install -e ".[envs]"',
        name="gymnax") from e

FLUENTS = ("left_clear", "right_clear")
#: MinAtar's wall: rows 1-3 of its 10 x 10 grid, ten bricks wide
ROWS, COLS, HALF = 3, 10, 5
WALL = dict(rows=ROWS, cols=COLS, brick_width=1, paddle_width=1, gap=5)


def halves_cleared(before: jax.Array, after: jax.Array) -> jax.Array:
    """``bool[2]``: ``(left, right)`` half of the wall (``bool[3, 10]`` bricks) had a brick
    ``before`` and has none ``after``."""
    def half(wall: jax.Array) -> jax.Array:
        return jnp.stack([jnp.any(wall[:, :HALF]), jnp.any(wall[:, HALF:])])

    return half(before) & ~half(after)


def minatar_labeller(state: Any, action: Any, next_state: Any, params: Any) -> jax.Array:
    """The fluents ``(left_clear, right_clear)`` of a gymnax ``Breakout-MinAtar`` transition,
    from its ``brick_map`` (``[10, 10]``, the wall in rows 1-3)."""
    def wall(s: Any) -> jax.Array:
        return s.brick_map[1:1 + ROWS] > 0

    return halves_cleared(wall(state), wall(next_state))


def bullets_labeller(state: Any, action: Any, next_state: Any, params: Any) -> jax.Array:
    """The fluents ``(left_clear, right_clear)`` of a ``breakout-bullets`` transition on
    :data:`WALL`, from its ``bricks`` (``bool[3, 10]``)."""
    return halves_cleared(state.bricks, next_state.bricks)


class WallBullets(BreakoutBullets):
    """``breakout-bullets`` whose observation also shows the wall: ``float32[(W -
    paddle_width + 1) + rows * cols]``, the one-hot paddle position then the bricks
    (row-major). Dynamics, rewards and actions are ``breakout-bullets``'s."""

    @property
    def name(self) -> str:
        return "breakout-bullets-wall"

    def observation_space(self, params: Any = None) -> Box:
        n = self.width - self.paddle_width + 1 + self.rows * self.cols
        return Box(0.0, 1.0, (n,), jnp.float32)

    def get_obs(self, state: Any) -> jax.Array:
        return jnp.concatenate([super().get_obs(state),
                                state.bricks.reshape(-1).astype(jnp.float32)])


class Variant:
    """A game's env spec: ``Variant(role)(**overrides) -> (env, params)`` with the bolt's
    sensors (a :class:`~rbil_jax.envs.wrappers.Labelled` env), named as its env (the
    pipeline's preset key). Overrides: fields of the env's params (the wall's geometry is
    MinAtar's and fixed)."""

    def __init__(self, role: str):
        if role not in ("expert", "learner"):
            raise ValueError(f"unknown role {role!r}; valid: ['expert', 'learner']")
        self.role = role
        self.name = "breakout-bullets-wall" if role == "expert" else "Breakout-MinAtar"

    def __call__(self, **overrides: Any) -> tuple[Labelled, Any]:
        if self.role == "expert":
            env = WallBullets(**WALL)
            params, labeller = env.default_params, bullets_labeller
        else:
            env, params = gymnax.make("Breakout-MinAtar")
            labeller = minatar_labeller
        fixed = sorted(set(overrides) & set(WALL))
        bad = sorted(set(overrides) - set(params.__dataclass_fields__))
        if fixed or bad:
            valid = sorted(set(params.__dataclass_fields__) - set(WALL))
            raise ValueError(f"cannot set {fixed + bad} for {self.name} (the wall is "
                             f"MinAtar's); valid: {valid}")
        labelled = Labelled(env, FLUENTS, labeller)
        labelled.exclusive_fluents = True  # one brick per step: one half at most
        return labelled, params.replace(**overrides)


TASKS: dict[str, Task] = {
    "left_then_right": Task(
        "left_then_right", "!right_clear U (left_clear & F right_clear)", "ltlf", FLUENTS,
        "clear the left half of the wall first, then the right half"),
    "right_then_left": Task(
        "right_then_left", "!left_clear U (right_clear & F left_clear)", "ltlf", FLUENTS,
        "clear the right half of the wall first, then the left half"),
}
DEFAULT_TASK = "left_then_right"

def minatar_game(name: str = "minatar-breakout"):
    """The MinAtar Breakout :class:`~rbil_jax.pipeline.games.Game` (not registered)."""
    from rbil_jax.pipeline.games import Game

    return Game(name, expert_env=Variant("expert"), learner_env=Variant("learner"),
                fluents=FLUENTS, tasks=TASKS, default_task=DEFAULT_TASK,
                defaults={"algorithm": "rpni", "dfa_options": {"sinks": True}})


def presets() -> dict[str, Any]:
    """The variants' PPO presets (maxima: the pipeline's budget stops earlier), by env name:
    the expert ``breakout-bullets``'s; the learner PureJaxRL's MinAtar config (64 envs x 128
    steps, 8 minibatches, lr 5e-3, ReLU 64 x 64) with one head per DFA state and the
    count-based novelty bonus (:class:`~rbil_jax.learners.novelty.Novelty`, coef 1): without
    it PPO can settle, for all of its steps, on a policy that loses the ball before either
    half is clear."""
    from rbil_jax.learners.networks import Network
    from rbil_jax.learners.novelty import Novelty
    from rbil_jax.learners.presets import PRESETS

    minatar = PRESETS["default"].replace(
        num_envs=64, num_steps=128, num_minibatches=8, lr=5e-3, total_timesteps=30_000_000,
        network=Network(hidden_sizes=(64, 64), activation="relu", dfa_heads=True),
        novelty=Novelty(coef=1.0))
    return {"breakout-bullets-wall": PRESETS["breakout-bullets"], "Breakout-MinAtar": minatar}


def register() -> None:
    """Register the ``"minatar-breakout"`` game and its variants' PPO presets (an existing
    preset of the same name is kept)."""
    from rbil_jax.learners.presets import PRESETS
    from rbil_jax.pipeline.games import register_game

    for env_name, config in presets().items():
        PRESETS.setdefault(env_name, config)
    register_game(minatar_game())


register()

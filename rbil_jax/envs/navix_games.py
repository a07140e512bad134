"""navix (JAX MiniGrid) as games: any navix env as a gymnax >= 1.0 env, and DoorKey as the game
``"doorkey"``.

Importing this module registers the game through the public registry
(:func:`~rbil_jax.pipeline.games.register_game`); the registry imports it the first time the
game ``"doorkey"`` is asked for, so ``rbil_jax.imitate("doorkey", {"quick": True})`` and
``rbil run doorkey --quick`` need nothing more. navix is the ``envs`` extra (``pip install -e
".[envs]"``); without it, importing this module or asking for the game says so.

:class:`NavixEnv` plays a navix environment unchanged (its own ``transitions_fn``,
``reward_fn``, ``termination_fn`` and ``action_set``, no fork) behind the gymnax API the
pipeline plays: ``reset_env`` / ``step_env`` without auto-reset, auto-resetting ``reset`` /
``step``, ``is_truncated`` at ``params.max_steps_in_episode``, ``action_space(params).n``,
``observation_space`` and ``render``. Its state is the navix ``State`` without the rendering
cache (``render`` rebuilds it on the host) and the step count.

Observations: navix's symbolic observations are ``uint8[H, W, 3]`` (entity tag, colour, entity
state per cell); :func:`one_hot_symbolic` gives the network ``float32[H * W * 15]``: a one-hot
of each cell's tag (11 values) and of its state (4 values: the player's direction, a door
open / closed / locked). The colour channel is left out: in DoorKey each kind of object has one
colour.

**DoorKey** (navix's ``DoorKey``: a key in the left room, a locked door in the wall, the goal in
the right room; the episode ends on the goal). The fluents, events of one transition, from
:func:`doorkey_labeller`:

- ``has_key``: a key is picked up (it leaves the grid for the agent's pocket);
- ``door_open``: a closed door opens;
- ``at_goal``: the agent steps onto a goal.

An action does one thing, so at most one fluent is true per step (the bolt's shaping counts
those symbols only). The two variants differ the way the paper's do:

- expert (``doorkey-expert``): the full symbolic grid, ``float32[H * W * 15]``, and 9 actions
  that also step sideways and back without turning (navix's ``right``, ``backward``,
  ``left``);
- learner (``doorkey-learner``): its first-person view only (navix's
  ``symbolic_first_person``: the ``7 x 7`` cells ahead, turned with the agent),
  ``float32[7 * 7 * 15]``, and MiniGrid's 6 actions (turn left, turn right, forward, pick up,
  drop, toggle).

Tasks (:data:`TASKS`): ``key_door_goal`` (LTLf ``F(has_key & F(door_open & F at_goal))``) and
``key_twice`` (LDLf: pick the key up, put it down and pick it up again before the door opens,
then the goal: an order the env does not impose).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from functools import partial
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from rbil_jax.envs.base import Box, Discrete, Task
from rbil_jax.envs.wrappers import Labelled

try:
    import navix
except ModuleNotFoundError as e:  # the optional extra: say which
    raise ModuleNotFoundError(
        'rbil_jax.envs.navix_games needs navix, the envs extra: pip install -e ".[envs]"',
        name="navix") from e

FLUENTS = ("has_key", "door_open", "at_goal")
#: navix's symbolic observation: tags 0..10 (``EntityIds``), entity states 0..3
N_TAGS, N_STATES = 11, 4
SIZES = (5, 6, 8, 16)


def one_hot_symbolic(obs: jax.Array) -> jax.Array:
    """``float32[H * W * 15]``: one-hots of the tag (11) and the state (4) of each cell of a
    navix symbolic observation ``uint8[H, W, 3]`` (the colour channel dropped)."""
    tag = jax.nn.one_hot(obs[..., 0], N_TAGS, dtype=jnp.float32)
    st = jax.nn.one_hot(obs[..., 2], N_STATES, dtype=jnp.float32)
    return jnp.concatenate([tag, st], axis=-1).reshape(-1)


@struct.dataclass
class NavixParams:
    """Params of a :class:`NavixEnv`: the horizon (navix's ``max_steps`` by default)."""

    max_steps_in_episode: int = 100


@struct.dataclass
class NavixState:
    """State of a :class:`NavixEnv`: ``navix``, the navix ``State`` (its rendering cache
    ``None``), and ``time`` (``int32[]``), the steps taken in the episode."""

    navix: Any
    time: jax.Array


class NavixEnv:
    """A navix environment behind the gymnax >= 1.0 API (see the module docstring).

    Args:
      env: a navix ``Environment`` (e.g. ``navix.make("Navix-DoorKey-6x6-v0")``).
      name: the env's name (the pipeline's preset key).
      encode: ``obs -> float32[D]``, applied to navix's observation (default: flattened, as
        float32).
    """

    def __init__(self, env: Any, name: str, encode: Callable[[jax.Array], jax.Array] | None = None):
        self.env = env
        self._name = name
        self.encode = encode if encode is not None else (
            lambda o: jnp.reshape(o, (-1,)).astype(jnp.float32))

    @property
    def name(self) -> str:
        return self._name

    @property
    def default_params(self) -> NavixParams:
        return NavixParams(max_steps_in_episode=int(self.env.max_steps))

    @property
    def num_actions(self) -> int:
        return len(self.env.action_set)

    def action_space(self, params: Any = None) -> Discrete:
        return Discrete(len(self.env.action_set))

    def observation_space(self, params: Any = None) -> Box:
        shape = jax.eval_shape(self._obs, jax.eval_shape(self._reset, jax.random.PRNGKey(0)))
        return Box(0.0, 1.0, shape.shape, jnp.float32)

    def _reset(self, key: jax.Array) -> Any:
        # a placeholder cache: navix's reset then skips building the RGB one (unused here)
        from navix.rendering.cache import RenderingCache

        placeholder = RenderingCache(patches=jnp.zeros((0,), jnp.uint8))
        return self.env.reset(key, placeholder).state.replace(cache=None)

    def _obs(self, inner: Any) -> jax.Array:
        return self.encode(self.env.observation_fn(inner))

    def reset_env(self, key: jax.Array, params: Any) -> tuple[jax.Array, NavixState]:
        """A fresh navix episode (navix's ``reset``); ``(obs, state)``."""
        inner = self._reset(key)
        return self._obs(inner), NavixState(inner, jnp.zeros((), jnp.int32))

    def step_env(self, key: jax.Array, state: NavixState, action: jax.Array, params: Any):
        """One navix transition without auto-reset: its ``transitions_fn`` on its
        ``action_set``, its ``reward_fn`` (less ``penality_coeff * t / max_steps`` on
        termination, as navix's own step) and ``termination_fn``; ``(obs, state, reward,
        terminated, info)``."""
        env, prev = self.env, state.navix
        action = jnp.asarray(action, jnp.int32)
        inner = env.transitions_fn(prev, action, env.action_set)
        time = state.time + 1
        terminated = jnp.asarray(env.termination_fn(prev, action, inner), bool)
        reward = jnp.asarray(env.reward_fn(prev, action, inner), jnp.float32)
        penalty = env.penality_coeff * time / params.max_steps_in_episode
        reward = jnp.where(terminated, reward - penalty, reward).astype(jnp.float32)
        return self._obs(inner), NavixState(inner, time), reward, terminated, {}

    def is_truncated(self, state: NavixState, params: Any) -> jax.Array:
        return state.time >= params.max_steps_in_episode

    @partial(jax.jit, static_argnums=(0,))
    def reset(self, key: jax.Array, params: Any = None) -> tuple[jax.Array, NavixState]:
        return self.reset_env(key, self.default_params if params is None else params)

    @partial(jax.jit, static_argnums=(0,))
    def step(self, key: jax.Array, state: NavixState, action: jax.Array, params: Any = None):
        """One auto-resetting transition: ``(obs, state, reward, terminated, truncated,
        info)``; ``info["final_observation"]`` is the observation before a reset."""
        params = self.default_params if params is None else params
        key_step, key_reset = jax.random.split(key)
        obs_st, st, reward, terminated, info = self.step_env(key_step, state, action, params)
        truncated = jnp.logical_and(jnp.logical_not(terminated), self.is_truncated(st, params))
        done = jnp.logical_or(terminated, truncated)
        obs_re, st_re = self.reset_env(key_reset, params)
        state_out = jax.tree.map(lambda r, s: jax.lax.select(done, r, s), st_re, st)
        obs_out = jnp.where(done, obs_re, obs_st)
        info = {**info, "terminated": terminated, "truncated": truncated,
                "final_observation": obs_st}
        return obs_out, state_out, reward, terminated, truncated, info

    def render(self, state: NavixState, params: Any = None) -> np.ndarray:
        """``uint8[H * 8, W * 8, 3]``: navix's RGB picture of the whole grid."""
        inner = state.navix
        inner = inner.replace(cache=navix.rendering.cache.RenderingCache.init(inner.grid))
        return np.asarray(navix.observations.rgb(inner))


# --------------------------------------------------------------------------------------------
# DoorKey: fluents, variants, tasks, the game
# --------------------------------------------------------------------------------------------


def doorkey_labeller(state: NavixState, action: Any, next_state: NavixState,
                     params: Any) -> jax.Array:
    """``bool[3]``, the fluents ``(has_key, door_open, at_goal)`` of one DoorKey transition:
    a key left the grid (picked up), a closed door opened, the agent stepped onto a goal."""
    from navix.components import DISCARD_PILE_COORDS

    a, b = state.navix, next_state.navix

    def on_grid(pos: jax.Array) -> jax.Array:
        return jnp.any(pos != DISCARD_PILE_COORDS, axis=-1)

    picked = on_grid(a.get_keys().position) & ~on_grid(b.get_keys().position)
    opened = ~a.get_doors().open & b.get_doors().open

    def on_goal(s: Any) -> jax.Array:
        pos = s.get_player().position
        return jnp.any(jnp.all(s.get_goals().position == pos, axis=-1))

    reached = on_goal(b) & ~on_goal(a)
    return jnp.stack([jnp.any(picked), jnp.any(opened), reached])


def action_set(role: str) -> tuple[Callable, ...]:
    """navix action functions of the ``"expert"`` or ``"learner"`` variant (see
    :data:`ACTIONS`)."""
    from navix import actions as A

    if role == "expert":  # turn, and step forward, right, back, left without turning
        return (A.rotate_ccw, A.rotate_cw, A.forward, A.right, A.backward, A.left, A.pickup,
                A.drop, A.toggle)
    return (A.rotate_ccw, A.rotate_cw, A.forward, A.pickup, A.drop, A.toggle)  # MiniGrid's


#: the variants' action names, in action order
ACTIONS = {
    "expert": ("turn_left", "turn_right", "forward", "step_right", "step_back", "step_left",
               "pickup", "drop", "toggle"),
    "learner": ("turn_left", "turn_right", "forward", "pickup", "drop", "toggle"),
}


def doorkey(role: str, size: int = 6, random_start: bool = False,
            max_steps_in_episode: int | None = None) -> tuple[Labelled, NavixParams]:
    """``(env, params)`` of a DoorKey variant with the bolt's sensors (a
    :class:`~rbil_jax.envs.wrappers.Labelled` :class:`NavixEnv`).

    Args:
      role: ``"expert"`` (full symbolic grid, 9 actions) or ``"learner"`` (first-person view,
        MiniGrid's 6 actions).
      size: the grid's side, one of :data:`SIZES` (navix's ``DoorKey-{size}x{size}``).
      random_start: navix's ``DoorKey-Random``: the agent and the goal placed at random.
      max_steps_in_episode: the horizon (default navix's ``4 * size * size``).

    Raises:
      ValueError: an unknown role or size, a horizon below 1.
    """
    if role not in ACTIONS:
        raise ValueError(f"unknown DoorKey role {role!r}; valid: {sorted(ACTIONS)}")
    if size not in SIZES:
        raise ValueError(f"DoorKey size must be one of {list(SIZES)}, got {size!r}")
    horizon = 4 * size * size if max_steps_in_episode is None else int(max_steps_in_episode)
    if horizon < 1:
        raise ValueError(f"max_steps_in_episode must be >= 1, got {horizon}")
    obs_fn = (navix.observations.symbolic if role == "expert"
              else navix.observations.symbolic_first_person)
    name = f"Navix-DoorKey-{'Random-' if random_start else ''}{size}x{size}-v0"
    inner = navix.make(name, max_steps=horizon, observation_fn=obs_fn,
                       action_set=action_set(role))
    env = Labelled(NavixEnv(inner, f"doorkey-{role}", one_hot_symbolic), FLUENTS,
                   doorkey_labeller)
    env.exclusive_fluents = True  # one action, one event: the bolt's shaping counts these
    return env, NavixParams(max_steps_in_episode=horizon)


class Variant:
    """A game's env spec: ``Variant(role)(**overrides) -> (env, params)`` (:func:`doorkey`),
    named ``doorkey-{role}`` (the pipeline's preset key)."""

    OVERRIDES = ("size", "random_start", "max_steps_in_episode")

    def __init__(self, role: str):
        self.role = role
        self.name = f"doorkey-{role}"

    def __call__(self, **overrides: Any) -> tuple[Labelled, NavixParams]:
        bad = sorted(set(overrides) - set(self.OVERRIDES))
        if bad:
            raise ValueError(f"unknown parameter(s) {bad} for {self.name}; valid: "
                             f"{list(self.OVERRIDES)}")
        return doorkey(self.role, **overrides)


TASKS: dict[str, Task] = {
    "key_door_goal": Task(
        "key_door_goal", "F(has_key & F(door_open & F at_goal))", "ltlf", FLUENTS,
        "pick up the key, then open the door, then reach the goal"),
    "key_twice": Task(
        "key_twice",
        "<(!has_key & !door_open & !at_goal)*; has_key; (!has_key & !door_open & !at_goal)*; "
        "has_key; (!door_open & !at_goal)*; door_open; (!at_goal)*; at_goal>tt",
        "ldlf", FLUENTS,
        "pick up the key, put it down and pick it up again, then open the door, then the goal"),
}
DEFAULT_TASK = "key_door_goal"


def doorkey_game(name: str = "doorkey", tasks: Sequence[str] | None = None):
    """The DoorKey :class:`~rbil_jax.pipeline.games.Game` (not registered)."""
    from rbil_jax.pipeline.games import Game

    chosen = TASKS if tasks is None else {t: TASKS[t] for t in tasks}
    return Game(name, expert_env=Variant("expert"), learner_env=Variant("learner"),
                fluents=FLUENTS, tasks=chosen, default_task=DEFAULT_TASK)


def presets() -> dict[str, Any]:
    """The variants' PPO presets (maxima: the pipeline's budget stops earlier), by env name:
    the grid games' shape; the learner with one head per DFA state and the uniform term, as
    the other variant-B learners."""
    from rbil_jax.learners.networks import Network
    from rbil_jax.learners.ppo import PPOConfig

    grid = dict(num_envs=128, num_steps=64, lr=1e-3)
    return {
        "doorkey-expert": PPOConfig(**grid, total_timesteps=3_000_000, ent_coef=0.03,
                                    network=Network(hidden_sizes=(128, 128))),
        "doorkey-learner": PPOConfig(**grid, total_timesteps=6_000_000, ent_coef=0.05,
                                     network=Network(hidden_sizes=(128, 128), dfa_heads=True),
                                     uniform_coef=0.03),
    }


def register() -> None:
    """Register the ``"doorkey"`` game and its variants' PPO presets (an existing preset of
    the same name is kept)."""
    from rbil_jax.learners.presets import PRESETS
    from rbil_jax.pipeline.games import register_game

    for env_name, config in presets().items():
        PRESETS.setdefault(env_name, config)
    register_game(doorkey_game())


register()

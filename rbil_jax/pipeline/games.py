"""Games: an expert env, a learner env, the fluents they share and their tasks; the registry.

A :class:`Game` pairs two gymnax-API envs (ours, gymnax's, or a third party's) that may differ
in observations, actions and dynamics and share only the names of the bolt's fluents. Each
env's sensors are its own ``fluent_names`` / ``fluents(state)`` (our envs), a labeller
``(state, action, next_state, params) -> bool[k]`` (wrapped by
:class:`rbil_jax.envs.wrappers.Labelled`), or the ``info["fluents"]`` its ``step_env`` returns.
:func:`register_game` validates a game eagerly and names the culprit of any problem.
"""

from __future__ import annotations

import dataclasses
import importlib
from collections.abc import Callable, Mapping
from typing import Any

import jax
import jax.numpy as jnp

from rbil_jax.envs.base import Task
from rbil_jax.envs.wrappers import Labelled, Labeller

ROLES = ("expert", "learner")


@dataclasses.dataclass(frozen=True, eq=False)
class Game:
    """A game: variant A for the expert, variant B for the learner, and their tasks.

    Attributes:
      name: the game's name (``rbil run NAME``).
      expert_env, learner_env: each a :func:`rbil_jax.make` name, an env instance (its
        ``default_params``), an ``(env, params)`` pair, or a callable ``(**overrides) -> (env,
        params)``.
      fluents: the fluent names (bit order); ``None``: the envs' own ``fluent_names``, which
        must then be the same in both (they may depend on a task's ``env_overrides``).
      labeller: ``(state, action, next_state, params) -> bool[k]`` for both envs;
        ``expert_labeller`` / ``learner_labeller``: one per env where their states differ.
        An env without a labeller uses its own sensors, else ``info["fluents"]``.
      tasks: name -> :class:`~rbil_jax.envs.base.Task`, or an LTLf formula string (over
        ``fluents``).
      default_task: the task run when none is named (default: the first).
      defaults: :class:`~rbil_jax.pipeline.config.ImitationConfig` values for this game
        (e.g. ``algorithm``, ``oracle``, ``trace_stop``, ``terminate_on``, ``expert_ppo``,
        ``learner_ppo``, and ``dfa_options``, of which each DFA learner gets those it takes),
        used where the user gives none.
    """

    name: str
    expert_env: Any
    learner_env: Any
    fluents: tuple[str, ...] | None = None
    labeller: Labeller | None = None
    expert_labeller: Labeller | None = None
    learner_labeller: Labeller | None = None
    tasks: Mapping[str, Task | str] = dataclasses.field(default_factory=dict)
    default_task: str | None = None
    defaults: dict = dataclasses.field(default_factory=dict)

    def __post_init__(self):
        if self.fluents is not None:
            object.__setattr__(self, "fluents", tuple(self.fluents))
        tasks = {name: _as_task(name, t, self.fluents) for name, t in dict(self.tasks).items()}
        object.__setattr__(self, "tasks", tasks)
        if self.default_task is None and tasks:
            object.__setattr__(self, "default_task", next(iter(tasks)))

    def env_name(self, role: str) -> str:
        """A name for the env of ``role`` (its preset key): the make name, else the env's."""
        spec = self._spec(role)
        if isinstance(spec, str):
            return spec
        env = spec[0] if isinstance(spec, tuple) else spec
        return str(getattr(env, "name", type(env).__name__))

    def task(self, name: str | None) -> Task:
        """The task ``name`` (``None``: the default).

        Raises:
          ValueError: an unknown task (the valid ones named).
        """
        name = self.default_task if name is None else name
        if name not in self.tasks:
            raise ValueError(f"unknown task {name!r} for {self.name}; valid: {sorted(self.tasks)}")
        return self.tasks[name]

    def make_env(self, role: str, overrides: dict | None = None) -> tuple[Any, Any]:
        """``(env, params)`` of ``role`` with ``overrides`` applied, with the bolt's sensors.

        Raises:
          ValueError: an unknown role or override, or an env without sensors.
        """
        env, params = _build(self._spec(role), dict(overrides or {}))
        labeller = self._labeller(role)
        if labeller is not None:
            return Labelled(env, self._fluents_of(env), labeller), params
        if hasattr(env, "fluent_names") and hasattr(env, "fluents"):
            return env, params
        if self.fluents is None:
            raise ValueError(f"game {self.name!r}: the {role} env {type(env).__name__} has no "
                             "fluent_names/fluents; give the game fluents and a labeller")
        return Labelled(env, self.fluents, None), params

    def _spec(self, role: str) -> Any:
        if role not in ROLES:
            raise ValueError(f"unknown role {role!r}; valid: {list(ROLES)}")
        return self.expert_env if role == "expert" else self.learner_env

    def _labeller(self, role: str) -> Labeller | None:
        own = self.expert_labeller if role == "expert" else self.learner_labeller
        return own if own is not None else self.labeller

    def _fluents_of(self, env: Any) -> tuple[str, ...]:
        if self.fluents is not None:
            return self.fluents
        if hasattr(env, "fluent_names"):
            return tuple(env.fluent_names)
        raise ValueError(f"game {self.name!r}: a labeller needs the game's fluents (names)")


def _as_task(name: str, task: Task | str, fluents: tuple[str, ...] | None) -> Task:
    if isinstance(task, Task):
        return task
    if isinstance(task, str):
        if fluents is None:
            raise ValueError(f"task {name!r} is a formula: the game needs its fluents")
        return Task(name=name, formula=task, logic="ltlf", fluents=fluents)
    raise ValueError(f"task {name!r} must be a Task or an LTLf formula string, got "
                     f"{type(task).__name__}")


def _build(spec: Any, overrides: dict) -> tuple[Any, Any]:
    """``(env, params)`` from an env spec (see :class:`Game`) with ``overrides``."""
    from rbil_jax.envs.base import make

    if isinstance(spec, str):
        return make(spec, **overrides)
    if isinstance(spec, tuple):
        env, params = spec
    elif callable(spec) and not hasattr(spec, "step"):
        return spec(**overrides)
    else:
        env, params = spec, spec.default_params
    if overrides:
        fields = set(getattr(params, "__dataclass_fields__", {}))
        bad = sorted(set(overrides) - fields)
        if bad:
            raise ValueError(f"unknown parameter(s) {bad} for {type(env).__name__}; valid: "
                             f"{sorted(fields)}")
        params = params.replace(**overrides)
    return env, params


# --------------------------------------------------------------------------------------------
# validation and the registry
# --------------------------------------------------------------------------------------------


def validate(game: Game) -> None:
    """Check ``game`` as :func:`register_game` does: both envs build with their sensors for
    every task's overrides, the labellers are jittable and give ``bool[k]``, both envs have
    the same fluents, and every task's formula is over them.

    Raises:
      ValueError: naming the game, the env or task, and what is wrong.
    """
    if not isinstance(game, Game):
        raise ValueError(f"expected a Game, got {type(game).__name__}")
    if not isinstance(game.name, str) or not game.name:
        raise ValueError(f"a game needs a non-empty name, got {game.name!r}")
    if not game.tasks:
        raise ValueError(f"game {game.name!r} has no tasks")
    game.task(game.default_task)
    fluents_by_overrides: dict[str, tuple[str, ...]] = {}  # each env set built once
    for task in game.tasks.values():
        key = repr(sorted(task.env_overrides.items()))
        if key not in fluents_by_overrides:
            fluents_by_overrides[key] = _check_envs(game, task)
        _check_task(game, task, fluents_by_overrides[key])


def _check_envs(game: Game, task: Task) -> tuple[str, ...]:
    names = {}
    for role in ROLES:
        try:
            env, params = game.make_env(role, task.env_overrides)
        except ValueError as e:
            raise ValueError(f"game {game.name!r}, {role} env (task {task.name!r}): {e}") from e
        names[role] = tuple(env.fluent_names)
        _check_sensors(game, role, env, params)
    if names["expert"] != names["learner"]:
        raise ValueError(f"game {game.name!r}: the expert env's fluents {list(names['expert'])} "
                         f"differ from the learner env's {list(names['learner'])}")
    if game.fluents is not None and names["expert"] != game.fluents:
        raise ValueError(f"game {game.name!r}: the envs' fluents {list(names['expert'])} differ "
                         f"from the game's {list(game.fluents)}")
    return names["expert"]


def _check_sensors(game: Game, role: str, env: Any, params: Any) -> None:
    """Trace one reset and one step: the sensors must be jittable and give ``bool[k]``."""
    k = len(env.fluent_names)

    def probe(key):
        _, state = env.reset_env(key, params)
        action = jnp.zeros(env.action_space(params).shape, env.action_space(params).dtype)
        _, nxt, *_ = env.step_env(key, state, action, params)
        return env.fluents(nxt)

    kind = "labeller" if game._labeller(role) is not None else "sensors"
    who = f"game {game.name!r}, the {role} env's {kind}"
    try:
        out = jax.eval_shape(probe, jax.random.PRNGKey(0))
    except Exception as e:  # noqa: BLE001 - whatever tracing raises, name the culprit
        raise ValueError(f"{who} cannot be traced (is it jittable?): {type(e).__name__}: "
                         f"{e}") from e
    if out.shape != (k,) or out.dtype != jnp.bool_:
        raise ValueError(f"{who} gives {out.dtype}{list(out.shape)}; expected bool[{k}] "
                         f"(one per fluent {list(env.fluent_names)})")


def _check_task(game: Game, task: Task, names: tuple[str, ...]) -> None:
    unknown = sorted(set(task.fluents) - set(names))
    if unknown:
        raise ValueError(f"game {game.name!r}, task {task.name!r}: fluents {unknown} are not "
                         f"the envs' {list(names)}")
    try:
        task.dfa()
    except ValueError as e:
        raise ValueError(f"game {game.name!r}, task {task.name!r}: {e}") from e


_GAMES: dict[str, Game] = {}
_BUILTIN: list[Callable[[], Game]] = []
#: games over third-party envs, registered (by ``register_game``) when their module is first
#: imported: game name -> (that module, the package it needs)
OPTIONAL_GAMES: dict[str, tuple[str, str]] = {
    "doorkey": ("rbil_jax.envs.navix_games", "navix"),
    "minatar-breakout": ("rbil_jax.envs.minatar_games", "gymnax"),
}
ENVS_EXTRA = 'pip install -e ".[envs]"'


def register_game(game: Game, validate_now: bool = True) -> Game:
    """Add ``game`` to the registry (``rbil run NAME``, ``imitate(NAME)``), replacing a game
    of the same name; validated first (:func:`validate`) unless ``validate_now`` is false.

    Raises:
      ValueError: an invalid game (see :func:`validate`).
    """
    if validate_now:
        validate(game)
    _GAMES[game.name] = game
    return game


def _load_builtin() -> None:
    while _BUILTIN:
        register_game(_BUILTIN.pop(0)(), validate_now=False)


def _load_optional(name: str) -> None:
    """Import the module that registers the optional game ``name``.

    Raises:
      ValueError: its package is not installed (the extra to install named).
    """
    module, package = OPTIONAL_GAMES[name]
    try:
        importlib.import_module(module)
    except ModuleNotFoundError as e:
        if (e.name or "").split(".")[0] != package:
            raise
        raise ValueError(f"game {name!r} needs {package}, which is not installed; install the "
                         f"envs extra: {ENVS_EXTRA}") from e


def games() -> dict[str, Game]:
    """The registered games by name (an optional game of :data:`OPTIONAL_GAMES` once its
    module is imported)."""
    _load_builtin()
    return dict(_GAMES)


def get_game(name: str) -> Game:
    """The registered game ``name``; an optional game (:data:`OPTIONAL_GAMES`) is registered
    first by importing its module.

    Raises:
      ValueError: an unknown name (the valid ones listed), or an optional game whose package
        is not installed (the extra named).
    """
    _load_builtin()
    if name not in _GAMES and name in OPTIONAL_GAMES:
        _load_optional(name)
    if name not in _GAMES:
        valid = sorted(set(_GAMES) | set(OPTIONAL_GAMES))
        raise ValueError(f"unknown game {name!r}; valid: {valid}")
    return _GAMES[name]


def _our_games() -> list[Callable[[], Game]]:
    def sapientino() -> Game:
        from rbil_jax.envs import sapientino as m

        # L* with the closed oracle on "recover" traces learns the task exactly up to
        # acceptance; every passive learner leaves a loophole after a wrong first beep
        return Game("sapientino", "sapientino-omni", "sapientino-diff", tasks=m.TASKS,
                    default_task=m.DEFAULT_TASK,
                    defaults={"algorithm": "lstar", "oracle": "closed", "trace_stop": "recover"})

    def minecraft() -> Game:
        from rbil_jax.envs import minecraft as m

        return Game("minecraft", "minecraft-teleport", "minecraft-diff", tasks=m.TASKS,
                    default_task=m.DEFAULT_TASK)

    def breakout() -> Game:
        from rbil_jax.envs import breakout as m

        # RPNI with sinks, its failed training episodes ending in the sink: see
        # docs/breakout.md, "The learned bolt"
        return Game("breakout", "breakout-bullets", "breakout-ball", tasks=m.TASKS,
                    default_task=m.DEFAULT_TASK,
                    defaults={"dfa_options": {"sinks": True}, "terminate_on": "accept_or_fail"})

    return [sapientino, minecraft, breakout]


_BUILTIN.extend(_our_games())

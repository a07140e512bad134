"""The one masked rollout of the pipeline, and judging its episodes by a DFA.

:func:`rollout` plays ``n`` single episodes (no auto-reset) in one jitted, vmapped loop that
stops when every episode has ended; trace collection, the held-out traces, evaluation and the
GIF all use it (:func:`rollout_fn`: the same, compiled once for many parameter sets).
:func:`judge` runs a DFA over the episodes' fluents, and :func:`judged` is the one result schema
of "roll out and judge by a DFA", for every learner.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from rbil_jax.automata.dfa import DFA, accepts_padded, valuation_symbols
from rbil_jax.bolt import align_dfa
from rbil_jax.learners.ppo import flat

#: ``act(key, obs [N, D]) -> int32[N]`` (or ``float32[N, A]`` for continuous actions)
Actor = Callable[[jax.Array, jax.Array], jax.Array]


@dataclasses.dataclass(frozen=True)
class Episodes:
    """What :func:`rollout` returns (host arrays).

    Attributes:
      fluents: ``bool[N, T, k]``, the fluents of each transition, up to and including the one
        that ended the episode (``False`` after it); ``T`` is the horizon.
      lengths: ``int32[N]``, the transitions of each episode.
      returns: ``float32[N]``, each episode's return (``info["unshaped_reward"]`` where the
        env provides it, as a bolt does: env and goal reward, without shaping).
      states: with ``keep_states``, the env states, stacked ``[T + 1, N, ...]`` (the reset
        state first; a state is kept unchanged after its episode's end); else ``None``.
    """

    fluents: np.ndarray
    lengths: np.ndarray
    returns: np.ndarray
    states: Any = None

    def part(self, start: int, stop: int) -> Episodes:
        """Episodes ``start`` to ``stop`` (exclusive), every field sliced alike."""
        states = None if self.states is None else jax.tree.map(
            lambda a: a[:, start:stop], self.states)
        return Episodes(self.fluents[start:stop], self.lengths[start:stop],
                        self.returns[start:stop], states)


def where_rows(active: jax.Array, new: jax.Array, old: jax.Array) -> jax.Array:
    """``new`` where ``active`` (``bool[N]``, one per leading row), else ``old``."""
    return jnp.where(active.reshape(active.shape + (1,) * (new.ndim - 1)), new, old)


def horizon(params: Any) -> int:
    """The episode horizon of env ``params`` (``max_steps_in_episode``).

    Raises:
      ValueError: params without ``max_steps_in_episode``.
    """
    steps = getattr(params, "max_steps_in_episode", None)
    if steps is None:
        raise ValueError(f"env params {type(params).__name__} have no max_steps_in_episode")
    return int(steps)


def rollout(
    env: Any, params: Any, act: Actor, key: jax.Array, n_episodes: int,
    max_steps: int | None = None, keep_states: bool = False,
) -> Episodes:
    """Roll out ``n_episodes`` single episodes of ``act`` in ``env`` (``reset_env`` /
    ``step_env``, no auto-reset), in one jitted, vmapped ``while_loop`` that ends when every
    episode has ended (terminated or truncated) or after ``max_steps`` (default
    :func:`horizon`) steps. Each step splits the key into ``(key, k_act, k_step)``; ``act``
    gets ``k_act`` and the flattened observations. One call compiles once; to roll out the
    same actor with other parameters without compiling again, use :func:`rollout_fn`.

    Returns:
      :class:`Episodes`.
    """
    run = rollout_fn(env, params, lambda _, k, obs: act(k, obs), n_episodes, max_steps,
                     keep_states)
    return run(key, None)


def rollout_fn(
    env: Any, params: Any, act: Callable[[Any, jax.Array, jax.Array], jax.Array],
    n_episodes: int, max_steps: int | None = None, keep_states: bool = False,
) -> Callable[[jax.Array, Any], Episodes]:
    """:func:`rollout` compiled once for an actor ``act(act_params, key, obs [N, D])`` whose
    parameters (any pytree, e.g. a policy's weights) are an argument of the compiled program,
    not constants in it: the returned ``run(key, act_params) -> Episodes`` compiles on its
    first call and reuses that program for every later ``act_params`` of the same shapes
    (checkpoints of one training, seeds of a sweep)."""
    n, steps = int(n_episodes), int(horizon(params) if max_steps is None else max_steps)
    k = len(env.fluent_names)
    v_reset = jax.vmap(env.reset_env, in_axes=(0, None))
    v_step = jax.vmap(env.step_env, in_axes=(0, 0, 0, None))
    v_trunc = jax.vmap(env.is_truncated, in_axes=(0, None))
    v_fluents = jax.vmap(env.fluents)

    def body(act_params: Any, c: dict) -> dict:
        key, k_act, k_step = jax.random.split(c["key"], 3)
        action = act(act_params, k_act, c["obs"])
        obs, state, reward, term, info = v_step(jax.random.split(k_step, n), c["state"],
                                                action, params)
        active = jnp.logical_not(c["done"])
        ended = jnp.logical_or(jnp.asarray(term, bool), v_trunc(state, params))
        r = jnp.asarray(info.get("unshaped_reward", reward), jnp.float32)
        fl = jnp.logical_and(jnp.asarray(v_fluents(state), bool), active[:, None])
        state = jax.tree.map(lambda a, b: where_rows(active, a, b), state, c["state"])
        out = dict(
            obs=where_rows(active, flat(obs, 1), c["obs"]), state=state, key=key, t=c["t"] + 1,
            done=jnp.logical_or(c["done"], ended), ret=c["ret"] + jnp.where(active, r, 0.0),
            length=c["length"] + active.astype(jnp.int32), fl=c["fl"].at[c["t"]].set(fl),
        )
        if keep_states:
            out["states"] = _put(c["states"], c["t"] + 1, state)
        return out

    @jax.jit
    def run(key: jax.Array, act_params: Any) -> dict:
        key, k_reset = jax.random.split(key)
        obs, state = v_reset(jax.random.split(k_reset, n), params)
        carry = dict(obs=flat(obs, 1), state=state, key=key, t=jnp.int32(0),
                     done=jnp.zeros(n, bool), ret=jnp.zeros(n, jnp.float32),
                     length=jnp.zeros(n, jnp.int32), fl=jnp.zeros((steps, n, k), bool))
        if keep_states:
            carry["states"] = _put(jax.tree.map(
                lambda x: jnp.zeros((steps + 1,) + x.shape, x.dtype), state), 0, state)
        return jax.lax.while_loop(
            lambda c: jnp.logical_and(c["t"] < steps, jnp.logical_not(jnp.all(c["done"]))),
            lambda c: body(act_params, c), carry)

    def episodes(key: jax.Array, act_params: Any = None) -> Episodes:
        c = jax.device_get(run(key, act_params))
        return Episodes(
            fluents=np.swapaxes(np.asarray(c["fl"], bool), 0, 1),
            lengths=np.asarray(c["length"], np.int32),
            returns=np.asarray(c["ret"], np.float32), states=c.get("states"),
        )

    return episodes


def _put(buffer: Any, t: jax.Array, state: Any) -> Any:
    return jax.tree.map(lambda b, s: b.at[t].set(s), buffer, state)


def judge(episodes: Episodes, dfa: DFA, fluent_names: tuple[str, ...]) -> np.ndarray:
    """``bool[N]``: whether ``dfa`` (over a subset of ``fluent_names``, the env's) accepts
    each episode's trace of fluents (read up to its length)."""
    d = align_dfa(dfa, fluent_names).numpy()  # host numpy: no compile per DFA and shape
    symbols = valuation_symbols(np.asarray(episodes.fluents, bool))
    return np.asarray(accepts_padded(d, symbols, np.asarray(episodes.lengths)), bool)


def judged(success: np.ndarray, episodes: Episodes) -> dict[str, Any]:
    """The result schema of episodes judged by a DFA.

    Returns:
      ``{"success_rate", "mean_steps_to_success", "mean_return", "mean_length",
      "episodes"}``: ``mean_steps_to_success`` is the mean length of the successful episodes
      (``None`` without any); the return is :attr:`Episodes.returns`.
    """
    success = np.asarray(success, bool)
    hit = episodes.lengths[success]
    return {
        "success_rate": float(success.mean()),
        "mean_steps_to_success": float(hit.mean()) if hit.size else None,
        "mean_return": float(episodes.returns.mean()),
        "mean_length": float(episodes.lengths.mean()),
        "episodes": int(success.size),
    }


def evaluate(
    env: Any, params: Any, act: Actor, key: jax.Array, num_episodes: int, judge_dfa: DFA,
    also_judge: dict[str, DFA] | None = None,
) -> dict[str, Any]:
    """:func:`judged` episodes of ``act`` judged by ``judge_dfa`` (the true task), plus
    ``success_rate_<name>`` for each DFA of ``also_judge`` on the same episodes.

    Raises:
      ValueError: ``num_episodes < 1``; a judge over a fluent the env lacks.
    """
    if num_episodes < 1:
        raise ValueError(f"num_episodes must be >= 1, got {num_episodes}")
    return evaluated(rollout(env, params, act, key, num_episodes), env.fluent_names, judge_dfa,
                     also_judge)


def evaluated(episodes: Episodes, fluent_names: tuple[str, ...], judge_dfa: DFA,
              also_judge: dict[str, DFA] | None = None) -> dict[str, Any]:
    """What :func:`evaluate` gives for episodes already played: :func:`judged` by
    ``judge_dfa``, plus ``success_rate_<name>`` for each DFA of ``also_judge``."""
    out = judged(judge(episodes, judge_dfa, fluent_names), episodes)
    for name, dfa in (also_judge or {}).items():
        out[f"success_rate_{name}"] = float(judge(episodes, dfa, fluent_names).mean())
    return out


def episode_fluents(env: Any, params: Any, act: Actor, key: jax.Array) -> list[str]:
    """The fluents of one episode of ``act``, in order: ``"-"`` joins the fluents of one step
    and steps without any are left out, e.g. ``["red", "green", "blue"]``."""
    eps = rollout(env, params, act, key, 1)
    steps = eps.fluents[0, : int(eps.lengths[0])]
    return ["-".join(f for f, b in zip(env.fluent_names, row, strict=True) if b)
            for row in steps if row.any()]


def explore(act: Actor, epsilon: np.ndarray, n_actions: int) -> Actor:
    """``act`` with each env's action replaced by a uniform random one with probability
    ``epsilon`` (``float32[N]``); the key splits into ``(policy, choice, random action)``."""
    epsilon = jnp.asarray(epsilon, jnp.float32)

    def explored(key: jax.Array, obs: jax.Array) -> jax.Array:
        k_pol, k_eps, k_rand = jax.random.split(key, 3)
        a = act(k_pol, obs)
        rand = jax.random.randint(k_rand, a.shape, 0, n_actions)
        return jnp.where(jax.random.uniform(k_eps, a.shape) < epsilon, rand, a).astype(jnp.int32)

    return explored


def random_actor(n_actions: int) -> Actor:
    """Uniformly random actions ``int32[N]``."""

    def act(key: jax.Array, obs: jax.Array) -> jax.Array:
        return jax.random.randint(key, (obs.shape[0],), 0, n_actions).astype(jnp.int32)

    return act

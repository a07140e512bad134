"""Restraining bolts: LTLf/LDLf goals as DFA tables watching an environment's fluents.

A restraining bolt ``RB = <fluents, {(phi_i, r_i)}>`` (De Giacomo, Iocchi, Favorito, Patrizi,
ICAPS 2019) observes the environment only through its *fluents* and pays reward ``r_i`` when the
trace of fluent valuations satisfies goal ``phi_i``. The agent's state is extended with the
state of each goal's DFA, so the product (env x DFAs) is Markov.

Everything that runs per step is a pure jnp function of small arrays:

- the symbol of a transition is the bitmask of its fluents, ``s = sum(f_i << i)``;
- all goals step with **one gather** ``q' = delta[g, q_g, s]`` on a ``[G, Qmax, 2**k]`` table
  (goals with fewer states are padded with unreachable self-loops);
- rewards, sinks, acceptance and potentials are gathers on ``[G, Qmax]`` tables.

:func:`bolt_step` holds this logic once (no Python branching on data, no ``lax.switch``), so
:class:`BoltWrapper` (gymnax-style envs) and :class:`BraxBoltWrapper` (brax envs) share it.
Episode statistics (return, length, success, failure) are not the bolt's: wrap the bolted env in
:class:`rbil_jax.envs.wrappers.LogWrapper`, which reads the bolt's ``info["unshaped_reward"]``,
``info["success"]`` and ``info["failure"]``.

Alphabet alignment. Every goal DFA must be over fluents the env has. A DFA whose fluents are the
env's in another order, or a *subset* of them, has its table columns re-indexed to the env's
symbol space: column ``s`` (a valuation of the env's ``k`` fluents) reads the DFA's column for the
projection of ``s`` onto the DFA's fluents. Fluents the DFA does not mention are ignored by it.
A DFA naming a fluent the env lacks raises ``ValueError`` naming it.

Semantics (documented choices):

- ``goal_reached[g]`` at an episode's end is whether DFA ``g`` is in an accepting state after
  the episode's last transition (LTLf semantics of the whole episode trace).
- Goal reward ``r_g`` is paid once per episode, on the first transition into an accepting
  state of DFA ``g`` (leaving and re-entering acceptance pays nothing more).
- ``terminate_on``: ``"accept"`` ends the episode when *all* goals' DFAs are accepting at the
  same time (with one goal: when it accepts); ``"fail"`` when *any* goal's DFA is in a
  rejecting sink (no accepting state reachable, :func:`rbil_jax.automata.dfa.is_sink`);
  ``"accept_or_fail"`` either; ``"never"`` leaves termination to the env.
- ``fail_reward`` (default 0) is paid once, on the transition into a rejecting sink (any goal).
- Shaping mode ``"progress"`` (``shaping="progress"``): the same potentials, but the term is
  ``phi(q') - phi(q)`` (no discount) and is never undone: entering a sink keeps the potential
  reached (``F = 0``), and the episode's end does not zero it. The shaped return of an episode is
  then its progress ``phi(q_last) - phi(q0)``: partial progress pays even when the episode fails
  or is cut off. This is *not* policy-invariant (it can prefer safe partial progress to a risky
  attempt at the goal), but with a goal reward it keeps the goal optimal and it is what makes
  multi-stage tasks (Sapientino's red -> green -> blue) learnable by PPO in minutes: with the
  invariant form every failed episode sums to the same shaped return, so PPO finds no gradient
  toward the first stages and settles on failing fast (measured; see benchmarks/RESULTS.md).
- Shaping (``shaping=True`` or ``"potential"``): potential-based (Ng, Harada, Russell 1999) on
  each DFA's BFS distance to acceptance ``L(q)``, as in temprl: ``phi(q) = r * (L(q0) - L(q))
  / L(q0)`` with sinks placed one level past the farthest non-sink state (``L = max L + 1``)
  and ``phi = 0`` everywhere if ``L(q0) = 0``. The shaping term is ``gamma * phi(q') -
  phi(q)``, and on a step that ends the episode (env termination, bolt termination *or*
  truncation) the potential of the terminal state is taken as 0: ``F = -phi(q)``. With
  ``phi(q0) = 0`` the shaping terms of an episode then sum (discounted) to exactly ``-phi(q0)
  = 0`` whatever the policy does, so the discounted return of every complete episode is
  unchanged and the optimal policy of the finite-horizon problem is too (Ng et al.'s condition
  that absorbing states have potential 0). Using ``phi(q_T)`` at truncation instead would
  reward *where* the agent is cut off, which a learner that treats truncation as terminal (as
  PPO here does) would exploit.
- Distances ``L`` count only the symbols the env can emit (:func:`feasible_symbols`): an env
  with ``exclusive_fluents`` (one event per step, as all games here) never shows ``wood & iron
  & factory`` in one step, and a BFS over every valuation would put all of Minecraft's
  ``make_bridge`` states at distance 1 from acceptance (flat potentials, no shaping at all). """

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from functools import partial
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from rbil_jax.automata.dfa import DFA, distance_to_accept

TERMINATE_MODES = ("accept_or_fail", "accept", "fail", "never")
SHAPING_MODES = ("potential", "progress", "none")


# --------------------------------------------------------------------------------------------
# symbols and alphabet alignment (host)
# --------------------------------------------------------------------------------------------


def fluent_bits(fluents: jax.Array) -> jax.Array:
    """``int32[...]`` symbol of ``bool[..., k]`` fluents: ``sum(f_i << i)`` (0 when ``k == 0``).

    The ``k`` bits are OR-ed one by one (``k`` is static and small) rather than summed with a
    reduction: elementwise ops fuse into the table gather that reads the symbol, where a
    reduction is a kernel of its own on every step."""
    fluents = jnp.asarray(fluents)
    symbol = jnp.zeros(fluents.shape[:-1], jnp.int32)
    for i in range(fluents.shape[-1]):
        symbol = symbol | (fluents[..., i].astype(jnp.int32) << i)
    return symbol


def align_dfa(dfa: DFA, fluent_names: Sequence[str]) -> DFA:
    """``dfa`` re-indexed to the symbol space of ``fluent_names`` (host).

    The DFA's fluents must be a subset of ``fluent_names`` (any order). The result has
    ``2**len(fluent_names)`` columns; column ``s`` is the DFA's column for the projection of
    ``s`` onto the DFA's own fluents, so fluents it does not mention are ignored.

    Raises:
      ValueError: a DFA fluent that is not in ``fluent_names`` (named), or a too-large alphabet.
    """
    names = tuple(fluent_names)
    missing = [f for f in dfa.fluents if f not in names]
    if missing:
        raise ValueError(
            f"DFA fluent(s) {missing} are not fluents of the environment; env fluents: {names}"
        )
    if tuple(dfa.fluents) == names:
        return dfa.numpy()
    if len(names) > 20:
        raise ValueError(f"{len(names)} env fluents give a table too wide (2**{len(names)})")
    pos = [names.index(f) for f in dfa.fluents]  # DFA bit j <- env bit pos[j]
    s = np.arange(1 << len(names), dtype=np.int64)
    cols = np.zeros_like(s)
    for j, p in enumerate(pos):
        cols |= ((s >> p) & 1) << j
    d = dfa.numpy()
    return DFA.create(d.transitions[:, cols], d.accepting, int(d.initial), names)


def feasible_symbols(env: Any, k: int) -> list[int] | None:
    """The symbols ``env`` can emit over its ``k`` fluents: ``[0, 1, 2, 4, ...]`` (no fluent or
    exactly one) if ``env.exclusive_fluents`` is true (one event per transition, as in the grid
    games and Breakout), else ``None`` (any valuation)."""
    if getattr(env, "exclusive_fluents", False):
        return [0] + [1 << i for i in range(k)]
    return None


def feasible_words(env: Any, fluents: Sequence[str]) -> DFA | None:
    """The words over ``fluents`` (``env``'s, in this order) that ``env``'s episodes can
    produce as far as it declares them, as a DFA accepting exactly those: with
    ``env.exclusive_fluents`` at most one fluent per step, with ``env.once_fluents`` each
    fluent on at most one step; ``None`` when it declares neither (every word). Its states
    are the sets of fluents seen so far, and a rejecting sink.

    Raises:
      ValueError: ``fluents`` are not ``env``'s fluent names.
    """
    fluents = tuple(fluents)
    if sorted(fluents) != sorted(getattr(env, "fluent_names", ())):
        raise ValueError(f"fluents {list(fluents)} are not the env's {list(env.fluent_names)}")
    exclusive = bool(getattr(env, "exclusive_fluents", False))
    once = bool(getattr(env, "once_fluents", False))
    if not (exclusive or once):
        return None
    k = len(fluents)
    seen = 1 << k if once else 1  # the states: the fluents seen so far (one without "once")
    dead = seen
    table = np.full((seen + 1, 1 << k), dead, np.int64)
    for q in range(seen):
        for s in feasible_symbols(env, k) or range(1 << k):
            if not (once and q & s):
                table[q, s] = q | s if once else q
    return DFA.create(table, [True] * seen + [False], 0, fluents)


def potentials(dfa: DFA, reward: float, symbols: Sequence[int] | None = None) -> np.ndarray:
    """``float32[Q]`` temprl potentials ``r * (L(q0) - L(q)) / L(q0)`` (see module docstring);
    ``L`` counts only ``symbols`` (default all; see :func:`feasible_symbols`)."""
    dist = distance_to_accept(dfa, symbols).astype(np.int64)
    sink = dist < 0
    far = int(dist[~sink].max()) if (~sink).any() else 0
    dist = np.where(sink, far + 1, dist)
    l0 = int(dist[int(np.asarray(dfa.initial))])
    if l0 == 0:
        return np.zeros(dist.shape, np.float32)
    return (float(reward) * (l0 - dist) / l0).astype(np.float32)


# --------------------------------------------------------------------------------------------
# the bolt (host description) and its device tables
# --------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True, eq=False)
class RestrainingBolt:
    """A restraining bolt: goal DFAs with rewards, shaping and termination options (host).

    Attributes:
      goals: sequence of ``(dfa, reward)``; each DFA over (a subset of) the env's fluents.
      shaping: ``True``/``"potential"`` (policy-invariant potential-based shaping on the DFA
        distance to acceptance), ``"progress"`` (the same potentials, never undone; see the
        module docstring) or ``False``/``"none"``.
      fail_reward: reward paid once when a goal's DFA enters a rejecting sink (e.g. ``-1``).
      terminate_on: one of ``"accept_or_fail" | "accept" | "fail" | "never"``.
      gamma: discount of the shaping term ``gamma * phi(q') - phi(q)``; use the learner's.

    Raises:
      ValueError: no goals, a non-DFA goal, a non-finite reward, an unknown ``terminate_on``,
        or ``gamma`` outside ``[0, 1]``.
    """

    goals: Sequence[tuple[DFA, float]]
    shaping: bool | str = True
    terminate_on: str = "accept_or_fail"
    gamma: float = 0.99
    fail_reward: float = 0.0

    def __post_init__(self):
        goals = tuple((d, float(r)) for d, r in self.goals)
        if not goals:
            raise ValueError("a RestrainingBolt needs at least one (dfa, reward) goal")
        for i, (d, r) in enumerate(goals):
            if not isinstance(d, DFA):
                raise ValueError(f"goal {i}: expected a DFA, got {type(d).__name__}")
            if not np.isfinite(r):
                raise ValueError(f"goal {i}: reward must be finite, got {r}")
        if self.terminate_on not in TERMINATE_MODES:
            raise ValueError(
                f"unknown terminate_on {self.terminate_on!r}; valid: {list(TERMINATE_MODES)}"
            )
        mode = {True: "potential", False: "none"}.get(self.shaping, self.shaping)
        if mode not in SHAPING_MODES:
            raise ValueError(f"unknown shaping {self.shaping!r}; valid: True, False, "
                             f"{list(SHAPING_MODES)}")
        object.__setattr__(self, "shaping", mode)
        if not np.isfinite(float(self.fail_reward)):
            raise ValueError(f"fail_reward must be finite, got {self.fail_reward}")
        object.__setattr__(self, "fail_reward", float(self.fail_reward))
        if not 0.0 <= float(self.gamma) <= 1.0:
            raise ValueError(f"gamma must be in [0, 1], got {self.gamma}")
        object.__setattr__(self, "goals", goals)
        object.__setattr__(self, "gamma", float(self.gamma))

    @property
    def n_goals(self) -> int:
        return len(self.goals)

    def tables(
        self, fluent_names: Sequence[str], symbols: Sequence[int] | None = None
    ) -> BoltTables:
        """Device tables of this bolt over the env alphabet ``fluent_names`` (see
        :func:`align_dfa`); goals padded to a common number of states. ``symbols``: the
        symbols the env can emit (shaping distances count only those; default all)."""
        dfas = [align_dfa(d, fluent_names) for d, _ in self.goals]
        rewards = np.array([r for _, r in self.goals], np.float32)
        n_states = tuple(d.n_states for d in dfas)
        qmax, n_sym, g = max(n_states), 1 << len(tuple(fluent_names)), len(dfas)
        trans = np.zeros((g, qmax, n_sym), np.int32)
        acc = np.zeros((g, qmax), bool)
        sink = np.zeros((g, qmax), bool)
        pot = np.zeros((g, qmax), np.float32)
        for i, d in enumerate(dfas):
            n = d.n_states
            trans[i, :n] = d.transitions
            trans[i, n:] = np.arange(n, qmax)[:, None]  # unreachable padding: self-loops
            acc[i, :n] = d.accepting
            sink[i, :n] = distance_to_accept(d) < 0
            if self.shaping != "none":
                pot[i, :n] = potentials(d, rewards[i], symbols)
        return BoltTables(
            transitions=jnp.asarray(trans),
            accepting=jnp.asarray(acc),
            sink=jnp.asarray(sink),
            potential=jnp.asarray(pot),
            initial=jnp.asarray([int(d.initial) for d in dfas], jnp.int32),
            rewards=jnp.asarray(rewards),
            n_states=n_states,
            gamma=self.gamma,
            shaping=self.shaping != "none",
            terminate_on=self.terminate_on,
            shaping_mode=self.shaping,
            fail_reward=self.fail_reward,
        )


@struct.dataclass
class BoltTables:
    """The bolt as device arrays (a pytree; config fields static).

    Attributes:
      transitions: ``int32[G, Qmax, 2**k]``.
      accepting, sink: ``bool[G, Qmax]``.
      potential: ``float32[G, Qmax]`` (zeros without shaping).
      initial: ``int32[G]``; rewards: ``float32[G]``.
      n_states: static ``tuple[int, ...]``, each goal's real number of states.
    """

    transitions: jax.Array
    accepting: jax.Array
    sink: jax.Array
    potential: jax.Array
    initial: jax.Array
    rewards: jax.Array
    n_states: tuple[int, ...] = struct.field(pytree_node=False)
    gamma: float = struct.field(pytree_node=False, default=0.99)
    shaping: bool = struct.field(pytree_node=False, default=True)
    terminate_on: str = struct.field(pytree_node=False, default="accept_or_fail")
    shaping_mode: str = struct.field(pytree_node=False, default="potential")
    fail_reward: float = struct.field(pytree_node=False, default=0.0)

    @property
    def n_goals(self) -> int:
        return len(self.n_states)


@struct.dataclass
class BoltState:
    """Per-episode bolt state: ``q`` ``int32[G]`` DFA states, ``paid`` ``bool[G]`` whether each
    goal's reward has been paid this episode."""

    q: jax.Array
    paid: jax.Array


def bolt_reset(tables: BoltTables) -> BoltState:
    """The bolt state at the start of an episode (initial DFA states, nothing paid)."""
    return BoltState(q=tables.initial, paid=jnp.zeros(tables.initial.shape, bool))


def bolt_step(
    tables: BoltTables, state: BoltState, symbol: jax.Array
) -> tuple[BoltState, jax.Array, jax.Array, jax.Array]:
    """One bolt transition on ``symbol`` (``int32[]``).

    Returns ``(state', goal_reward float32[], accepted bool[], failed bool[])``: the reward of
    goals reaching acceptance for the first time this episode, whether all goals are accepting,
    and whether any goal is in a rejecting sink. One gather steps all goals. Shaping is applied
    by :func:`bolt_shaping` (it needs to know whether the episode ends).
    """
    g = jnp.arange(tables.initial.shape[0])
    q_next = tables.transitions[g, state.q, symbol]
    acc = tables.accepting[g, q_next]
    first = jnp.logical_and(acc, jnp.logical_not(state.paid))
    reward = jnp.sum(jnp.where(first, tables.rewards, 0.0)).astype(jnp.float32)
    failed = jnp.any(tables.sink[g, q_next])
    if tables.fail_reward:
        newly = jnp.logical_and(tables.sink[g, q_next], jnp.logical_not(tables.sink[g, state.q]))
        reward = reward + jnp.float32(tables.fail_reward) * jnp.any(newly)
    new = BoltState(q=q_next, paid=jnp.logical_or(state.paid, acc))
    return new, reward, jnp.all(acc), failed


def bolt_shaping(
    tables: BoltTables, q: jax.Array, q_next: jax.Array, episode_ends: jax.Array
) -> jax.Array:
    """``float32[]`` shaping ``sum_g gamma * phi_g(q'_g) - phi_g(q_g)``, with ``phi(q') = 0``
    when the episode ends on this step (see module docstring)."""
    if not tables.shaping:
        return jnp.float32(0.0)
    g = jnp.arange(q.shape[0])
    phi = tables.potential[g, q]
    if tables.shaping_mode == "progress":
        # never undone: a sink keeps the potential reached, the episode's end does not zero it
        phi_next = jnp.where(tables.sink[g, q_next], phi, tables.potential[g, q_next])
        return jnp.sum(phi_next - phi).astype(jnp.float32)
    phi_next = jnp.where(episode_ends, 0.0, tables.potential[g, q_next])
    return jnp.sum(tables.gamma * phi_next - phi).astype(jnp.float32)


def bolt_terminates(tables: BoltTables, accepted: jax.Array, failed: jax.Array) -> jax.Array:
    """``bool[]`` whether the bolt ends the episode under ``tables.terminate_on``."""
    mode = tables.terminate_on
    if mode == "never":
        return jnp.bool_(False)
    if mode == "accept":
        return accepted
    if mode == "fail":
        return failed
    return jnp.logical_or(accepted, failed)


def dfa_size(tables: BoltTables) -> int:
    """The number of joint DFA states ``prod_g Q_g`` (the range of :func:`dfa_index`)."""
    return int(np.prod(tables.n_states))


def dfa_index(tables: BoltTables, q: jax.Array) -> jax.Array:
    """``int32[...]``: the joint index of goal states ``q`` ``int32[..., G]``, mixed radix
    with goal 0 the least significant digit: ``q_0 + Q_0 * (q_1 + Q_1 * ...)``."""
    index = jnp.zeros(q.shape[:-1], jnp.int32)
    for g in reversed(range(tables.n_goals)):
        index = index * tables.n_states[g] + q[..., g].astype(jnp.int32)
    return index


def dfa_states(tables: BoltTables, index: jax.Array) -> jax.Array:
    """``int32[..., G]``: the goal states of joint index ``index`` ``int32[...]`` (the inverse
    of :func:`dfa_index`)."""
    index = jnp.asarray(index, jnp.int32)
    out = []
    for n in tables.n_states:
        out.append(index % n)
        index = index // n
    return jnp.stack(out, axis=-1)


def dfa_one_hot(tables: BoltTables, q: jax.Array) -> jax.Array:
    """``float32[sum Q_g]``: one-hot of each goal's DFA state, concatenated."""
    return jnp.concatenate(
        [jax.nn.one_hot(q[i], n, dtype=jnp.float32) for i, n in enumerate(tables.n_states)]
    )


# --------------------------------------------------------------------------------------------
# the wrapper
# --------------------------------------------------------------------------------------------


@struct.dataclass
class BoltEnvState:
    """State of a bolted env: the wrapped env's state and the bolt's."""

    env_state: Any
    bolt: BoltState


def bolt_sensors(
    env: Any, bolt: Any, fluents_fn: Callable[[Any], jax.Array] | None,
    fluent_names: Sequence[str] | None,
) -> tuple[Callable[[Any], jax.Array], tuple[str, ...]]:
    """The bolt's sensors on ``env``: ``(fluents_fn, fluent names)``, validated (shared by
    :class:`BoltWrapper` and :class:`BraxBoltWrapper`).

    Raises:
      ValueError: ``bolt`` is not a :class:`RestrainingBolt`, no sensors, mismatched or
        malformed fluent names.
    """
    if not isinstance(bolt, RestrainingBolt):
        raise ValueError(f"bolt must be a RestrainingBolt, got {type(bolt).__name__}")
    if fluents_fn is None:
        if not hasattr(env, "fluents") or not hasattr(env, "fluent_names"):
            raise ValueError(
                f"{type(env).__name__} has no fluents(state)/fluent_names; pass fluents_fn "
                "and fluent_names"
            )
        fluents_fn = env.fluents
        names = tuple(env.fluent_names) if fluent_names is None else tuple(fluent_names)
        if fluent_names is not None and names != tuple(env.fluent_names):
            raise ValueError(
                f"fluent_names {names} differ from the env's {tuple(env.fluent_names)}"
            )
    else:
        if fluent_names is None:
            raise ValueError("fluents_fn needs fluent_names (the names of its k outputs)")
        names = tuple(fluent_names)
    if len(set(names)) != len(names) or not all(isinstance(f, str) and f for f in names):
        raise ValueError(f"fluent names must be distinct non-empty strings, got {names}")
    return fluents_fn, names


class BoltWrapper:
    """An env (gymnax >= 1.0 API) with a restraining bolt attached; itself such an env.

    Args:
      env: the wrapped env. Ours provide ``fluent_names`` and ``fluents(state)``; for any other
        env (e.g. gymnax's) pass ``fluents_fn`` and ``fluent_names``.
      bolt: the :class:`RestrainingBolt`.
      fluents_fn: ``state -> bool[k]``, the fluents of the transition that led to ``state``.
      fluent_names: the names of those ``k`` fluents (bit order).

    Observations are ``float32[obs_dim + sum_g Q_g]``: the env observation flattened, then a
    one-hot of each goal's DFA state. ``step`` steps the env with ``step_env`` (no auto-reset),
    so the bolt sees the fluents of the episode's last transition even when the env would reset
    on it, combines env and bolt termination, then auto-resets both.

    ``info`` of ``step``/``step_env`` holds, besides the env's own keys: ``fluents`` bool[k],
    ``dfa_state`` int32[G] (after the transition), ``goal_reached`` bool[G] (DFAs accepting
    after the transition; at an episode's end this is its verdict), ``success`` bool[] (all
    goals accepting after the transition), ``failed`` and ``failure`` bool[] (the same value:
    a goal's DFA is in a rejecting sink), ``goal_reward`` float32[] (goal rewards and
    ``fail_reward`` of the step), ``shaping`` float32[], ``unshaped_reward`` float32[] (env +
    goal reward), ``terminated``, ``truncated``, ``final_observation`` (``step`` only). Episode
    statistics: :class:`rbil_jax.envs.wrappers.LogWrapper`.

    Raises:
      ValueError: no fluent sensors, mismatched ``fluent_names``, or a goal DFA over a fluent
        the env lacks.
    """

    def __init__(
        self,
        env: Any,
        bolt: RestrainingBolt,
        fluents_fn: Callable[[Any], jax.Array] | None = None,
        fluent_names: Sequence[str] | None = None,
    ):
        fluents_fn, names = bolt_sensors(env, bolt, fluents_fn, fluent_names)
        self.env = env
        self.bolt = bolt
        self.fluent_names: tuple[str, ...] = names
        self._fluents_fn = fluents_fn
        self.tables = bolt.tables(names, feasible_symbols(env, len(names)))

    # ------------------------------------------------------------------ passthrough
    @property
    def name(self) -> str:
        return f"Bolt({getattr(self.env, 'name', type(self.env).__name__)})"

    @property
    def default_params(self) -> Any:
        return self.env.default_params

    @property
    def num_actions(self) -> int:
        return self.env.num_actions

    @property
    def dfa_one_hot_size(self) -> int:
        """Length of the trailing DFA-state one-hot block of the observation (``sum_g Q_g``)."""
        return int(sum(self.tables.n_states))

    @property
    def dfa_size(self) -> int:
        """Joint DFA states ``prod_g Q_g`` (:func:`dfa_index`)."""
        return dfa_size(self.tables)

    @property
    def tabular_size(self) -> int:
        """The tabular protocol (:mod:`rbil_jax.envs.base`): the wrapped env's
        ``tabular_size`` times :attr:`dfa_size`."""
        return int(self.env.tabular_size) * self.dfa_size

    def tabular_index(self, obs: jax.Array) -> jax.Array:
        """``int32[...]`` of bolted observations ``[..., D]``: ``s * dfa_size + q``, ``s`` the
        wrapped env's ``tabular_index`` of the observation's env part and ``q`` the
        :func:`dfa_index` of its DFA one-hot block."""
        return self._joint_index(obs, self.env.tabular_index)

    @property
    def markov_size(self) -> int:
        """The Markov index's size (:mod:`rbil_jax.envs.base`): the wrapped env's
        ``markov_size`` times :attr:`dfa_size` (an ``AttributeError`` when it has none)."""
        return int(self.env.markov_size) * self.dfa_size

    def markov_index(self, obs: jax.Array) -> jax.Array:
        """``int32[...]`` of bolted observations ``[..., D]``: ``s * dfa_size + q`` as
        :meth:`tabular_index`, ``s`` the wrapped env's ``markov_index``."""
        return self._joint_index(obs, self.env.markov_index)

    def _joint_index(self, obs: jax.Array, env_index: Callable[[jax.Array], jax.Array]
                     ) -> jax.Array:
        """``env_index`` of the observation's env part times :attr:`dfa_size`, plus the
        :func:`dfa_index` of its DFA one-hot block."""
        from rbil_jax.envs.base import one_hot_index

        d = obs.shape[-1] - self.dfa_one_hot_size
        s = jnp.asarray(env_index(obs[..., :d]), jnp.int32)
        return s * self.dfa_size + one_hot_index(obs, self.tables.n_states, offset=d)

    def with_env(self, env: Any) -> BoltWrapper:
        """This bolt, with the same sensors, over ``env``, an env whose states are the
        wrapped env's (e.g. a wrapper that adds to ``info``)."""
        return BoltWrapper(env, self.bolt, self._fluents_fn, self.fluent_names)

    def action_space(self, params: Any = None) -> Any:
        return self.env.action_space(self._params(params))

    def observation_space(self, params: Any = None) -> Any:
        from rbil_jax.envs.base import Box

        inner = self.env.observation_space(self._params(params))
        dim = int(np.prod(inner.shape)) + sum(self.tables.n_states)
        return Box(0.0, 1.0, (dim,), jnp.float32) if _unit_box(inner) else Box(
            -jnp.inf, jnp.inf, (dim,), jnp.float32
        )

    def fluents(self, state: BoltEnvState) -> jax.Array:
        """``bool[k]`` fluents of the transition that led to ``state`` (the wrapped env's)."""
        return jnp.asarray(self._fluents_fn(state.env_state), bool)

    def render(self, state: BoltEnvState, params: Any = None) -> Any:
        return self.env.render(state.env_state, self._params(params))

    def is_truncated(self, state: BoltEnvState, params: Any) -> jax.Array:
        return jnp.asarray(self.env.is_truncated(state.env_state, params), bool)

    def _params(self, params: Any) -> Any:
        return self.env.default_params if params is None else params

    def _obs(self, obs: jax.Array, q: jax.Array) -> jax.Array:
        flat = jnp.reshape(obs, (-1,)).astype(jnp.float32)
        return jnp.concatenate([flat, dfa_one_hot(self.tables, q)])

    # ------------------------------------------------------------------ no auto-reset
    def reset_env(self, key: jax.Array, params: Any) -> tuple[jax.Array, BoltEnvState]:
        obs, env_state = self.env.reset_env(key, params)
        bstate = bolt_reset(self.tables)
        return self._obs(obs, bstate.q), BoltEnvState(env_state=env_state, bolt=bstate)

    def step_env(
        self, key: jax.Array, state: BoltEnvState, action: jax.Array, params: Any
    ) -> tuple[jax.Array, BoltEnvState, jax.Array, jax.Array, dict[str, Any]]:
        """One transition without auto-reset: env ``step_env``, bolt step on its fluents,
        combined termination; ``(obs, state, reward, terminated, info)``."""
        inner_obs, new_state, reward, terminated, info = self._transition(
            key, state, action, params
        )
        return self._obs(inner_obs, new_state.bolt.q), new_state, reward, terminated, info

    def _transition(
        self, key: jax.Array, state: BoltEnvState, action: jax.Array, params: Any
    ) -> tuple[jax.Array, BoltEnvState, jax.Array, jax.Array, dict[str, Any]]:
        """:meth:`step_env` with the wrapped env's own observation (not yet extended)."""
        obs, env_state, reward, env_term, info = self.env.step_env(
            key, state.env_state, action, params
        )
        fl = jnp.asarray(self._fluents_fn(env_state), bool)
        bstate, goal_r, accepted, failed = bolt_step(self.tables, state.bolt, fluent_bits(fl))
        terminated = jnp.logical_or(
            jnp.asarray(env_term, bool), bolt_terminates(self.tables, accepted, failed)
        )
        truncated = jnp.logical_and(
            jnp.logical_not(terminated),
            jnp.asarray(self.env.is_truncated(env_state, params), bool),
        )
        ends = jnp.logical_or(terminated, truncated)
        shaping = bolt_shaping(self.tables, state.bolt.q, bstate.q, ends)
        unshaped = jnp.asarray(reward, jnp.float32) + goal_r
        new_state = BoltEnvState(env_state=env_state, bolt=bstate)
        g = jnp.arange(bstate.q.shape[0])
        info = {
            **info,
            "fluents": fl,
            "dfa_state": bstate.q,
            "goal_reached": self.tables.accepting[g, bstate.q],
            "success": accepted,
            "failed": failed,
            "failure": failed,
            "goal_reward": goal_r,
            "shaping": shaping,
            "unshaped_reward": unshaped,
            "terminated": terminated,
            "truncated": truncated,
        }
        return obs, new_state, unshaped + shaping, terminated, info

    # ------------------------------------------------------------------ auto-reset
    @partial(jax.jit, static_argnums=(0,))
    def reset(self, key: jax.Array, params: Any = None) -> tuple[jax.Array, BoltEnvState]:
        return self.reset_env(key, self._params(params))

    @partial(jax.jit, static_argnums=(0,))
    def step(
        self, key: jax.Array, state: BoltEnvState, action: jax.Array, params: Any = None
    ) -> tuple[jax.Array, BoltEnvState, jax.Array, jax.Array, jax.Array, dict[str, Any]]:
        """One transition with auto-reset (see the class docstring for ``info``).

        The reset selects only what differs: the wrapped env's state and observation (its
        ``reset_env``) and the bolt's constant initial state; the extended observation is built
        once, from the selected parts."""
        params = self._params(params)
        key_step, key_reset = jax.random.split(key)
        inner_st, state_st, reward, terminated, info = self._transition(
            key_step, state, action, params
        )
        truncated = info["truncated"]
        done = jnp.logical_or(terminated, truncated)
        inner_re, env_re = self.env.reset_env(key_reset, params)
        env_out = jax.tree.map(lambda r, s: jax.lax.select(done, r, s), env_re, state_st.env_state)
        q0 = self.tables.initial
        state_out = BoltEnvState(
            env_state=env_out,
            bolt=BoltState(
                q=jnp.where(done, q0, state_st.bolt.q),
                paid=jnp.logical_and(jnp.logical_not(done), state_st.bolt.paid),
            ),
        )
        obs_out = self._obs(jnp.where(done, inner_re, inner_st), state_out.bolt.q)
        info = {**info, "final_observation": self._obs(inner_st, state_st.bolt.q)}
        return obs_out, state_out, reward, terminated, truncated, info


def _unit_box(space: Any) -> bool:
    try:
        return bool(np.all(np.asarray(space.low) >= 0) and np.all(np.asarray(space.high) <= 1))
    except (AttributeError, TypeError):
        return False


# --------------------------------------------------------------------------------------------
# the brax wrapper
# --------------------------------------------------------------------------------------------


@struct.dataclass
class BraxBoltPipelineState:
    """``pipeline_state`` of a :class:`BraxBoltWrapper` state: the wrapped env's pipeline state
    and ``first`` (``bool[]``), true only in a state produced by ``reset``.

    brax's ``AutoResetWrapper`` restores ``pipeline_state`` and ``obs`` (from its ``first_*``
    copies) when an episode ends but leaves ``state.info`` as it was; ``first`` travels in the
    pipeline state, so it comes back true on an auto-reset and tells the bolt to restart its
    DFA state from the episode's start: ``start_q`` (``int32[G]``), drawn by ``reset`` under
    the wrapper's ``dfa_start_share`` (None without one: the initial states).
    """

    env: Any
    first: jax.Array
    start_q: jax.Array | None = None


class BraxBoltWrapper:
    """A brax env (``brax.envs.base.Env``) with a restraining bolt attached; itself a brax
    ``Wrapper`` (the class is built on first use so that ``rbil_jax.bolt`` does not import brax;
    ``BraxBoltWrapper(env, bolt)`` returns an instance of it).

    The bolt logic is that of :class:`BoltWrapper`, through the same pure functions
    (:func:`bolt_step`, :func:`bolt_shaping`, :func:`bolt_terminates`): the symbol of a step is
    :func:`fluent_bits` of the env's fluents after it; reward = env reward + the bolt's reward
    of the step (goal rewards, and the bolt's ``fail_reward`` once, on the step a goal's DFA
    enters a rejecting sink) + shaping; ``done`` = env done or bolt termination
    (``terminate_on``); shaping sets ``phi(q') = 0`` on any step with ``done``. Set brax's
    ``episode_length`` to at least the env's own horizon so every episode end is one the bolt
    sees (else the last shaping term is ``gamma phi(q') - phi(q)``).

    Args:
      env: the brax env; ours provide ``fluent_names`` and ``fluents(state)``, for others pass
        ``fluents_fn`` (``brax State -> bool[k]``) and ``fluent_names``. Its ``obs`` must be a
        flat ``float32[d]`` array.
      bolt: the :class:`RestrainingBolt` (its ``fail_reward``: a negative value counters PPO's
        "fail fast to stop paying the step cost").
      dfa_start_share: the share of episodes (by ``reset``'s key) that start each goal's DFA
        in a state drawn uniformly from its live ones (reachable from the initial state,
        neither accepting nor a rejecting sink) instead of the initial one: an exploration
        start for training, so that a policy head of a later DFA state learns its sub-goal
        without first reaching that state (0, the default: every episode starts at the
        initial states; evaluate with 0).

    State layout: ``obs`` is ``float32[d + sum_g Q_g]`` (env obs, then one-hot of each goal's
    DFA state); ``pipeline_state`` is a :class:`BraxBoltPipelineState`; ``info`` gains
    ``dfa_state`` int32[G] (after the step; on the step that ends an episode it is that
    episode's final state, the verdict), ``bolt_paid`` bool[G], ``goal_reached`` bool[G],
    ``bolt_failed`` bool[], ``fluents`` bool[k]; ``metrics`` gains ``goal_reward`` (the
    bolt's reward of the step: goal rewards and ``fail_reward``), ``shaping``,
    ``bolt_accepted`` (1.0 on the step all goals accept) and ``bolt_failed`` (1.0 on the step
    a goal fails), so brax's episode metrics sum them per episode.

    Raises:
      ValueError: no fluent sensors, bad names, a DFA over a fluent the env lacks, a
        ``dfa_start_share`` outside ``[0, 1]``.
    """

    _cls: Any = None

    def __new__(cls, env: Any, bolt: RestrainingBolt, fluents_fn: Any = None,
                fluent_names: Sequence[str] | None = None, dfa_start_share: float = 0.0) -> Any:
        if BraxBoltWrapper._cls is None:
            BraxBoltWrapper._cls = _make_brax_bolt_class()
        return BraxBoltWrapper._cls(env, bolt, fluents_fn, fluent_names, dfa_start_share)


def live_states(tables: BoltTables) -> np.ndarray:
    """``bool[G, Qmax]``: each goal's DFA states reachable from its initial state (on the
    tables' symbols) that are neither accepting nor a rejecting sink."""
    trans = np.asarray(tables.transitions)
    live = np.zeros(trans.shape[:2], bool)
    for g, n in enumerate(tables.n_states):
        seen, todo = {int(tables.initial[g])}, [int(tables.initial[g])]
        while todo:
            nxt = {int(x) for x in trans[g, todo.pop()]} - seen
            seen |= nxt
            todo.extend(nxt)
        for q in seen:
            live[g, q] = q < n and not (bool(tables.accepting[g, q]) or bool(tables.sink[g, q]))
    return live


class _BraxBolt:
    """The methods of :class:`BraxBoltWrapper`, mixed into brax's ``Wrapper`` on first use."""

    def __init__(self, env, bolt, fluents_fn, fluent_names, dfa_start_share):
        super().__init__(env)
        share = float(dfa_start_share)
        if not 0.0 <= share <= 1.0:
            raise ValueError(f"dfa_start_share must be in [0, 1], got {dfa_start_share!r}")
        fluents_fn, names = bolt_sensors(env, bolt, fluents_fn, fluent_names)
        self.bolt = bolt
        self.fluent_names = names
        self._fluents_fn = fluents_fn
        self.tables = bolt.tables(names, feasible_symbols(env, len(names)))
        self._n_q = int(sum(self.tables.n_states))
        self.dfa_start_share = share
        live = live_states(self.tables)  # a goal without live states keeps its initial one
        self._start_logits = jnp.asarray(np.where(live, 0.0, -np.inf), jnp.float32)
        self._has_live = jnp.asarray(live.any(axis=1))

    def _start(self, rng: jax.Array) -> BoltState:
        """The bolt state an episode starts in (:class:`BraxBoltWrapper`'s ``dfa_start_share``)."""
        init = bolt_reset(self.tables)
        k_coin, k_q = jax.random.split(rng)
        drawn = jax.random.categorical(k_q, self._start_logits, axis=-1).astype(jnp.int32)
        use = (jax.random.uniform(k_coin) < self.dfa_start_share) & self._has_live
        return BoltState(q=jnp.where(use, drawn, init.q), paid=init.paid)

    @property
    def observation_size(self) -> int:
        inner = self.env.observation_size
        if not isinstance(inner, int | np.integer):
            raise ValueError(f"BraxBoltWrapper needs a flat obs, got size {inner}")
        return int(inner) + self._n_q

    @property
    def dfa_one_hot_size(self) -> int:
        """Length of the trailing DFA-state one-hot block of ``obs`` (``sum_g Q_g``)."""
        return self._n_q

    def fluents(self, state: Any) -> jax.Array:
        """``bool[k]`` fluents of the last transition (of the wrapped env's state)."""
        from brax.envs.base import State

        ps = state.pipeline_state
        inner = state.replace(pipeline_state=ps.env) if isinstance(state, State) else ps
        return jnp.asarray(self._fluents_fn(inner), bool)

    def _obs(self, obs: jax.Array, q: jax.Array) -> jax.Array:
        return jnp.concatenate([jnp.asarray(obs, jnp.float32), dfa_one_hot(self.tables, q)])

    def reset(self, rng: jax.Array) -> Any:
        if self.dfa_start_share > 0:
            rng, k_start = jax.random.split(rng)
            b = self._start(k_start)
        else:
            b = bolt_reset(self.tables)
        s = self.env.reset(rng)
        g = jnp.arange(b.q.shape[0])
        zero = jnp.float32(0.0)
        info = {
            **s.info,
            "dfa_state": b.q,
            "bolt_paid": b.paid,
            "goal_reached": self.tables.accepting[g, b.q],
            "bolt_failed": jnp.bool_(False),
            "fluents": jnp.zeros((len(self.fluent_names),), bool),
        }
        metrics = {**s.metrics, "goal_reward": zero, "shaping": zero,
                   "bolt_accepted": zero, "bolt_failed": zero}
        start = b.q if self.dfa_start_share > 0 else None
        return s.replace(
            pipeline_state=BraxBoltPipelineState(env=s.pipeline_state, first=jnp.bool_(True),
                                                 start_q=start),
            obs=self._obs(s.obs, b.q), info=info, metrics=metrics,
        )

    def step(self, state: Any, action: jax.Array) -> Any:
        ps = state.pipeline_state
        init = bolt_reset(self.tables)
        first = ps.first
        start_q = init.q if ps.start_q is None else ps.start_q
        b = BoltState(
            q=jnp.where(first, start_q, state.info["dfa_state"]),
            paid=jnp.where(first, init.paid, state.info["bolt_paid"]),
        )
        env_obs = state.obs[: state.obs.shape[-1] - self._n_q]
        inner = self.env.step(state.replace(pipeline_state=ps.env, obs=env_obs), action)
        fl = jnp.asarray(self._fluents_fn(inner), bool)
        b2, goal_r, accepted, failed = bolt_step(self.tables, b, fluent_bits(fl))
        g = jnp.arange(b.q.shape[0])
        was_failed = jnp.any(self.tables.sink[g, b.q])
        newly_failed = failed & ~was_failed
        ends = (inner.done > 0) | bolt_terminates(self.tables, accepted, failed)
        shaping = bolt_shaping(self.tables, b.q, b2.q, ends)
        reward = jnp.asarray(inner.reward, jnp.float32) + goal_r + shaping
        info = {
            **inner.info,
            "dfa_state": b2.q,
            "bolt_paid": b2.paid,
            "goal_reached": self.tables.accepting[g, b2.q],
            "bolt_failed": failed,
            "fluents": fl,
        }
        newly_acc = accepted & ~jnp.all(self.tables.accepting[g, b.q])
        metrics = {**inner.metrics, "goal_reward": goal_r, "shaping": shaping,
                   "bolt_accepted": newly_acc.astype(jnp.float32),
                   "bolt_failed": newly_failed.astype(jnp.float32)}
        return inner.replace(
            pipeline_state=BraxBoltPipelineState(env=inner.pipeline_state,
                                                 first=jnp.bool_(False), start_q=ps.start_q),
            obs=self._obs(inner.obs, b2.q),
            reward=reward,
            done=ends.astype(jnp.float32),
            info=info,
            metrics=metrics,
        )

    def render(self, state: Any, *args: Any, **kwargs: Any) -> Any:
        ps = state.pipeline_state
        return self.env.render(ps.env if isinstance(ps, BraxBoltPipelineState) else ps,
                               *args, **kwargs)


def _make_brax_bolt_class() -> type:
    from brax.envs.base import Wrapper

    return type("BraxBoltWrapper", (_BraxBolt, Wrapper), {"__doc__": BraxBoltWrapper.__doc__,
                                                         "__module__": __name__})

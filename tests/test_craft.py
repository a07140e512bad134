"""Tests of the craft world (rbil_jax.envs.craft): the converted maps, the dynamics (walls,
items under the agent, task bits on the first step), the tabular index, the multi-task DFA
against each task's own, and the exact optimal reward per step against shortest paths and a
Monte-Carlo estimate."""

from __future__ import annotations

import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rbil_jax.automata.dfa import accepts_symbols
from rbil_jax.envs.base import make
from rbil_jax.envs.craft import (
    MAP_NAMES,
    TASK_BITS,
    TASK_ORDER,
    CraftEnv,
    convert_map,
    multitask_dfa,
    optimal_policy,
    parse_map,
    reward_per_step,
    task_dfas,
)
from rbil_jax.envs.minecraft import ITEMS

TINY = "XXXXXX\nXA..wX\nX.XX.X\nXt...X\nXXXXXX"  # wood at (1, 4), toolshed at (3, 1)


@pytest.mark.parametrize("name", MAP_NAMES)
def test_his_maps_as_converted(name):
    codes, start = parse_map(name)
    assert codes.shape == (41, 41) and start == (20, 20)
    assert (codes[0] == -1).all() and (codes[-1] == -1).all()
    assert (codes[:, 0] == -1).all() and (codes[:, -1] == -1).all()
    assert (codes[1:-1, 1:-1] >= 0).all()  # no inner walls
    count = {it: int((codes == 1 + ITEMS.index(it)).sum()) for it in ITEMS}
    assert count == {"wood": 5, "toolshed": 2, "workbench": 2, "grass": 5, "factory": 2,
                     "iron": 5, "gold": 2, "gem": 2}


def test_convert_map_and_errors():
    assert convert_map("XXX\nXAaX\nXhbX\n") == "XXX\nXAwX\nXEtX\n"
    with pytest.raises(ValueError, match="unknown craft map character"):
        convert_map("XAzX")
    with pytest.raises(ValueError, match="exactly one start"):
        parse_map("X..X\nX..X")
    with pytest.raises(ValueError, match="unknown craft map"):
        CraftEnv(map="M99")
    with pytest.raises(ValueError, match="n_tasks"):
        CraftEnv(map=TINY, n_tasks=99)


def test_dynamics_walls_items_and_task_bits():
    env, params = make("craft", map=TINY, n_tasks=3)
    assert env.fluent_names == ("wood", "toolshed") + TASK_BITS
    obs, s = env.reset(jax.random.PRNGKey(4), params)
    task = int(s.task)
    assert obs[-3:].tolist() == [float(i == task) for i in range(3)]
    assert int(env.tabular_index(obs)) == 30 + task  # 5 x 6 cells, then the start rows
    path = [(0, (1, 1), ()), (1, (1, 2), ()), (1, (1, 3), ()), (1, (1, 4), ("wood",)),
            (0, (1, 4), ("wood",)), (2, (2, 4), ()), (3, (2, 4), ())]
    for t, (a, cell, items) in enumerate(path):
        obs, s, r, term, trunc, info = env.step(jax.random.PRNGKey(t), s, a, params)
        assert (int(s.row), int(s.col)) == cell, (t, a)
        fl = dict(zip(env.fluent_names, np.asarray(info["fluents"]).tolist(), strict=True))
        assert [f for f in ("wood", "toolshed") if fl[f]] == list(items)
        bits = [fl[b] for b in TASK_BITS]
        assert bits == ([bool((task + 1) >> i & 1) for i in range(4)] if t == 0 else [False] * 4)
        assert int(info["task"]) == task and float(r) == 0.0 and not bool(term)
        assert obs[-3:].tolist() == [0.0] * 3
        assert int(env.tabular_index(obs)) == cell[0] * 6 + cell[1]
    single = CraftEnv(map=TINY)
    assert single.fluent_names == ("wood", "toolshed") and single.exclusive_fluents
    assert single.tabular_size == 30 and single.default_params.max_steps_in_episode == 1000


def test_multitask_dfa_follows_the_episodes_task():
    items = CraftEnv(map="M1").items
    dfas = task_dfas(items)
    union = multitask_dfa(dfas, items)
    assert union.n_states == 1 + sum(d.n_states for d in dfas)
    rng = np.random.default_rng(0)
    k = len(items)
    for task in range(10):
        for _ in range(30):
            word = [int(x) for x in rng.choice([0] + [1 << j for j in range(k)], size=12)]
            first = word[0] | ((task + 1) << k)
            assert bool(accepts_symbols(union, [[first] + word[1:]])[0]) == bool(
                accepts_symbols(dfas[task], [word])[0]), (task, word)
    assert not accepts_symbols(union, [[0, 1, 2, 4]])[0]  # no task bits: stays at the start


def test_optimal_reward_per_step_is_exact():
    env = CraftEnv(map=TINY)
    (plank,) = task_dfas(env.items, ["make_plank"])
    pol = optimal_policy(env, plank, 0.9)
    # greedy: 3 steps to the wood, 5 more to the toolshed (via the bottom corridor)
    assert reward_per_step(env, plank, pol, 0.0, 1000) == pytest.approx(1 / 8)
    assert reward_per_step(env, plank, pol, 0.0, 7) == 0.0  # cut off before the end
    exact = reward_per_step(env, plank, pol, 0.3, 200)
    # Monte Carlo of the same epsilon-greedy policy on the JAX env
    rows, cols = env.codes.shape
    n = 20_000
    trans = jnp.asarray(np.asarray(plank.transitions))
    policy = jnp.asarray(pol)

    def episode(key):
        def body(c, k):
            cell_r, cell_c, q, t, done, value = c
            k1, k2, k3 = jax.random.split(k, 3)
            a = jnp.where(jax.random.uniform(k1) < 0.3, jax.random.randint(k2, (), 0, 4),
                          policy[q, cell_r * cols + cell_c])
            s = env.step_env(k3, _state(cell_r, cell_c, t), a, env.default_params)[1]
            sym = jnp.sum(s.last_fluents * (1 << jnp.arange(len(env.items))))
            q2 = trans[q, sym]
            hit = ~done & jnp.asarray(plank.accepting)[q2]
            value = jnp.where(hit, 1.0 / (t + 1), value)
            return (s.row, s.col, q2, t + 1, done | hit, value), None

        init = (jnp.int32(1), jnp.int32(1), jnp.int32(int(plank.initial)), jnp.int32(0),
                jnp.bool_(False), jnp.float32(0.0))
        return jax.lax.scan(body, init, jax.random.split(key, 200))[0][-1]

    def _state(r, c, t):
        from rbil_jax.envs.craft import CraftState

        return CraftState(row=r, col=c, task=jnp.int32(0),
                          last_fluents=jnp.zeros(2, bool), time=t)

    mc = jax.jit(jax.vmap(episode))(jax.random.split(jax.random.PRNGKey(0), n))
    se = float(np.std(mc)) / np.sqrt(n)
    assert abs(float(np.mean(mc)) - exact) < 4 * se, (float(np.mean(mc)), exact, se)


def test_task_order_is_his():
    assert TASK_ORDER[0] == "make_plank" and TASK_ORDER[-1] == "get_gem"
    assert len(set(TASK_ORDER)) == 10
    for name, d in zip(TASK_ORDER, task_dfas(CraftEnv(map="M1").items), strict=True):
        assert not accepts_symbols(d, [[]])[0], name
    assert list(itertools.islice(MAP_NAMES, 2)) == ["M0", "M1"]

"""Tests of rbil_jax.prng (threefry keys with an unrolled hash): the same bits as JAX's default
keys for every draw, no loop in the compiled program, and the trainer's use of them (the same
run as with raw keys; raw keys for an env that cannot take them)."""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp
import pytest
from flax import struct
from toy_corridor import Corridor, CorridorState, a_then_b

import rbil_jax.prng as prng
from rbil_jax.bolt import BoltWrapper, RestrainingBolt
from rbil_jax.envs import make
from rbil_jax.learners.ppo import PPOConfig, _unrolled_keys_ok, make_train

RAW = jax.random.split(jax.random.PRNGKey(7), 6)

DRAWS = {
    "uniform": lambda k: jax.random.uniform(k, (7, 3)),
    "normal": lambda k: jax.random.normal(k, (5,)),
    "randint": lambda k: jax.random.randint(k, (9,), -3, 10),
    "choice": lambda k: jax.random.choice(k, 10, (4,), replace=False),
    "permutation": lambda k: jax.random.permutation(k, 17),
    "bits8": lambda k: jax.random.bits(k, (3, 2), jnp.uint8),
    "bits16": lambda k: jax.random.bits(k, (5,), jnp.uint16),
    "bits32": lambda k: jax.random.bits(k, (4,), jnp.uint32),
    "gumbel": lambda k: jax.random.gumbel(k, (64, 3)),
    "bernoulli": lambda k: jax.random.bernoulli(k, 0.3, (11,)),
    "categorical": lambda k: jax.random.categorical(k, jnp.log(jnp.arange(1.0, 6.0))),
    "scalar": lambda k: jax.random.uniform(k),
}


def test_threefry_hash_equals_jax():
    k = RAW[0]
    x1 = jnp.arange(10, dtype=jnp.uint32) * jnp.uint32(2654435761)
    x2 = jnp.arange(10, dtype=jnp.uint32)
    ours = prng.threefry2x32(k[0], k[1], x1, x2)
    theirs = jax.extend.random.threefry2x32_p.bind(k[0], k[1], x1, x2)
    chex.assert_trees_all_equal(tuple(ours), tuple(theirs))


@pytest.mark.parametrize("jit", [False, True])
@pytest.mark.parametrize("name", sorted(DRAWS))
def test_draws_equal_default_keys(name, jit):
    draw = jax.vmap(DRAWS[name])
    if jit:
        draw = jax.jit(draw)
    chex.assert_trees_all_equal(draw(prng.wrap(RAW)), draw(RAW))


@pytest.mark.parametrize("shape", [(), (2,), (3, 4)])
def test_split_and_fold_in_equal_default_keys(shape):
    key = prng.wrap(RAW[1])
    chex.assert_trees_all_equal(
        jax.random.key_data(jax.random.split(key, shape)), jax.random.split(RAW[1], shape)
    )
    chex.assert_trees_all_equal(
        jax.random.key_data(jax.random.fold_in(key, 12345)), jax.random.fold_in(RAW[1], 12345)
    )
    # keys split from the wrapped keys keep drawing the same bits
    sub = jax.random.split(key, 3)
    chex.assert_trees_all_equal(
        jax.vmap(DRAWS["uniform"])(sub),
        jax.vmap(DRAWS["uniform"])(jax.random.split(RAW[1], 3)),
    )


def test_wrap_keeps_the_batch_shape_and_rejects_other_data():
    keys = prng.wrap(RAW.reshape(2, 3, 2))
    assert keys.shape == (2, 3)
    with pytest.raises((TypeError, ValueError)):
        prng.wrap(jnp.zeros((4, 3), jnp.uint32))


def test_compiled_draws_have_no_loop():
    """The point of the module: on the CPU, JAX's own keys lower the hash as a while loop."""
    def draws(k):
        a, b = jax.random.split(k)
        return jax.random.randint(a, (64,), 0, 5), jax.random.uniform(b, (64,))

    ours = jax.jit(draws).lower(prng.wrap(RAW[2])).compile().as_text()
    theirs = jax.jit(draws).lower(RAW[2]).compile().as_text()
    assert " while(" not in ours
    if jax.default_backend() == "cpu":
        assert " while(" in theirs


def test_available_follows_the_partitionable_flag():
    assert prng.available() == bool(jax.config.jax_threefry_partitionable)


# ------------------------------------------------------------------------------ trainer


@struct.dataclass
class SlipState:
    pos: jax.Array
    last: jax.Array
    time: jax.Array


class RandomStartCorridor(Corridor):
    """The corridor with a random start (``randint``) and a random slip (``bernoulli``)."""

    def reset_env(self, key, params):
        pos = jax.random.randint(key, (), 0, self.length, dtype=jnp.int32)
        state = CorridorState(pos=pos, last=jnp.int32(0), time=jnp.int32(0))
        return self.obs(state), state

    def step_env(self, key, state, action, params):
        slip = jax.random.bernoulli(key, 0.2)
        action = jnp.where(slip, 2 - jnp.asarray(action, jnp.int32), action)
        return super().step_env(key, state, action, params)


@struct.dataclass
class KeyedState:
    key: jax.Array
    pos: jax.Array
    last: jax.Array
    time: jax.Array


class KeyInStateCorridor(Corridor):
    """Keeps its raw key in the state: typed keys would change the state's dtype."""

    def reset_env(self, key, params):
        state = KeyedState(key=key, pos=jnp.int32(0), last=jnp.int32(0), time=jnp.int32(0))
        return self.obs(state), state

    def step_env(self, key, state, action, params):
        obs, new, reward, term, info = super().step_env(key, state, action, params)
        new = KeyedState(key=key, pos=new.pos, last=new.last, time=new.time)
        return obs, new, reward, term, info


class RawWordsCorridor(RandomStartCorridor):
    """Reads the key's words by indexing (``key[0]``), which typed keys do not allow."""

    def reset_env(self, key, params):
        pos = (key[0] % self.length).astype(jnp.int32)
        state = CorridorState(pos=pos, last=jnp.int32(0), time=jnp.int32(0))
        return self.obs(state), state


CFG = PPOConfig(num_envs=8, num_steps=8, total_timesteps=8 * 8 * 3, update_epochs=2,
                num_minibatches=2)


def _bolted(env):
    return BoltWrapper(env, RestrainingBolt([(a_then_b(), 1.0)], gamma=0.99))


def test_the_games_take_unrolled_keys():
    for name in ("sapientino-omni", "minecraft-teleport", "breakout-ball"):
        env, params = make(name)
        assert _unrolled_keys_ok(env, params) == prng.available(), name


@pytest.mark.parametrize(
    "env", [RandomStartCorridor(5), _bolted(RandomStartCorridor(5))], ids=["corridor", "bolted"],
)
def test_trainer_hands_unrolled_keys_and_trains_exactly_as_with_raw_keys(env, monkeypatch):
    assert _unrolled_keys_ok(env, env.default_params) == prng.available()
    fast = jax.jit(make_train(CFG, env).train)(jax.random.PRNGKey(3))
    monkeypatch.setattr(prng, "available", lambda: False)
    assert not _unrolled_keys_ok(env, env.default_params)
    raw = jax.jit(make_train(CFG, env).train)(jax.random.PRNGKey(3))
    # every array of the result: params, optimiser state, env states, metrics
    chex.assert_trees_all_equal(jax.tree.leaves(fast), jax.tree.leaves(raw))


@pytest.mark.parametrize("env", [KeyInStateCorridor(4), RawWordsCorridor(4)],
                         ids=["key-in-state", "raw-words"])
def test_env_that_cannot_take_typed_keys_gets_raw_ones(env):
    assert not _unrolled_keys_ok(env, env.default_params)
    # the trainer builds with raw keys (typed ones would fail to trace, or change the state)
    out = jax.eval_shape(make_train(CFG, env).train, jax.random.PRNGKey(0))
    assert out.metrics["actor_loss"].shape == (CFG.num_updates,)

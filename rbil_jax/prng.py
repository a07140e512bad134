"""Threefry keys with an unrolled hash: the bits of JAX's default keys, cheaper on the CPU.

On the CPU, JAX lowers its Threefry-2x32 hash as a rolled loop of five iterations (to keep
compile times down), and XLA runs each iteration as separate small kernels. For the small
batched draws of an env step (a ``jax.random.split`` and a ``randint`` per step for 64 envs) the
loop's overhead costs more than the hash itself. :data:`UNROLLED_THREEFRY` is a PRNG
implementation (``jax.extend.random.define_prng_impl``) with the same key layout
(``uint32[2]``) and the same ``split``, ``fold_in`` and ``random_bits`` as JAX's
``threefry2x32`` in its default partitionable mode, with the twenty rounds written out in
``jnp``: every draw gives the same bits, the program has no loop. The trainer draws its
update's noise, env keys and permutations with such keys and hands them to the env
(:func:`rbil_jax.learners.ppo.make_train`); ``tests/test_prng.py`` checks the bits against JAX's.

It is used only where :func:`available` (``jax_threefry_partitionable`` is on, JAX's default),
as the draws of the other mode are laid out differently.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jax.extend.random import define_prng_impl, threefry_prng_impl

_ROTATIONS = ((13, 15, 26, 6), (17, 29, 16, 24))


def _rotl(x: jax.Array, d: int) -> jax.Array:
    return (x << np.uint32(d)) | (x >> np.uint32(32 - d))


def threefry2x32(
    k1: jax.Array, k2: jax.Array, x1: jax.Array, x2: jax.Array
) -> tuple[jax.Array, jax.Array]:
    """The Threefry-2x32 hash (20 rounds) of the counts ``(x1, x2)`` under the key ``(k1, k2)``.

    Args:
      k1, k2: ``uint32[]`` key words.
      x1, x2: ``uint32[...]`` count words, same shape.

    Returns:
      ``(uint32[...], uint32[...])``: the hashed words, as JAX's ``threefry2x32_p``.
    """
    ks = (k1, k2, k1 ^ k2 ^ np.uint32(0x1BD11BDA))
    x = [x1 + ks[0], x2 + ks[1]]
    for i in range(5):
        for r in _ROTATIONS[i % 2]:
            x[0] = x[0] + x[1]
            x[1] = _rotl(x[1], r) ^ x[0]
        x[0] = x[0] + ks[(i + 1) % 3]
        x[1] = x[1] + ks[(i + 2) % 3] + np.uint32(i + 1)
    return x[0], x[1]


def _counts(shape: tuple[int, ...]) -> tuple[jax.Array, jax.Array]:
    """The row-major index of each element of ``shape`` as (high, low) ``uint32`` words."""
    size = int(np.prod(shape, dtype=np.int64))
    if size >= 2**32:
        raise NotImplementedError(f"draws of 2**32 or more values: shape {shape}")
    lo = jax.lax.iota(jnp.uint32, size).reshape(shape)
    return jnp.zeros(shape, jnp.uint32), lo


def _split(key: jax.Array, shape: tuple[int, ...]) -> jax.Array:
    """``uint32[*shape, 2]``: the keys ``jax.random.split`` gives (partitionable mode)."""
    b1, b2 = threefry2x32(key[0], key[1], *_counts(tuple(shape)))
    return jnp.stack([b1, b2], axis=-1)


def _fold_in(key: jax.Array, data: jax.Array) -> jax.Array:
    """``uint32[2]``: the key ``jax.random.fold_in(key, data)`` gives."""
    count = threefry_prng_impl.seed(jnp.asarray(data, jnp.uint32))
    b1, b2 = threefry2x32(key[0], key[1], count[:1], count[1:])
    return jnp.concatenate([b1, b2])


_UINT = {8: jnp.uint8, 16: jnp.uint16, 32: jnp.uint32, 64: jnp.uint64}


def _random_bits(key: jax.Array, bit_width: int, shape: tuple[int, ...]) -> jax.Array:
    """``uint{bit_width}[*shape]``: the bits ``jax.random.bits`` gives (partitionable mode)."""
    if bit_width not in _UINT:
        raise TypeError(f"bit_width must be 8, 16, 32 or 64, got {bit_width}")
    b1, b2 = threefry2x32(key[0], key[1], *_counts(tuple(shape)))
    dtype = _UINT[bit_width]
    if bit_width == 64:
        return (b1.astype(dtype) << dtype(32)) | b2.astype(dtype)
    return (b1 ^ b2).astype(dtype)


UNROLLED_THREEFRY = define_prng_impl(
    key_shape=(2,),
    seed=threefry_prng_impl.seed,
    split=_split,
    random_bits=_random_bits,
    fold_in=_fold_in,
    name="threefry2x32_unrolled",
    tag="rbil_fry",
)


def available() -> bool:
    """Whether :data:`UNROLLED_THREEFRY` gives JAX's default bits (partitionable threefry)."""
    return bool(jax.config.jax_threefry_partitionable)


def wrap(raw: jax.Array) -> jax.Array:
    """Typed keys of :data:`UNROLLED_THREEFRY` from raw threefry key data.

    Args:
      raw: ``uint32[..., 2]`` (``jax.random.PRNGKey`` / ``split`` output, or the
        ``jax.random.key_data`` of default typed keys).

    Returns:
      A key array of shape ``raw.shape[:-1]`` whose draws equal those of ``raw``.
    """
    return jax.random.wrap_key_data(raw, impl=UNROLLED_THREEFRY)

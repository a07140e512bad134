"""A count-based exploration bonus over SimHash buckets of the observation (Tang et al. 2017,
"#Exploration"), as a piece a trainer composes.

Each observation is hashed by :func:`simhash` into one of ``2**bits`` buckets (behind a bolt the
observation ends with the DFA state's one-hot, so the counts are over (env features, DFA
state)). Every step that does not end an episode earns ``coef / sqrt(n)``, ``n`` the visits of
the new observation's bucket so far in the run.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np


@dataclasses.dataclass(frozen=True)
class Novelty:
    """The bonus's settings (``PPOConfig.novelty``).

    Attributes:
      coef: the bonus's scale (> 0); a trainer multiplies it by its regularisation schedule.
      bits: the hash's width: ``2**bits`` buckets, 1 to 24.

    Raises:
      ValueError: a non-positive ``coef`` or ``bits`` out of range.
    """

    coef: float
    bits: int = 20

    def __post_init__(self):
        if not (np.isfinite(self.coef) and self.coef > 0):
            raise ValueError(f"Novelty.coef must be > 0, got {self.coef}")
        if not (isinstance(self.bits, int | np.integer) and 1 <= self.bits <= 24):
            raise ValueError(f"Novelty.bits must be an integer in [1, 24], got {self.bits!r}")


def simhash(obs_size: int, bits: int) -> Callable[[jax.Array], jax.Array]:
    """SimHash (Charikar 2002): ``bucket(obs)`` maps ``float32[N, obs_size]`` (or ``bool``) to
    ``int32[N]`` in ``[0, 2**bits)``, bit ``i`` the sign of the observation's projection on the
    ``i``-th of ``bits`` fixed Gaussian directions (drawn from a fixed key, the same for every
    run). Observations at a small angle share a bucket; one-hot observations that differ in one
    block mostly do not."""
    planes = jax.random.normal(jax.random.PRNGKey(0x5EED), (obs_size, bits), jnp.float32)
    powers = jnp.left_shift(jnp.uint32(1), jnp.arange(bits, dtype=jnp.uint32))

    def bucket(obs: jax.Array) -> jax.Array:
        x = jnp.asarray(obs.reshape(obs.shape[0], -1), jnp.float32)
        positive = (x @ planes > 0).astype(jnp.uint32)
        return jnp.sum(positive * powers, axis=-1).astype(jnp.int32)

    return bucket


@dataclasses.dataclass(frozen=True)
class NoveltyBonus:
    """The bonus as two pure functions over a counts array.

    ``init() -> int32[2**bits]`` (zeros); ``apply(counts, obs, done, scale) -> (counts,
    bonus)``: counts the bucket of each new observation ``obs`` (``[N, D]``; after an
    auto-reset, the first observation of the next episode), then pays ``scale * coef /
    sqrt(count)`` (``float32[N]``) where ``done`` (``bool[N]``) is false.
    """

    novelty: Novelty
    bucket: Callable[[jax.Array], jax.Array]

    @classmethod
    def create(cls, novelty: Novelty, obs_size: int) -> NoveltyBonus:
        return cls(novelty, simhash(obs_size, novelty.bits))

    def init(self) -> jax.Array:
        return jnp.zeros(1 << self.novelty.bits, jnp.int32)

    def apply(
        self, counts: jax.Array, obs: jax.Array, done: jax.Array, scale: jax.Array
    ) -> tuple[jax.Array, jax.Array]:
        b = self.bucket(obs)
        counts = counts.at[b].add(1)
        coef = self.novelty.coef * scale
        bonus = jnp.where(done, 0.0, coef * jax.lax.rsqrt(counts[b].astype(jnp.float32)))
        return counts, bonus

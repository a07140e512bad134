"""The actor-critic MLP of the PPO learner, with optional per-DFA-state output heads.

:class:`Network` is the network's configuration (a field of
:class:`rbil_jax.learners.ppo.PPOConfig`); :func:`make_network` builds the flax module.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np

ACTIVATIONS: dict[str, Callable[[jax.Array], jax.Array]] = {
    "tanh": jnp.tanh,
    "relu": nn.relu,
    "gelu": nn.gelu,
    "silu": nn.silu,
}


@dataclasses.dataclass(frozen=True)
class Network:
    """The actor-critic's shape.

    Attributes:
      hidden_sizes: widths of the actor's and the critic's hidden layers.
      activation: a key of :data:`ACTIVATIONS`.
      dfa_heads: one policy and value output layer per DFA state; the observation's trailing
        one-hot block (:attr:`rbil_jax.BoltWrapper.dfa_one_hot_size`) selects it (with several
        goals the selected heads add up), as QRM keeps one Q-function per reward-machine state
        (Icarte et al. 2018). With one shared output layer, what one stage of a task teaches
        overwrites what the next stage needs.

    Raises:
      ValueError: an empty or non-positive width, an unknown activation.
    """

    hidden_sizes: tuple[int, ...] = (64, 64)
    activation: str = "tanh"
    dfa_heads: bool = False

    def __post_init__(self):
        object.__setattr__(self, "hidden_sizes", tuple(int(h) for h in self.hidden_sizes))
        if not self.hidden_sizes or any(h < 1 for h in self.hidden_sizes):
            raise ValueError(f"hidden_sizes must be positive sizes, got {self.hidden_sizes}")
        if self.activation not in ACTIVATIONS:
            raise ValueError(
                f"unknown activation {self.activation!r}; valid: {sorted(ACTIVATIONS)}"
            )


def orthogonal(scale: float = 1.0):
    """flax's ``nn.initializers.orthogonal(scale)``, the same values, except that under
    ``jax.vmap`` (e.g. ``jax.vmap(train)`` over seed keys) the batch of QR factorisations runs
    one matrix at a time (``lax.map``) instead of as one batched LAPACK call: on XLA:CPU
    (jaxlib 0.10.2) the batched call's ``ParallelBatchMap`` deadlocked the second or third call
    of a compiled ``jit(vmap(train))`` over 4 seeds."""
    base = nn.initializers.orthogonal(scale)

    def init(key: jax.Array, shape: Sequence[int], dtype: Any = jnp.float32) -> jax.Array:
        shape = tuple(int(d) for d in shape)

        @jax.custom_batching.custom_vmap
        def one(k):
            return base(k, shape, dtype)

        @one.def_vmap
        def _batched(axis_size, in_batched, k):
            if not in_batched[0]:
                return one(k), False
            return jax.lax.map(one, k), True

        return one(key)

    return init


class ActorCritic(nn.Module):
    """Separate actor and critic MLPs on ``float32[B, D]`` (or ``bool``) observations.

    Returns ``(logits float32[B, A], value float32[B])``. Orthogonal init (sqrt(2) hidden, 0.01
    policy head, 1.0 value head), zero biases.

    Parameters are ``Dense_0 .. Dense_n`` (actor hidden layers, policy head) then
    ``Dense_{n+1} .. Dense_{2n+1}`` (critic hidden layers, value head). Applied (not
    initialising), the two first layers run as one ``[D, 2 h_1]`` matmul: the same function with
    one GEMM instead of two for the layer that dominates the cost on wide observations.
    """

    num_actions: int
    hidden_sizes: Sequence[int] = (64, 64)
    activation: str = "tanh"
    heads: int = 0

    @nn.compact
    def __call__(self, x: jax.Array) -> tuple[jax.Array, jax.Array]:
        act = ACTIVATIONS[self.activation]
        hid, zeros = orthogonal(np.sqrt(2)), nn.initializers.zeros
        sizes = tuple(self.hidden_sizes)
        k = max(self.heads, 1)
        actor = [nn.Dense(h, kernel_init=hid, bias_init=zeros) for h in sizes]
        actor.append(nn.Dense(self.num_actions * k, kernel_init=orthogonal(0.01),
                              bias_init=zeros))
        critic = [nn.Dense(h, kernel_init=hid, bias_init=zeros) for h in sizes]
        critic.append(nn.Dense(k, kernel_init=orthogonal(1.0), bias_init=zeros))
        if self.is_initializing():
            a, c = x, x
            for la, lc in zip(actor[:-1], critic[:-1], strict=True):
                a, c = act(la(a)), act(lc(c))
            return self._outputs(x, actor[-1](a), critic[-1](c))
        p = self.variables["params"]
        n = len(sizes)
        pa = [p[f"Dense_{i}"] for i in range(n + 1)]
        pc = [p[f"Dense_{n + 1 + i}"] for i in range(n + 1)]
        x = jnp.asarray(x, jnp.float32)
        w = jnp.concatenate([pa[0]["kernel"], pc[0]["kernel"]], axis=1)
        b = jnp.concatenate([pa[0]["bias"], pc[0]["bias"]])
        h = act(x @ w + b)
        a, c = h[..., :sizes[0]], h[..., sizes[0]:]
        for i in range(1, n):
            a = act(a @ pa[i]["kernel"] + pa[i]["bias"])
            c = act(c @ pc[i]["kernel"] + pc[i]["bias"])
        logits = a @ pa[n]["kernel"] + pa[n]["bias"]
        value = c @ pc[n]["kernel"] + pc[n]["bias"]
        return self._outputs(x, logits, value)

    def _outputs(
        self, x: jax.Array, logits: jax.Array, value: jax.Array
    ) -> tuple[jax.Array, jax.Array]:
        """Select the heads (``logits float32[B, H * A]``, ``value float32[B, H]``) by the
        trailing ``H``-wide one-hot of ``x``."""
        if not self.heads:
            return logits, value[..., 0]
        gate = x[..., -self.heads:]
        logits = jnp.einsum(
            "...h,...ha->...a", gate,
            logits.reshape(logits.shape[:-1] + (self.heads, self.num_actions)),
        )
        return logits, jnp.sum(gate * value, axis=-1)


def make_network(network: Network, num_actions: int, env: Any = None) -> ActorCritic:
    """The actor-critic of ``network`` for ``num_actions`` actions; with
    ``network.dfa_heads``, one output head per DFA state of ``env``'s bolt
    (``env.dfa_one_hot_size``).

    Raises:
      ValueError: ``dfa_heads`` with an env that has no bolt.
    """
    heads = 0
    if network.dfa_heads:
        heads = int(getattr(env, "dfa_one_hot_size", 0) or 0)
        if heads < 1:
            raise ValueError(
                "Network.dfa_heads needs an env with a restraining bolt (a BoltWrapper, "
                f"whose observation ends with the DFA-state one-hot); got {type(env).__name__}"
            )
    return ActorCritic(num_actions, network.hidden_sizes, network.activation, heads)

"""The imitation pipeline: expert -> labelled fluent traces -> learned DFA -> learner -> verdict.

One file per concept: :mod:`.games` (the registry), :mod:`.config` (:class:`ImitationConfig`),
:mod:`.rollout` (the one masked rollout and the DFA verdict's schema), :mod:`.training`
(chunked, checkpointed PPO), :mod:`.stages` (the five stages), :mod:`.run` (:func:`imitate`
and resume), :mod:`.artifacts` (files, plots, GIF, summary), :mod:`.sweep` (grids of runs) and
:mod:`.batched` (a sweep's seeds vmapped inside a stage).
"""

from rbil_jax.pipeline.config import ImitationConfig
from rbil_jax.pipeline.run import Report, imitate

__all__ = ["ImitationConfig", "Report", "imitate"]

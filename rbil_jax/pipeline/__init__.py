"""The imitation pipeline: expert -> labelled fluent traces -> learned DFA -> learner -> verdict.

One file per concept: :mod:`.games` (the registry), :mod:`.config` (:class:`ImitationConfig`),
:mod:`.rollout` (the one masked rollout and the DFA verdict's schema), :mod:`.training`
(chunked, checkpointed PPO), :mod:`.stages` (the five stages), :mod:`.run` (:func:`imitate`
and resume), :mod:`.artifacts` (files, plots, GIF, summary).
"""

from rbil_jax.pipeline.config import ImitationConfig
from rbil_jax.pipeline.run import Report, imitate

__all__ = ["ImitationConfig", "Report", "imitate"]

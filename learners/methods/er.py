"""ER: EDD's experience replay (the paper's rehearsal; ``--regime cl``).

A :class:`learners.replay.ReplayBuffer` of ``--buffer`` samples split equally over the
domains seen so far; every epoch mixes the n current samples with n replay samples split
evenly over the past domains (1:1), shuffled together; after a domain its training set
is added and every domain downsampled to its quota.
"""

from __future__ import annotations

import numpy as np

from ..replay import ReplayBuffer
from ..train import ReplayHooks
from . import register
from .base import Method


@register
class ER(ReplayHooks, Method):
    name = "er"
    summary = "experience replay (EDD's rehearsal: per-domain quotas, 1:1 mixing)"
    regime = "cl"
    buffer = "samples (split equally over the domains seen)"

    def start_fold(self, ctx) -> None:
        super().start_fold(ctx)
        self.replay = ReplayBuffer(ctx.buffer_size)

    def end_step(self, domain, train_idx, rng: np.random.Generator) -> None:
        self.replay.add_domain(domain, train_idx, rng)

    def state_dict(self) -> dict:
        return {"buffer": self.replay.state_dict()}

    def load_state_dict(self, state) -> None:
        self.replay = ReplayBuffer.from_state(state["buffer"])

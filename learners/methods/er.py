"""ER: EDD's experience replay (the paper's rehearsal; ``--regime cl``).

A :class:`learners.replay.ReplayBuffer` of ``--buffer`` samples split equally over the
domains seen so far; the n current samples of a domain are mixed with n replay samples
split evenly over the past domains (1:1), shuffled together; after a domain its training
set is added and every domain brought to its quota.

Two options say how (the defaults are the paper's text; the other values are how the
paper's released code behaves):

- ``refill`` (``--opt refill=kept|full``): ``kept`` downsamples each past domain from
  what the buffer kept of it; ``full`` re-draws each past domain's quota from that domain's
  whole training set after every domain, so no past image is ever out of reach (see
  :mod:`learners.replay`; it is not a fixed-capacity memory).
- ``mix`` (``--opt mix=epoch|domain``): ``epoch`` draws the replay samples afresh every
  epoch (without replacement within a domain); ``domain`` draws the mixed set once when a
  domain's training starts (replay with replacement; the current samples drawn again with
  replacement when the buffer holds more than them, :func:`learners.replay.domain_mix`)
  and reshuffles that same set every epoch of the domain.
"""

from __future__ import annotations

import numpy as np

from ..replay import REFILLS, ReplayBuffer, domain_mix
from ..train import ReplayHooks
from . import register
from .base import Method, Option
from edd_sim.errors import EddSimError

MIXES = ("epoch", "domain")


@register
class ER(ReplayHooks, Method):
    name = "er"
    summary = "experience replay (EDD's rehearsal: per-domain quotas, 1:1 mixing)"
    regime = "cl"
    buffer = "samples (split equally over the domains seen)"
    options = {
        "refill": Option("kept", "how past domains come to their quota after a domain: kept (downsample what the "
                         "buffer kept; the paper's text) | full (re-draw from each domain's whole training set)",
                         choices=REFILLS),
        "mix": Option("epoch", "when the replay mix is drawn: epoch (afresh every epoch; the paper's text) | "
                      "domain (once per domain, with replacement, reshuffled every epoch)", choices=MIXES),
    }

    def __init__(self, opts: dict | None = None):
        super().__init__(opts)
        self.replay = ReplayBuffer(refill=self.opts["refill"])
        self._mix = None

    @classmethod
    def hooks(cls, size: int, opts: dict | None = None) -> "ER":
        """Batch hooks of :func:`learners.train.train_step` outside a fold (the learned references):
        call :meth:`new_domain` before each domain's ``train_step`` and :meth:`end_step` after it."""
        er = cls(opts)
        er.replay = ReplayBuffer(size, er.opts["refill"])
        return er

    def start_fold(self, ctx) -> None:
        super().start_fold(ctx)
        self.replay = ReplayBuffer(ctx.buffer_size, self.opts["refill"])
        self._mix = None

    def new_domain(self) -> None:
        """Forget the once-per-domain mix: the next epoch draws the next domain's."""
        self._mix = None

    def fit(self, train_idx, val_idx, *, seed: int, on_epoch=None) -> list[dict]:
        self.new_domain()
        return super().fit(train_idx, val_idx, seed=seed, on_epoch=on_epoch)

    def epoch_indices(self, train_idx, rng):
        if self.opts["mix"] == "epoch":
            return super().epoch_indices(train_idx, rng)
        if self._mix is None:
            self._mix = domain_mix(train_idx, self.replay, rng)
        return rng.permutation(self._mix)

    def epoch_size(self, n: int) -> int:
        if not len(self.replay):
            return n
        return 2 * (max(n, len(self.replay)) if self.opts["mix"] == "domain" and n else n)

    def end_step(self, domain, train_idx, rng: np.random.Generator) -> None:
        self.replay.add_domain(domain, train_idx, rng)

    def state_dict(self) -> dict:
        return {"buffer": self.replay.state_dict()}

    def load_state_dict(self, state) -> None:
        self.replay = ReplayBuffer.from_state(state["buffer"])
        if self.replay.refill != self.opts["refill"]:
            raise EddSimError(f"ER: the checkpoint's buffer refills {self.replay.refill!r}, the run asks for "
                             f"{self.opts['refill']!r}")

"""DARE++ (Jeeveswaran, Arani & Zonooz, ICML 2024, "Gradual Divergence for Seamless Adaptation: A Novel
Domain Incremental Learning Method"): DARE with an EMA model, adapted to the nine-score regression.

What is kept of the paper, per domain after the first:

- **Divergence**: for the first ``divergence`` epochs only the head trains (the encoders are
  held), on the new domain and the buffer's labels, so the decision function moves before the
  representation does;
- **Adaptation**: everything trains on the new domain with the buffer's stored outputs and
  labels (``alpha`` x MSE to the stored score vectors, ``beta`` x MSE to the labels), which
  draws the new domain's representations into the space of the old ones;
- **Refinement**: after early stopping, ``refine`` epochs on the buffer joined by as many of
  the domain's samples (1:1), at ``refine_lr`` x the learning rate;
- **Intermediary reservoir sampling (IRS)**: samples enter the reservoir buffer (``--buffer``)
  with their outputs only during Adaptation, i.e. from intermediate states of the model rather
  than the final, over-confident one;
- **EMA (the "++")**: an exponential moving average of the model (decay ``ema_decay``) is
  what validates and predicts.

What is not: the paper's second (auxiliary) classifier and its supervised contrastive loss
need classes; a regression has none, so both are left out (documented in the README).
"""

from __future__ import annotations

import copy
import dataclasses

import numpy as np
import torch
import torch.nn.functional as F

from ..replay import ReservoirBuffer
from . import register
from .base import Method, Option
from .ema import EMACopy, PredictsWithAverage


@register
class DAREpp(PredictsWithAverage, Method):
    name = "darepp"
    summary = "DARE++: divergence / adaptation / refinement stages, IRS buffer, EMA model"
    regime = "cl"
    buffer = "samples with their outputs (intermediary reservoir sampling)"
    options = {"alpha": Option(0.1, "weight of the stored-output matching", low=0.0),
               "beta": Option(0.5, "weight of the buffer-label term", low=0.0),
               "divergence": Option(2, "epochs of the divergence stage (head only)", low=0),
               "refine": Option(2, "refinement epochs on buffer + domain samples", low=0),
               "refine_lr": Option(0.1, "refinement learning rate, as a fraction of --lr", low=0.0),
               "ema_decay": Option(0.99, "EMA decay of the predicting model", low=0.0, high=1.0)}

    def start_fold(self, ctx) -> None:
        super().start_fold(ctx)
        self.reservoir = ReservoirBuffer(ctx.buffer_size)
        self.average = EMACopy(ctx.model, self.opts["ema_decay"])
        self.average_learner = ctx.wrap(self.average.model)
        self.epoch, self.first, self.refining, self.current = 0, True, False, "adaptation"

    # ---------------------------------------------------------------- stages
    def _hold_encoders(self, hold: bool) -> None:
        head = {id(p) for p in self.ctx.learner.head.parameters()}
        for p in self.ctx.learner.parameters():
            if id(p) not in head:
                p.requires_grad_(not hold)

    def stage(self) -> str:
        """The stage of the epoch being trained."""
        return "refinement" if self.refining else self.current

    def fit(self, train_idx, val_idx, *, seed, on_epoch=None):
        self.epoch = 0
        history = super().fit(train_idx, val_idx, seed=seed, on_epoch=on_epoch)
        self._hold_encoders(False)
        if not self.first and self.opts["refine"] and len(self.reservoir):
            from ..train import train_step

            ctx = self.ctx
            self.refining = True
            settings = dataclasses.replace(ctx.settings, epochs=self.opts["refine"], patience=self.opts["refine"],
                                           lr=ctx.settings.lr * self.opts["refine_lr"], warmup=0.0)
            stored = np.unique(self.reservoir.indices)
            rng = np.random.default_rng(seed + 1)
            pick = rng.choice(train_idx, min(len(train_idx), len(stored)), replace=False)
            refine = train_step(ctx.learner, ctx.inputs, targets=ctx.targets, train_idx=np.concatenate([stored, pick]),
                                val_idx=val_idx,
                                settings=settings, seed=seed + 1, device=ctx.device, hooks=self)
            history += [{**row, "epoch": len(history) + row["epoch"], "stage": "refinement"} for row in refine]
            self.refining = False
        self.first = False
        return history

    def start_epoch(self, rng) -> None:
        super().start_epoch(rng)
        self.current = "divergence" if not self.first and self.epoch < self.opts["divergence"] else "adaptation"
        self.epoch += 1
        self._hold_encoders(self.stage() == "divergence")

    # ---------------------------------------------------------------- losses
    def loss(self, model, x, *, y, sel, out):
        loss = F.mse_loss(out, y)
        if self.refining or not len(self.reservoir):
            return loss
        n = len(sel)
        first, second = self.reservoir.sample(n, self.rng), self.reservoir.sample(n, self.rng)
        x2, y2 = self.batch(self.reservoir.indices[second])
        loss = loss + self.opts["beta"] * F.mse_loss(model(x2).float(), y2)
        if self.stage() == "adaptation":
            x1, _ = self.batch(self.reservoir.indices[first])
            z1 = torch.from_numpy(self.reservoir.outputs[first]).to(out.device)
            loss = loss + self.opts["alpha"] * F.mse_loss(model(x1).float(), z1)
        return loss

    def after_update(self, model, x, *, y, sel, out) -> None:
        self.average.update(self.ctx.model, self.rng)
        if self.stage() == "adaptation":  # IRS: intermediate states only
            self.reservoir.add(sel.numpy(), out.cpu().numpy(), self.rng)

    def snapshot(self):
        return copy.deepcopy(self.average.state_dict())

    def restore(self, snap) -> None:
        if snap is not None:
            self.average.load_state_dict(snap)

    def state_dict(self) -> dict:
        return {"reservoir": self.reservoir.state_dict(), "ema": self.average.state_dict(), "first": self.first}

    def load_state_dict(self, state) -> None:
        self.reservoir = ReservoirBuffer.from_state(state["reservoir"])
        self.average.load_state_dict(state["ema"])
        self.first = bool(state["first"])

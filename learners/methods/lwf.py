"""LwF (Li & Hoiem, ECCV 2016 / TPAMI 2017, "Learning without Forgetting").

No samples are kept: after each domain a frozen copy of the network is taken, and while
later domains train, the current network's outputs on the current images are distilled
towards the copy's: loss = MSE(f(x), y) + lambda_o * D(f(x), f_old(x)). For this
regression task D is the MSE between the two score vectors (the default, ``--opt
loss=mse``); ``--opt loss=kd`` is the paper's knowledge distillation on the nine outputs
as logits (temperature T, KL divergence of the softened distributions; the same
gradients as the paper's modified cross-entropy). One shared head: domains share the
label space, so there is no new-head warm-up step.
"""

from __future__ import annotations

import copy

import torch
import torch.nn.functional as F

from . import register
from .base import Method, Option, cpu_state


def distillation(out: torch.Tensor, old: torch.Tensor, *, kind: str = "mse", temperature: float = 2.0) -> torch.Tensor:
    if kind == "mse":
        return F.mse_loss(out, old)
    log_p = torch.log_softmax(out / temperature, dim=1)
    return F.kl_div(log_p, torch.softmax(old / temperature, dim=1), reduction="batchmean")


@register
class LwF(Method):
    name = "lwf"
    summary = "LwF: distillation of the previous model's outputs (MSE for regression)"
    options = {"lambda": Option(1.0, "weight lambda_o of the distillation term", low=0.0),
               "loss": Option("mse", "distillation: mse (regression) | kd (softmax with temperature)",
                              choices=("mse", "kd")),
               "temperature": Option(2.0, "temperature T of loss=kd", low=1e-3)}

    def start_fold(self, ctx) -> None:
        super().start_fold(ctx)
        self.old = None

    def loss(self, model, x, *, y, sel, out):
        loss = self.loss_fn(out, y)
        if self.old is not None:
            with torch.no_grad():
                old = self.old(x).float()
            loss = loss + self.opts["lambda"] * distillation(out, old, kind=self.opts["loss"],
                                                             temperature=self.opts["temperature"])
        return loss

    def _freeze(self):
        self.old = copy.deepcopy(self.ctx.learner).eval()
        for p in self.old.parameters():
            p.requires_grad_(False)

    def end_step(self, domain, train_idx, rng) -> None:
        self._freeze()

    def state_dict(self) -> dict:
        return {"old": None if self.old is None else cpu_state(self.old.state_dict())}

    def load_state_dict(self, state) -> None:
        if state.get("old") is not None:
            self._freeze()
            self.old.load_state_dict(state["old"])

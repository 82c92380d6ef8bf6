"""Online EWC (Schwarz et al., ICML 2018, "Progress & Compress"; Kirkpatrick et al. 2017's EWC).

After each domain the diagonal Fisher information of the trained parameters is estimated
on the domain's training samples (squared gradients of the MSE loss in eval mode, averaged
over batches of ``fisher_batch`` samples; 1 = the per-sample empirical Fisher) and folded
into one running importance, F* <- gamma F* + F, anchored at the parameters just learnt.
Training later domains adds lambda * sum F* (theta - theta*)^2 to the loss. There is one
penalty whatever the number of domains (the online variant), no replay.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from . import register
from .base import Method, Option, cpu_state


def fisher_diagonal(model: nn.Module, inputs, *, targets, idx, batch: int, device, loss_fn=None) -> dict:
    """Mean over batches of ``batch`` samples of the squared gradient of the batch loss, per parameter."""
    loss_fn = loss_fn or nn.MSELoss()
    params = {n: p for n, p in model.named_parameters() if p.requires_grad}
    fisher = {n: torch.zeros_like(p) for n, p in params.items()}
    was_training = model.training
    model.eval()
    idx = np.asarray(idx, np.int64)
    batches = range(0, len(idx), batch)
    for lo in batches:
        sel = torch.from_numpy(idx[lo : lo + batch])
        x, y = inputs[sel.to(inputs.device)].to(device), targets[sel.to(targets.device)].to(device)
        model.zero_grad(set_to_none=True)
        loss_fn(model(x).float(), y).backward()
        for n, p in params.items():
            if p.grad is not None:
                fisher[n] += p.grad.detach() ** 2
    model.zero_grad(set_to_none=True)
    model.train(was_training)
    return {n: f / max(1, len(batches)) for n, f in fisher.items()}


def ewc_penalty(model: nn.Module, importance: dict, anchor: dict) -> torch.Tensor:
    """sum_i F_i (theta_i - theta*_i)^2 over the parameters that have an importance."""
    terms = [(importance[n] * (p - anchor[n]) ** 2).sum() for n, p in model.named_parameters() if n in importance]
    return torch.stack(terms).sum() if terms else torch.zeros(())


@register
class OnlineEWC(Method):
    name = "ewc"
    summary = "online EWC: one running Fisher penalty towards the last domain's parameters"
    options = {"lambda": Option(100.0, "weight of the penalty", low=0.0),
               "gamma": Option(0.9, "decay of the running Fisher (1: plain sum)", low=0.0, high=1.0),
               "fisher_batch": Option(1, "samples per gradient in the Fisher estimate (1: per sample)", low=1)}

    def start_fold(self, ctx) -> None:
        super().start_fold(ctx)
        self.importance, self.anchor = {}, {}

    def loss(self, model, x, *, y, sel, out):
        loss = self.loss_fn(out, y)
        if self.importance:
            loss = loss + self.opts["lambda"] * ewc_penalty(model, self.importance, self.anchor)
        return loss

    def end_step(self, domain, train_idx, rng) -> None:
        ctx = self.ctx
        fisher = fisher_diagonal(ctx.learner, ctx.inputs, targets=ctx.targets, idx=train_idx,
                                 batch=self.opts["fisher_batch"],
                                 device=ctx.device)
        gamma = self.opts["gamma"]
        self.importance = {n: gamma * self.importance[n] + f if n in self.importance else f for n, f in fisher.items()}
        self.anchor = {n: p.detach().clone() for n, p in ctx.learner.named_parameters() if n in fisher}

    def state_dict(self) -> dict:
        return {"importance": cpu_state(self.importance), "anchor": cpu_state(self.anchor)}

    def load_state_dict(self, state) -> None:
        dev = self.ctx.device
        self.importance = {n: t.to(dev) for n, t in state.get("importance", {}).items()}
        self.anchor = {n: t.to(dev) for n, t in state.get("anchor", {}).items()}

"""DUCA (Gowda, Zonooz & Arani, TMLR 2023, "Dual Cognitive Architecture: Incorporating Biases and
Multi-Memory Systems for Lifelong Learning"), adapted to the nine-score regression.

Three networks of the run's architecture, as the paper's sub-systems:

- the **working model** (WM, what trains on the task): MSE on the stream batch joined by a
  reservoir-buffer batch of the same size (``--buffer`` samples, the replay EDD also gets);
- the **inductive-bias learner** (IBL): the same architecture on *shape* inputs (the Sobel
  edge magnitude of each view), trained on the same samples;
- the **semantic memory** (SM): a stochastic exponential moving average of the WM (updated
  after an optimiser step with probability ``sm_prob``, decay ``sm_decay``), which consolidates
  knowledge slowly and is the network that predicts, as in the paper.

Knowledge flows both ways between WM and IBL (``share`` x MSE between their outputs on the
same images, each towards the other's detached output), and the SM regularises the WM on
buffer samples (``consistency`` x MSE between WM and SM outputs). For classification the paper
uses KL divergences on softmax outputs; here every such term is an MSE on the score vectors.
Scale adaptation: the paper's decay 0.999 assumes ~10^4 updates per task; a domain here has
tens, so the default decay is 0.99 with the mean-teacher warm-up (see :class:`.ema.EMACopy`).
"""

from __future__ import annotations

import copy

import torch
import torch.nn.functional as F

from ..replay import ReservoirBuffer
from . import register
from .base import Method, Option, cpu_state
from .ema import EMACopy, PredictsWithAverage, sobel_views


@register
class DUCA(PredictsWithAverage, Method):
    name = "duca"
    summary = "DUCA: working model + shape-biased learner + EMA semantic memory, reservoir replay"
    regime = "cl"
    buffer = "samples (reservoir sampling)"
    options = {"consistency": Option(0.1, "weight of the WM-SM consistency on buffer samples", low=0.0),
               "share": Option(0.1, "weight of the WM<->IBL knowledge sharing", low=0.0),
               "sm_decay": Option(0.99, "EMA decay of the semantic memory", low=0.0, high=1.0),
               "sm_prob": Option(0.5, "probability of an SM update after each optimiser step", low=0.0, high=1.0)}

    def start_fold(self, ctx) -> None:
        super().start_fold(ctx)
        self.ibl_model = copy.deepcopy(ctx.model)  # the same initial weights, trained on shape
        self.ibl = ctx.wrap(self.ibl_model)
        self.shape_inputs = ctx.to_inputs(sobel_views(ctx.views), self.ibl_model)
        self.average = EMACopy(ctx.model, self.opts["sm_decay"], self.opts["sm_prob"])  # the semantic memory
        self.average_learner = ctx.wrap(self.average.model)
        self.reservoir = ReservoirBuffer(ctx.buffer_size)

    def parameters(self, model):
        return [*model.parameters(), *self.ibl.parameters()]

    def extra_modules(self):
        return [self.ibl]

    def loss(self, model, x, *, y, sel, out):
        o = self.opts
        buf = self.reservoir.indices[self.reservoir.sample(len(sel), self.rng)]
        xb, yb = self.batch(buf)
        dev = out.device
        shape = self.shape_inputs[torch.as_tensor(sel).to(self.shape_inputs.device)].to(dev)
        ibl_out = self.ibl(shape).float()
        wm_loss = F.mse_loss(out, y)
        ibl_loss = F.mse_loss(ibl_out, y)
        if len(buf):
            wm_buf = model(xb).float()
            ibl_buf = self.ibl(self.shape_inputs[torch.as_tensor(buf).to(self.shape_inputs.device)].to(dev)).float()
            n, m = len(sel), len(buf)  # the joint stream + buffer batch, as one mean over both
            wm_loss = (n * wm_loss + m * F.mse_loss(wm_buf, yb)) / (n + m)
            ibl_loss = (n * ibl_loss + m * F.mse_loss(ibl_buf, yb)) / (n + m)
            with torch.no_grad():
                sm_buf = self.average_learner.eval()(xb).float()
            wm_loss = wm_loss + o["consistency"] * F.mse_loss(wm_buf, sm_buf)
        share = F.mse_loss(out, ibl_out.detach()) + F.mse_loss(ibl_out, out.detach())
        return wm_loss + ibl_loss + o["share"] * share

    def after_update(self, model, x, *, y, sel, out) -> None:
        self.average.update(self.ctx.model, self.rng)
        self.reservoir.add(sel.numpy(), out.cpu().numpy(), self.rng)

    def snapshot(self):
        return copy.deepcopy((self.average.state_dict(), self.ibl_model.state_dict()))

    def restore(self, snap) -> None:
        if snap is not None:
            self.average.load_state_dict(snap[0])
            self.ibl_model.load_state_dict(snap[1])

    def state_dict(self) -> dict:
        return {"reservoir": self.reservoir.state_dict(), "sm": self.average.state_dict(),
                "ibl": cpu_state(self.ibl_model.state_dict())}

    def load_state_dict(self, state) -> None:
        self.reservoir = ReservoirBuffer.from_state(state["reservoir"])
        self.average.load_state_dict(state["sm"])
        self.ibl_model.load_state_dict(state["ibl"])

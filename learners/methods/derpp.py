"""DER++ (Buzzega et al., NeurIPS 2020, "Dark Experience for General Continual Learning").

A reservoir buffer (:class:`learners.replay.ReservoirBuffer`, ``--buffer`` samples) keeps
stream samples with the network's output when they were seen. Each step's loss is

    L(f(x), y) + alpha * ||f(x') - z'||^2 + beta * L(f(x''), y'')

with (x', z') and (x'', y'') two independent buffer batches as large as the stream batch.
For this regression task L is the MSE on the [0, 1] scores and the stored "logits" z are
the nine predicted scores, so the alpha term matches stored score vectors. After each
update the stream batch enters the reservoir with its (training-mode) outputs, as in
the paper. alpha = 0.1, beta = 0.5 are the paper's values for its buffer-200 Seq-CIFAR-10
setting (and Avalanche's defaults); both are options.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from ..replay import ReservoirBuffer
from . import register
from .base import Method, Option


def der_loss(stream_out, stream_y, *, logit_out, stored_logits, label_out, label_y, alpha: float, beta: float,
             label_loss=F.mse_loss) -> torch.Tensor:
    """The DER++ objective from the network's outputs on the stream batch and the two buffer batches."""
    loss = label_loss(stream_out, stream_y)
    if len(stored_logits):
        loss = loss + alpha * F.mse_loss(logit_out, stored_logits)
    if len(label_y):
        loss = loss + beta * label_loss(label_out, label_y)
    return loss


@register
class DERpp(Method):
    name = "derpp"
    summary = "DER++: replay of stored outputs (MSE) and labels from a reservoir buffer"
    regime = "cl"
    buffer = "samples with their outputs (reservoir sampling)"
    options = {"alpha": Option(0.1, "weight of the stored-output (logit) matching term", low=0.0),
               "beta": Option(0.5, "weight of the buffer-label term", low=0.0)}

    def start_fold(self, ctx) -> None:
        super().start_fold(ctx)
        self.reservoir = ReservoirBuffer(ctx.buffer_size)

    def loss(self, model, x, *, y, sel, out):
        n = len(sel)
        first, second = self.reservoir.sample(n, self.rng), self.reservoir.sample(n, self.rng)
        x1, _ = self.batch(self.reservoir.indices[first])
        x2, y2 = self.batch(self.reservoir.indices[second])
        z1 = torch.from_numpy(self.reservoir.outputs[first]).to(out.device)
        o1 = model(x1).float() if len(first) else z1
        o2 = model(x2).float() if len(second) else y2
        return der_loss(out, y, logit_out=o1, stored_logits=z1, label_out=o2, label_y=y2, alpha=self.opts["alpha"],
                        beta=self.opts["beta"])

    def after_update(self, model, x, *, y, sel, out) -> None:
        self.reservoir.add(sel.numpy(), out.cpu().numpy(), self.rng)

    def state_dict(self) -> dict:
        return {"reservoir": self.reservoir.state_dict()}

    def load_state_dict(self, state) -> None:
        self.reservoir = ReservoirBuffer.from_state(state["reservoir"])

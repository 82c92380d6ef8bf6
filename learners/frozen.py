"""Training with the first K MobileNetV2 blocks of every encoder kept at their initial weights.

``--freeze-blocks K`` (not in the paper, which fine-tunes everything): with pretrained
encoders and few images, the early blocks are generic and their gradients cost most of
a training step. With them frozen, their outputs depend only on the views, which are
fixed for a fold, so they are computed **once per fold** (:func:`trunk_outputs`, in eval
mode: the frozen blocks keep their pretrained BatchNorm statistics) and training runs
the rest of each encoder and the head (:class:`Tail`) on the cached tensors. The model
itself is unchanged: saved, evaluated, stress-tested and probed as any other (trunk and
tail compute exactly what the whole network computes).

K counts ``mobilenet_v2().features`` blocks: 0 fine-tunes everything (the paper), 19
freezes every convolution (only LayerNorm and the head train).
"""

from __future__ import annotations

import torch
from torch import nn

BLOCKS = 19  # len(mobilenet_v2().features)


class Tail(nn.Module):
    """The trainable part of a DualBranch/SingleBranch past its first ``k`` blocks, on trunk outputs.

    Holds only the tail modules (so its parameters, BatchNorms and state_dict are exactly what
    trains), shared with ``model``: training the tail trains the model.
    """

    def __init__(self, model: nn.Module, k: int):
        super().__init__()
        self.k = k
        self.blocks = nn.ModuleList(e.features[k:] for e in model.encoders())
        self.pools = nn.ModuleList(e.pool for e in model.encoders())
        self.norms = nn.ModuleList(e.norm for e in model.encoders())
        self.head = model.head

    def forward(self, trunk: torch.Tensor) -> torch.Tensor:
        h = [norm(torch.flatten(pool(blocks(trunk[:, v])), 1))
             for v, (blocks, pool, norm) in enumerate(zip(self.blocks, self.pools, self.norms))]
        return self.head(torch.cat(h, 1))


@torch.no_grad()
def trunk_outputs(model: nn.Module, views: torch.Tensor, k: int, device, batch: int = 64) -> torch.Tensor:
    """The first ``k`` blocks of each encoder on its view, for every image: float32 N x V x C x h x w
    (on ``device``; float32 so that the tail computes exactly what the whole model does). Eval mode:
    the frozen blocks use their own BatchNorm statistics."""
    device = torch.device(device)
    model.eval()
    out = []
    for lo in range(0, len(views), batch):
        x = views[lo : lo + batch].to(device)
        out.append(torch.stack([e.features[:k](model.normalise(x[:, v])) for v, e in enumerate(model.encoders())], 1))
    return torch.cat(out)

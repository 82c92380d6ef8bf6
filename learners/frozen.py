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
freezes every convolution (only LayerNorm and the head train). With K = 19 nothing
between the trunk and the global average pool trains, so the trunk outputs are pooled
at once (N x V x 1280 x 1 x 1: the tail's pool of a 1 x 1 map is that map), 12 times less
to hold and gather at 128x72.

:func:`cached_trunk_outputs` keeps a fold's trunk outputs on disk beside its views, keyed
by the views, the frozen weights, K, the device type and the torch thread count, so runs
that share a cache folder and views (``edd-sim demo``'s CL, FT and joint runs) compute
them once.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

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

    def features(self, trunk: torch.Tensor) -> list[torch.Tensor]:
        """Each branch's LayerNorm features (N x 1280) from trunk outputs N x V x ..."""
        return [norm(torch.flatten(pool(blocks(trunk[:, v])), 1))
                for v, (blocks, pool, norm) in enumerate(zip(self.blocks, self.pools, self.norms))]

    def forward(self, trunk: torch.Tensor) -> torch.Tensor:
        return self.head(torch.cat(self.features(trunk), 1))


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
        maps = [e.features[:k](model.normalise(x[:, v])) for v, e in enumerate(model.encoders())]
        if k == BLOCKS:  # nothing trains before the pool: pool now (the same numbers the tail's pool gives)
            maps = [e.pool(m) for m, e in zip(maps, model.encoders())]
        out.append(torch.stack(maps, 1))
    return torch.cat(out)


TRUNK_VERSION = 2  # of how trunk_outputs computes: bump it when the numbers change (2: channels-last convolutions)


def trunk_key(model: nn.Module, k: int, device, views_key: str, threads: int | None = None) -> str:
    """What a fold's trunk outputs depend on: the views (their cache key), the first ``k`` blocks'
    weights and statistics, and how they are computed (device type, torch threads: ``threads``, default
    this process's)."""
    threads = threads or torch.get_num_threads()
    h = hashlib.sha256(f"{views_key}|{k}|{torch.device(device).type}|{threads}|{TRUNK_VERSION}".encode())
    for encoder in model.encoders():
        for name, t in encoder.features[:k].state_dict().items():
            h.update(name.encode() + t.detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()[:16]


def cached_trunk_outputs(model: nn.Module, views: torch.Tensor, k: int, device, path: str | Path,
                         views_key: str) -> torch.Tensor:
    """:func:`trunk_outputs`, stored as ``path`` (.npy) + ``path.json`` (its :func:`trunk_key`) and reused
    while the key matches (on ``device``)."""
    from edd_sim.io import cached_npy

    out = cached_npy(path, trunk_key(model, k, device, views_key),
                     lambda: trunk_outputs(model, views, k, device).cpu().numpy(), k=k)
    return torch.from_numpy(out).to(device)


def stored_trunk_outputs(model: nn.Module, k: int, device, path: str | Path, views_key: str,
                         threads: int | None = None):
    """The trunk outputs :func:`cached_trunk_outputs` stored as ``path`` (a read-only memory map) when they are
    those of these views and weights computed with ``threads`` torch threads (the run's); None otherwise.
    Reads only: a probe of a finished run uses its cache without changing it."""
    from edd_sim.io import stored_npy

    return stored_npy(path, trunk_key(model, k, device, views_key, threads), mmap_mode="r")

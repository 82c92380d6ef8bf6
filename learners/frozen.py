"""Training with the first K MobileNetV2 blocks of every encoder kept at their initial weights.

``--freeze-blocks K`` (not in the paper, which fine-tunes everything): with pretrained
encoders and few images, the early blocks are generic and their gradients cost most of
a training step. With them frozen, their outputs depend only on the views, which are
fixed for a fold, so they are computed **once per fold** (:func:`trunk_outputs`, in eval
mode: the frozen blocks keep their pretrained BatchNorm statistics) and training runs
the rest of each encoder and the head (:class:`Tail`) on the cached tensors. The model
itself is unchanged: saved, evaluated, stress-tested and probed as any other (trunk and
tail compute what the whole network's :func:`learners.train.predict` computes, both with the
BatchNorms folded into the convolutions: :func:`learners.networks.batchnorms_folded`).

K counts ``mobilenet_v2().features`` blocks: 0 fine-tunes everything (the paper), 19
freezes every convolution (only LayerNorm and the head train). With K = 19 nothing
between the trunk and the global average pool trains, so the trunk outputs are pooled
at once (N x V x 1280 x 1 x 1: the tail's pool of a 1 x 1 map is that map), 12 times less
to hold and gather at 128x72.

:func:`cached_trunk_outputs` keeps each view's trunk outputs on disk in the cache folder, one file
per view named by what they depend on: the view's pixels, its encoder's frozen weights, K, the device
type and the torch thread count. Runs that share a cache folder compute a view once, whichever run,
fold or decomposition it comes from: ``edd-sim demo``'s CL, FT and joint runs share both views; the
bbox social view (the agents on the mean colour) is the same in every fold, and it is the silhouette
decomposition's social view too.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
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
        """Each branch's LayerNorm features (N x 1280) from trunk outputs N x V x ... (the remaining blocks run
        on channels-last maps, as the whole model's do, whatever the layout the trunk outputs come in)."""
        return [norm(torch.flatten(pool(blocks(trunk[:, v].contiguous(memory_format=torch.channels_last))), 1))
                for v, (blocks, pool, norm) in enumerate(zip(self.blocks, self.pools, self.norms))]

    def forward(self, trunk: torch.Tensor) -> torch.Tensor:
        return self.head(torch.cat(self.features(trunk), 1))


@torch.no_grad()
def view_trunk(model: nn.Module, v: int, *, view: torch.Tensor, k: int, device,
               batch: int | None = None) -> torch.Tensor:
    """The first ``k`` blocks of encoder ``v`` on its view (uint8 N x 3 x H x W) for every image: float32
    N x C x h x w on ``device`` (float32 so that the tail computes exactly what the whole model does; pooled
    at once when ``k`` is every block). Eval mode: the frozen blocks use their own BatchNorm statistics."""
    from .networks import batchnorms_folded, inference_batch

    device = torch.device(device)
    batch = batch or inference_batch(device)
    model.eval()
    encoder = model.encoders()[v]
    out = []
    with batchnorms_folded(encoder.features[:k]) as trunk:  # as predict() runs them
        for lo in range(0, len(view), batch):
            maps = trunk(model.normalise(view[lo : lo + batch].to(device)))
            out.append(encoder.pool(maps) if k == BLOCKS else maps)  # nothing trains before the pool at k = 19
    return torch.cat(out)


def trunk_outputs(model: nn.Module, views: torch.Tensor, *, k: int, device, batch: int | None = None) -> torch.Tensor:
    """:func:`view_trunk` of every encoder on its view: float32 N x V x C x h x w."""
    return torch.stack([view_trunk(model, v, view=views[:, v], k=k, device=device,
                                   batch=batch) for v in range(len(model.encoders()))], 1)


TRUNK_VERSION = 5  # of how the trunk is computed and keyed: bump it when the numbers change
# (2: channels-last convolutions; 3: one file per view, keyed by its pixels; 4: BatchNorms folded; 5: batch 32)


def view_trunk_key(model: nn.Module, v: int, *, view, k: int, device, threads: int | None = None) -> str:
    """What encoder ``v``'s trunk outputs on ``view`` depend on: the view's pixels, the encoder's first ``k``
    blocks' weights and statistics, and how they are computed (device type, torch threads: ``threads``,
    default this process's)."""
    threads = threads or torch.get_num_threads()
    pixels = np.ascontiguousarray(view.cpu().numpy() if isinstance(view, torch.Tensor) else view)
    h = hashlib.sha256(f"{pixels.shape}|{pixels.dtype}|{k}|{torch.device(device).type}|{threads}|"
                       f"{TRUNK_VERSION}".encode())
    h.update(memoryview(pixels).cast("B"))
    for name, t in model.encoders()[v].features[:k].state_dict().items():
        h.update(name.encode() + t.detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()[:20]


def trunk_file(cache: str | Path, k: int, key: str) -> Path:
    return Path(cache) / f"trunk-k{k}-{key}.npy"


def cached_trunk_outputs(model: nn.Module, views: torch.Tensor, *, k: int, device,
                         cache: str | Path | dict) -> torch.Tensor:
    """:func:`trunk_outputs`, each view's kept in ``cache`` and reused for any model that shows the same frozen
    encoder weights the same pixels (on ``device``). ``cache`` is a folder (a :func:`trunk_file` + .json per view,
    shared by runs and processes) or a dict (this process only: the stress test's runs share a setting's views)."""
    from edd_sim.io import cached_npy

    out = []
    for v in range(len(model.encoders())):
        key = view_trunk_key(model, v, view=views[:, v], k=k, device=device)

        def compute(v=v):
            return np.ascontiguousarray(view_trunk(model, v, view=views[:, v], k=k, device=device).cpu().numpy())

        if isinstance(cache, dict):
            out.append(cache[key] if key in cache else cache.setdefault(key, compute()))
        else:
            out.append(cached_npy(trunk_file(cache, k, key), key, compute, k=k))
    return torch.from_numpy(np.stack(out, 1)).to(device)


def stored_trunk_outputs(model: nn.Module, k: int, *, device, cache: str | Path, views, threads: int | None = None):
    """The trunk outputs N x V x ... that :func:`cached_trunk_outputs` stored in ``cache`` for ``views``
    (uint8 N x V x 3 x H x W) computed with ``threads`` torch threads (the run's); None where a view's are not
    there. Reads only: a probe of a finished run uses its cache without changing it."""
    from edd_sim.io import stored_npy

    out = []
    for v in range(len(model.encoders())):
        key = view_trunk_key(model, v, view=views[:, v], k=k, device=device, threads=threads)
        stored = stored_npy(trunk_file(cache, k, key), key, mmap_mode="r")
        if stored is None:
            return None
        out.append(stored)
    return np.stack(out, 1)

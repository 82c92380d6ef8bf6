"""The network's parts the probe uses (:mod:`edd_sim.probe.run`): each branch's post-LayerNorm
features, the head on them, each branch's mean feature and the predictions with branch
attribution (a branch's features replaced by its mean). Torch is imported where it is used."""

from __future__ import annotations

from typing import TYPE_CHECKING, Sequence

import numpy as np

from edd_sim.constants import ACTIONS
from edd_sim.errors import EddSimError

if TYPE_CHECKING:
    import torch


# ---------------------------------------------------------------- the network's parts
def branch_features(model, views) -> list:
    """The post-LayerNorm features of each branch (B x 1280 each), in the head's input order.

    DualBranch: ``[social(views[:, 0]), environment(views[:, 1])]``; SingleBranch: ``[encoder(views[:, 0])]``.
    """
    if hasattr(model, "social") and hasattr(model, "environment"):
        return [model.social(model.normalise(views[:, 0])), model.environment(model.normalise(views[:, 1]))]
    return [model.encoder(model.normalise(views[:, 0]))]


def head_output(model, features: Sequence) -> "torch.Tensor":
    """The head on the concatenated branch features (= ``model(views)`` for the encoders' own features)."""
    import torch

    return model.head(torch.cat(list(features), 1) if len(features) > 1 else features[0])


def _autocast(device, amp: bool):
    from learners.train import autocast

    return autocast(device, amp)


def feature_means(model, views, *, batch: int = 64, device="cpu", amp: bool = True) -> list:
    """Each branch's mean feature (1280-d, float32, CPU) over ``views`` (uint8 N x V x 3 x H x W)."""
    import torch

    device = torch.device(device)
    model.eval()
    sums, n = None, 0
    with torch.no_grad():
        for lo in range(0, len(views), batch):
            x = views[lo : lo + batch].to(device)
            with _autocast(device, amp):
                feats = [f.float() for f in branch_features(model, x)]
            part = [f.sum(0).cpu() for f in feats]
            sums = part if sums is None else [s + p for s, p in zip(sums, part)]
            n += len(x)
    if not n:
        raise EddSimError("feature_means: no images")
    return [s / n for s in sums]


def predict_and_attribute(model, views, *, means: Sequence | None = None, batch: int = 64, device="cpu",
                          amp: bool = True) -> tuple[np.ndarray, np.ndarray | None]:
    """(predictions on the [0, 1] scale N x 9, attribution N x branches or None).

    Attribution of branch ``j`` for an image: mean over the 9 actions of ``|pred - pred_j|`` on
    the 1-5 scale, where ``pred_j`` is the head's output with branch ``j``'s features replaced
    by ``means[j]`` (the branch's training mean). ``means=None`` or a single-branch model: None.
    """
    import torch

    device = torch.device(device)
    model.eval()
    preds, deltas = [], []
    with torch.no_grad():
        for lo in range(0, len(views), batch):
            x = views[lo : lo + batch].to(device)
            with _autocast(device, amp):
                feats = branch_features(model, x)
                full = head_output(model, feats).float()
                preds.append(full.cpu())
                if means is not None and len(feats) > 1:
                    row = []
                    for j in range(len(feats)):
                        swapped = list(feats)
                        swapped[j] = means[j].to(device=device, dtype=feats[j].dtype).expand_as(feats[j])
                        out = head_output(model, swapped).float()
                        row.append(4 * (full - out).abs().mean(1).cpu())
                    deltas.append(torch.stack(row, 1))
    pred = torch.cat(preds).double().numpy() if preds else np.zeros((0, len(ACTIONS)))
    if means is None or not deltas:
        return pred, None
    return pred, torch.cat(deltas).double().numpy()


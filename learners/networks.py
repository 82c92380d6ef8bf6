"""EDD's dual-branch network and the single-branch ablation (paper, "Implementation Details").

Each branch: torchvision MobileNetV2 features -> global average pool -> flatten ->
LayerNorm(1280). Dual: concatenate (social, environmental) = 2560 -> 512 -> 256 -> 128,
each linear followed by LayerNorm, ReLU, Dropout(0.3) -> Linear(128, 9). Single:
one encoder, the same head on 1280.

Inputs are the uint8 views of :mod:`edd_sim.views.decomposition` (B x V x 3 x H x W);
the network scales them to [0, 1] and normalises with the ImageNet mean and std.
"""

from __future__ import annotations

import contextlib
import copy
import sys
from pathlib import Path

import torch
from torch import nn

from edd_sim.constants import ACTIONS, IMAGENET_MEAN, IMAGENET_STD

from .weights import IMAGENET_FILE, features_state, imagenet_path, init_kind, read_card, resolve
from edd_sim.errors import EddSimError, unknown

FEATURES = 1280
HEAD = (512, 256, 128)
DROPOUT = 0.3
_WARNED: set[str] = set()  # warn once per process and path


class Encoder(nn.Module):
    """MobileNetV2 features -> GAP -> flatten -> LayerNorm(1280)."""

    def __init__(self):
        super().__init__()
        from torchvision.models import mobilenet_v2

        self.features = mobilenet_v2(weights=None).features
        self.pool = nn.AdaptiveAvgPool2d(1)
        self.norm = nn.LayerNorm(FEATURES)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.norm(torch.flatten(self.pool(self.features(x)), 1))


def regression_head(in_features: int, *, hidden=HEAD, outputs: int = len(ACTIONS),
                    dropout: float = DROPOUT) -> nn.Sequential:
    layers: list[nn.Module] = []
    for width in hidden:
        layers += [nn.Linear(in_features, width), nn.LayerNorm(width), nn.ReLU(), nn.Dropout(dropout)]
        in_features = width
    return nn.Sequential(*layers, nn.Linear(in_features, outputs))


class Normalise(nn.Module):
    def __init__(self):
        super().__init__()
        self.register_buffer("mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1) * 255, persistent=False)
        self.register_buffer("std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1) * 255, persistent=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Normalised float32 images in channels-last memory order: MobileNetV2's convolutions run faster
        on the CPU on NHWC than on NCHW (``benchmarks/bench_demo_steps.py --only trunk``); the
        values are the same, the convolutions' sums differ from NCHW's in the last bits."""
        return ((x.float() - self.mean) / self.std).contiguous(memory_format=torch.channels_last)


def _conv_bn_pairs(module: nn.Module) -> list[tuple[nn.Sequential, int]]:
    """(Sequential, i) of each Conv2d at ``i`` that a BatchNorm2d follows (every MobileNetV2 convolution)."""
    return [(seq, i) for seq in module.modules() if isinstance(seq, nn.Sequential) for i in range(len(seq) - 1)
            if isinstance(seq[i], nn.Conv2d) and isinstance(seq[i + 1], nn.BatchNorm2d)]


def _fold_pairs(pairs: list[tuple[nn.Sequential, int]]) -> None:
    from torch.nn.utils.fusion import fuse_conv_bn_eval

    for seq, i in pairs:
        seq[i], seq[i + 1] = fuse_conv_bn_eval(seq[i], seq[i + 1]), nn.Identity()


@contextlib.contextmanager
def batchnorms_folded(module: nn.Module):
    """``module`` in eval mode with each BatchNorm2d that follows a Conv2d in a Sequential (every MobileNetV2
    convolution) folded into that convolution by torch's ``fuse_conv_bn_eval``, for inference inside the
    block; its own modules are put back after. Folding saves the normalisation's pass over every activation
    map, which makes MobileNetV2's forward faster on the CPU (``benchmarks/bench_demo_steps.py --only
    folded`` measures it), outputs within a few 1e-6 of the module's. It copies the convolutions only, not
    the module."""
    module.eval()
    pairs = _conv_bn_pairs(module)
    kept = [(seq, i, seq[i], seq[i + 1]) for seq, i in pairs]
    try:
        _fold_pairs(pairs)
        yield module
    finally:
        for seq, i, conv, bn in kept:
            seq[i], seq[i + 1] = conv, bn


def inference_copy(module: nn.Module) -> nn.Module:
    """A copy of ``module`` kept for inference, with the BatchNorms folded as :func:`batchnorms_folded` folds
    them (for a module used again and again: a run's frozen blocks, the env's scorer); ``module`` itself (in
    eval mode) where there is nothing to fold."""
    if not _conv_bn_pairs(module):
        return module.eval()
    folded = copy.deepcopy(module).eval()
    _fold_pairs(_conv_bn_pairs(folded))
    return folded


def inference_batch(device) -> int:
    """Images per forward pass in inference: 32 on the CPU, where a larger batch's MobileNetV2 activations
    outgrow the caches (``benchmarks/bench_demo_steps.py --only batch`` compares batch sizes), 256 on a GPU."""
    return 32 if torch.device(device).type == "cpu" else 256


class DualBranch(nn.Module):
    """Social encoder on view 0, environmental encoder on view 1, head on [h_S || h_E]."""

    n_views = 2

    def __init__(self):
        super().__init__()
        self.normalise = Normalise()
        self.social = Encoder()
        self.environment = Encoder()
        self.head = regression_head(2 * FEATURES)

    def forward(self, views: torch.Tensor) -> torch.Tensor:
        h_s = self.social(self.normalise(views[:, 0]))
        h_e = self.environment(self.normalise(views[:, 1]))
        return self.head(torch.cat([h_s, h_e], 1))

    def encoders(self) -> list[Encoder]:
        return [self.social, self.environment]


class SingleBranch(nn.Module):
    """One encoder on the single view, the same head on 1280 features."""

    n_views = 1

    def __init__(self):
        super().__init__()
        self.normalise = Normalise()
        self.encoder = Encoder()
        self.head = regression_head(FEATURES)

    def forward(self, views: torch.Tensor) -> torch.Tensor:
        return self.head(self.encoder(self.normalise(views[:, 0])))

    def encoders(self) -> list[Encoder]:
        return [self.encoder]


ARCHS = {"dual": DualBranch, "single": SingleBranch}


def find_imagenet_weights() -> Path | None:
    """The local ImageNet weights file of MobileNetV2, or None (nothing is ever downloaded)."""
    path = imagenet_path()
    return path if path.is_file() else None


def load_encoder_weights(model: nn.Module, weights: str = "imagenet") -> dict:
    """Initialise the encoders from ``weights`` (:mod:`learners.weights`: imagenet, none, a shipped
    short name or a file path). Never downloads.

    Returns what happened, for the run config: ``{"weights", "path", "loaded", "init"}``;
    prints a loud warning when ImageNet weights were asked for but are not on this machine.
    Raises :class:`learners.weights.WeightsError` for a missing, corrupt or foreign file.
    """
    path = resolve(weights)
    if path is None or not path.exists():
        if weights == "imagenet" and str(path) not in _WARNED:
            _WARNED.add(str(path))
            print(f"\n{'!' * 78}\nWARNING: MobileNetV2 ImageNet weights not found at {path}.\n"
                  "The encoders start from RANDOM weights (results will not match the paper).\n"
                  f"Put torchvision's {IMAGENET_FILE} there, or pass --weights sim (sim-pretrained) or PATH.\n"
                  f"{'!' * 78}\n", file=sys.stderr, flush=True)
        return {"weights": weights, "path": str(path) if path else None, "loaded": False, "init": "random"}
    state = features_state(path)
    for encoder in model.encoders():
        encoder.features.load_state_dict(state, strict=True)
    info = {"weights": weights, "path": str(path), "loaded": True, "init": init_kind(weights, True)}
    card = read_card(path)
    if card is not None:
        corpus = card["corpus"]
        info["card"] = {k: corpus.get(k) for k in ("domains", "seed", "per_domain", "size")} | {"sha256": card["sha256"]}
    return info


def build_model(arch: str = "dual", weights: str = "imagenet") -> tuple[nn.Module, dict]:
    if arch not in ARCHS:
        raise EddSimError(unknown("architecture", arch, allowed=ARCHS))
    model = ARCHS[arch]()
    return model, load_encoder_weights(model, weights)

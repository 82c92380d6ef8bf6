"""BatchNorms folded into the convolutions (learners.networks.batchnorms_folded, inference_copy; the frozen
trunk of learners.frozen; predict()) compute what the unfolded network computes.

The encoders are the shipped sim-pretrained MobileNetV2 (assets/weights), BatchNorm statistics included: a
randomly initialised MobileNetV2 gives the same outputs (to 1e-6) whatever its input or its BatchNorms, so a
comparison of its outputs could not fail. Outputs are compared with a tolerance relative to their own scale
(1e-4 of the largest) that any CPU's float32 sums meet.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torch import nn

from learners.frozen import BLOCKS, Tail, trunk_outputs
from learners.networks import batchnorms_folded, build_model, inference_copy
from learners.train import predict

RTOL = 1e-4  # of the largest |output|


def _model(arch: str = "dual") -> nn.Module:
    torch.manual_seed(0)  # the head's initial weights
    model, info = build_model(arch, "sim")
    assert info["loaded"], info
    return model.eval()


def _views(n_views: int, n: int = 3, seed: int = 1) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    return torch.randint(0, 256, (n, n_views, 3, 36, 64), generator=g, dtype=torch.uint8)


def _close(a: torch.Tensor | np.ndarray, b: torch.Tensor | np.ndarray) -> None:
    a, b = torch.as_tensor(a, dtype=torch.float64), torch.as_tensor(b, dtype=torch.float64)
    scale = b.abs().max().item()
    assert scale > 0
    err = (a - b).abs().max().item()
    assert err <= RTOL * scale, f"largest difference {err:.3g} against an output scale of {scale:.3g}"


def _batchnorms(model: nn.Module) -> list[nn.BatchNorm2d]:
    return [m for m in model.modules() if isinstance(m, nn.BatchNorm2d)]


@pytest.fixture(scope="module")
def dual() -> nn.Module:
    return _model("dual")


def test_the_check_sees_a_missing_batchnorm(dual):
    """The outputs depend on the input, and the unfolded network with one BatchNorm left out is outside the
    tolerance: the comparisons below can fail."""
    views = _views(2)
    with torch.no_grad():
        want = dual(views)
        assert (want[0] - want[1]).abs().max() > 100 * RTOL * want.abs().max()
        first = dual.social.features[0]
        kept, first[1] = first[1], nn.Identity()
        try:
            dropped = dual(views)
        finally:
            first[1] = kept
    with pytest.raises(AssertionError, match="largest difference"):
        _close(dropped, want)


@pytest.mark.parametrize("arch", ["dual", "single"])
def test_folded_network_gives_the_unfolded_outputs_and_is_put_back(arch):
    model = _model(arch)
    views = _views(model.n_views)
    bns = _batchnorms(model)
    assert len(bns) == 52 * len(model.encoders())  # every MobileNetV2 convolution's
    with torch.no_grad():
        want = model(views)
        with batchnorms_folded(model) as folded:
            assert folded is model and not _batchnorms(model)
            got = folded(views)
        assert _batchnorms(model) == bns  # the same modules, put back
        assert torch.equal(model(views), want)
    _close(got, want)


def test_inference_copy_gives_the_unfolded_outputs_and_leaves_the_model(dual):
    views = _views(2)
    with torch.no_grad():
        want = dual(views)
        copy = inference_copy(dual)
        assert copy is not dual and not _batchnorms(copy) and len(_batchnorms(dual)) == 104
        _close(copy(views), want)
        assert torch.equal(dual(views), want)


def test_predict_folded_gives_the_unfolded_outputs(dual):
    views = _views(2, n=5)
    with torch.no_grad():
        want = dual.eval()(views)
    idx = [4, 0, 2]
    folded = predict(dual, views, idx=idx, device="cpu", batch=2, amp=False)
    plain = predict(dual, views, idx=idx, device="cpu", batch=2, amp=False, fold=False)
    assert folded.shape == (3, 9)
    _close(plain, want[idx])
    _close(folded, want[idx])


@pytest.mark.parametrize("k", [3, 14, BLOCKS])
def test_frozen_trunk_with_folded_blocks_gives_the_unfolded_outputs(dual, k):
    """The trunk outputs (folded blocks) against the unfolded first k blocks, and the tail on them against the
    whole unfolded network."""
    views = _views(2)
    trunk = trunk_outputs(dual, views, k=k, device="cpu", batch=2)
    with torch.no_grad():
        for v, encoder in enumerate(dual.encoders()):
            maps = encoder.features[:k](dual.normalise(views[:, v]))
            _close(trunk[:, v], encoder.pool(maps) if k == BLOCKS else maps)
        _close(Tail(dual, k).eval()(trunk), dual(views))
    assert len(_batchnorms(dual)) == 104  # the trunk's folds are undone

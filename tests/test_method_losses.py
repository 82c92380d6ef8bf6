"""What DUCA, DARE++ and FedLGR do, batch by batch: each method's loss against a hand-computed value or a
reference formulation written out here, its stages, buffer and parameter groups (the protocol's runs and
resumption are tests/test_methods.py's)."""

from __future__ import annotations

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from torch import nn

from learners.methods.base import FoldContext
from learners.methods.darepp import DAREpp
from learners.methods.duca import DUCA
from learners.methods.ema import sobel_views
from learners.methods.fedlgr import FedLGR, LatentVAE, vae_loss
from learners.train import TrainSettings

N = 12  # samples in the fold


class Net(nn.Module):
    """One view of 3 x 4 x 4 uint8 -> an 8-wide root -> a linear head to nine scores (``head`` as the real
    networks name it)."""

    n_views = 1

    def __init__(self):
        super().__init__()
        self.root = nn.Linear(48, 8)
        self.head = nn.Linear(8, 9)

    def forward(self, x):
        return self.head(torch.relu(self.root(x.float().flatten(1) / 255)))


def _context(model: nn.Module, buffer: int = 6) -> FoldContext:
    g = torch.Generator().manual_seed(0)
    views = torch.randint(0, 256, (N, 1, 3, 4, 4), generator=g, dtype=torch.uint8)
    targets = torch.rand(N, 9, generator=g)
    return FoldContext(model=model, learner=model, inputs=views, views=views, targets=targets, rows=None,
                       device=torch.device("cpu"), settings=TrainSettings(lr=0.01, batch_size=4), buffer_size=buffer,
                       amp=False, wrap=lambda m: m, to_inputs=lambda v, m: v)


def _method(cls, opts=None, model=None, seed=0):
    torch.manual_seed(seed)
    method = cls(opts)
    method.start_fold(_context(model or Net()))
    method.rng = np.random.default_rng(seed)
    return method


def _constant(model: Net, value: float) -> Net:
    """Every output ``value`` whatever the input: zero head weights, the bias at ``value``."""
    with torch.no_grad():
        model.head.weight.zero_()
        model.head.bias.fill_(value)
    return model


def _grads(loss, params) -> list[torch.Tensor]:
    return list(torch.autograd.grad(loss, params, retain_graph=True, allow_unused=True))


# ---------------------------------------------------------------- DUCA
def test_duca_loss_is_the_working_model_shape_learner_and_memory_terms():
    """DUCA's loss against its formulation: the WM's and the IBL's MSE on the joint stream + buffer batch,
    consistency x MSE(WM, SM) on the buffer, share x MSE between WM and IBL each towards the other's detached
    output; the value and the gradients of both networks (the IBL reads the Sobel views)."""
    o = {"consistency": 0.3, "share": 0.2}
    m = _method(DUCA, o)
    ctx, wm, ibl, sm = m.ctx, m.ctx.model, m.ibl, m.average.model
    with torch.no_grad():  # three different networks
        for p in ibl.parameters():
            p.add_(0.1 * torch.randn_like(p))
        for p in sm.parameters():
            p.add_(0.1 * torch.randn_like(p))
    m.reservoir.add(np.arange(6, 12), np.zeros((6, 9)), m.rng)
    sel = torch.tensor([0, 1, 2, 3])
    x, y = ctx.inputs[sel], ctx.targets[sel]
    rng_state = m.rng.bit_generator.state
    out = wm(x)
    loss = m.loss(wm, x, y=y, sel=sel, out=out)

    m.rng.bit_generator.state = rng_state  # the same buffer draw
    buf = m.reservoir.indices[m.reservoir.sample(4, m.rng)]
    assert len(buf) == 4
    shape = sobel_views(ctx.views)
    joint = torch.cat([sel, torch.as_tensor(buf)])
    wm_all, ibl_all = wm(ctx.inputs[joint]), ibl(shape[joint])
    wm_out, ibl_out = wm_all[:4], ibl_all[:4]
    with torch.no_grad():
        sm_buf = sm(ctx.inputs[buf])
    target = ctx.targets[joint]
    wm_ref = (F.mse_loss(wm_all, target) + o["consistency"] * F.mse_loss(wm_all[4:], sm_buf)
              + o["share"] * F.mse_loss(wm_out, ibl_out.detach()))
    ibl_ref = F.mse_loss(ibl_all, target) + o["share"] * F.mse_loss(ibl_out, wm_out.detach())
    assert loss.item() == pytest.approx((wm_ref + ibl_ref).item(), rel=1e-5)
    for net, ref in ((wm, wm_ref), (ibl, ibl_ref)):
        params = list(net.parameters())
        for got, want in zip(_grads(loss, params), _grads(ref, params)):
            assert torch.allclose(got, want, rtol=1e-4, atol=1e-7)
    assert all(p.grad is None and not p.requires_grad for p in sm.parameters())  # the SM does not train


def test_duca_semantic_memory_is_a_stochastic_average_of_the_working_model():
    """sm_prob 1: every update is an EMA step (the first copies the WM, then decay); sm_prob 0: none."""
    m = _method(DUCA, {"sm_decay": 0.9, "sm_prob": 1.0})
    wm, sm = m.ctx.model, m.average.model
    sel = torch.tensor([0, 1])
    before = [p.detach().clone() for p in wm.parameters()]
    with torch.no_grad():
        for p in wm.parameters():
            p.add_(1.0)
    m.after_update(wm, None, y=None, sel=sel,
                   out=wm(m.ctx.inputs[sel]).detach())  # t = 0: decay min(0.9, 0) = 0, a copy
    assert all(torch.equal(e, p) for e, p in zip(sm.parameters(), wm.parameters()))
    with torch.no_grad():
        for p in wm.parameters():
            p.add_(1.0)
    m.after_update(wm, None, y=None, sel=sel, out=wm(m.ctx.inputs[sel]).detach())  # t = 1: decay min(0.9, 1/2)
    for e, b in zip(sm.parameters(), before):
        assert torch.allclose(e, b + 0.5 * 1.0 + 0.5 * 2.0)
    assert list(m.reservoir.indices) == [0, 1, 0, 1]  # each update's stream batch enters the reservoir
    never = _method(DUCA, {"sm_prob": 0.0})
    kept = [p.clone() for p in never.average.model.parameters()]
    with torch.no_grad():
        for p in never.ctx.model.parameters():
            p.add_(1.0)
    never.after_update(never.ctx.model, None, y=None, sel=sel, out=never.ctx.model(never.ctx.inputs[sel]).detach())
    assert all(torch.equal(e, k) for e, k in zip(never.average.model.parameters(), kept))


# ---------------------------------------------------------------- DARE++
def _darepp(stage_epoch: int | None):
    """A DARE++ on a constant-output network (every score 0.5), its reservoir full of samples whose stored
    outputs are 0; ``stage_epoch``: the epoch of the second domain that starts (None: the first domain)."""
    m = _method(DAREpp, {"alpha": 0.1, "beta": 0.5, "divergence": 2}, model=_constant(Net(), 0.5))
    m.reservoir.add(np.arange(6, 12), np.zeros((6, 9)), m.rng)
    with torch.no_grad():
        m.ctx.targets[6:] = 1.0  # the buffer's labels
        m.ctx.targets[:6] = 0.0  # the stream's
    if stage_epoch is not None:
        m.first = False
        for _ in range(stage_epoch + 1):
            m.start_epoch(m.rng)
    return m


def _darepp_loss(m) -> float:
    sel = torch.tensor([0, 1, 2])
    x, y = m.ctx.inputs[sel], m.ctx.targets[sel]
    return m.loss(m.ctx.model, x, y=y, sel=sel, out=m.ctx.model(x)).item()


def test_darepp_loss_by_stage_on_a_hand_computed_case():
    """Outputs 0.5; stream labels 0, buffer labels 1, stored outputs 0: the stream term (0.5)^2 = 0.25, the
    buffer-label term beta x 0.25, the stored-output term alpha x 0.25 in adaptation only, neither in
    refinement."""
    divergence = _darepp(stage_epoch=0)
    assert divergence.stage() == "divergence"
    assert _darepp_loss(divergence) == pytest.approx(0.25 + 0.5 * 0.25)
    adaptation = _darepp(stage_epoch=2)  # past the 2 divergence epochs
    assert adaptation.stage() == "adaptation"
    assert _darepp_loss(adaptation) == pytest.approx(0.25 + 0.5 * 0.25 + 0.1 * 0.25)
    adaptation.refining = True
    assert adaptation.stage() == "refinement" and _darepp_loss(adaptation) == pytest.approx(0.25)
    first = _darepp(stage_epoch=None)  # the first domain has no divergence stage
    first.start_epoch(first.rng)
    assert first.stage() == "adaptation"


def test_darepp_holds_the_encoders_in_divergence_and_fills_the_buffer_in_adaptation_only():
    m = _darepp(stage_epoch=0)
    model = m.ctx.model
    assert [p.requires_grad for p in model.root.parameters()] == [False, False]
    assert all(p.requires_grad for p in model.head.parameters())
    sel = torch.tensor([0, 1])
    held = len(m.reservoir)
    m.after_update(model, None, y=None, sel=sel, out=model(m.ctx.inputs[sel]).detach())
    assert len(m.reservoir) == held and m.reservoir.seen == 6  # divergence: nothing enters (IRS)
    m.start_epoch(m.rng)  # the second divergence epoch
    m.start_epoch(m.rng)  # adaptation
    assert m.stage() == "adaptation" and all(p.requires_grad for p in model.parameters())
    m.after_update(model, None, y=None, sel=sel, out=model(m.ctx.inputs[sel]).detach())
    assert m.reservoir.seen == 8  # adaptation: the stream batch is offered to the reservoir
    m.refining = True
    m.after_update(model, None, y=None, sel=sel, out=model(m.ctx.inputs[sel]).detach())
    assert m.reservoir.seen == 8


# ---------------------------------------------------------------- FedLGR
def test_fedlgr_vae_loss_on_hand_computed_cases():
    """Reconstruction sum of squares per sample + the KL divergence to N(0, I) (mean over the batch)."""
    v = torch.rand(5, 17)
    zero = torch.zeros(5, 4)
    assert vae_loss(v, v, mu=zero, logvar=zero).item() == pytest.approx(0.0, abs=1e-7)
    assert vae_loss(v + 1, v, mu=zero, logvar=zero).item() == pytest.approx(17.0)  # 17 unit errors a sample
    assert vae_loss(v, v, mu=zero + 1, logvar=zero).item() == pytest.approx(4 * 0.5)  # KL of N(1, 1): 1/2 a dimension
    logvar = torch.full((5, 4), np.log(2.0))  # KL of N(0, 2): (2 - 1 - ln 2) / 2 a dimension
    assert vae_loss(v, v, mu=zero, logvar=logvar).item() == pytest.approx(4 * (2 - 1 - np.log(2)) / 2, rel=1e-6)


def test_fedlgr_trains_the_root_slower_than_the_task_layers():
    m = _method(FedLGR, {"root_lr": 0.1})
    root, head = m.parameters(m.ctx.model)
    assert root["lr"] == pytest.approx(0.001) and head["lr"] == pytest.approx(0.01)
    assert {id(p) for p in head["params"]} == {id(p) for p in m.ctx.model.head.parameters()}
    assert {id(p) for p in root["params"]} == {id(p) for p in m.ctx.model.root.parameters()}


def test_fedlgr_loss_adds_the_head_on_generated_features():
    """Without a generator: the MSE; with one: + replay_weight x MSE(head(h), y) on as many generated
    (feature, score) pairs as the batch, the scores clamped to [0, 1]."""
    m = _method(FedLGR, {"replay_weight": 0.7})
    model, ctx = m.ctx.model, m.ctx
    sel = torch.tensor([0, 1, 2])
    x, y = ctx.inputs[sel], ctx.targets[sel]
    out = model(x)
    assert m.loss(model, x, y=y, sel=sel, out=out).item() == pytest.approx(F.mse_loss(out, y).item())
    m.generator = LatentVAE(8, latent=4).eval()
    torch.manual_seed(5)
    loss = m.loss(model, x, y=y, sel=sel, out=out)
    torch.manual_seed(5)
    h, yg = m.generator.sample(3, "cpu")
    assert h.shape == (3, 8) and yg.min() >= 0 and yg.max() <= 1
    assert loss.item() == pytest.approx((F.mse_loss(out, y) + 0.7 * F.mse_loss(model.head(h), yg)).item(), rel=1e-6)


def test_fedlgr_generator_learns_the_root_features_and_scores_of_a_domain():
    """features() is what the head reads (the root's output); after a domain the generator draws pairs
    like the domain's: its scores near the domain's (all 0.8 here), its features near the root's mean."""
    m = _method(FedLGR, {"gen_epochs": 300, "latent": 4})
    ctx, model = m.ctx, m.ctx.model
    idx = np.arange(N)
    with torch.no_grad():
        root = torch.relu(model.root(ctx.inputs.float().flatten(1) / 255))
        ctx.targets[:] = 0.8
    assert torch.allclose(m.features(idx), root)
    m.end_step("Home", idx, np.random.default_rng(0))
    torch.manual_seed(0)
    h, yg = m.generator.sample(400, "cpu")
    assert h.shape == (400, 8)
    assert abs(yg.mean().item() - 0.8) < 0.1
    assert (h.mean(0) - root.mean(0)).abs().max().item() < 0.1  # the features are 0-0.5

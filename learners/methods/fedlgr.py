"""FedLGR (Churamani, Checker, Dogan, Chiang & Gunes, 2024, "Feature Aggregation with Latent Generative
Replay for Federated Continual Learning of Socially Appropriate Robot Behaviours"), on one robot.

The network is split as the paper's FedRoot does: the **root** (the encoders, up to the
features the head reads) and the **task layers** (the head). The root learns at a much
smaller rate than the task layers (``root_lr`` x the learning rate; the paper's eta_R << eta_T).
Each client embeds a **generator** of the root's feature embeddings for pseudo-rehearsal:
after each domain a variational auto-encoder (:class:`LatentVAE`) is fitted to the domain's
(feature, score) pairs joined by as many pairs it generates of the earlier domains (so it
keeps them), and while later domains train every batch is joined by as many generated
pairs, on which the head is trained with MSE. No images are stored.

Not reproduced, because this project trains one learner on one robot: the federation itself
(several clients, and FedRoot averaging of the roots across them, which is the identity
with one client). See the README.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from . import register
from .base import Method, Option, cpu_state


class LatentVAE(nn.Module):
    """A VAE on [features || scores] (scores on [0, 1]): generated features come with their scores."""

    def __init__(self, width: int, latent: int = 32, hidden: int = 256, outputs: int = 9):
        super().__init__()
        self.width, self.latent, self.outputs = width, latent, outputs
        self.encoder = nn.Sequential(nn.Linear(width + outputs, hidden), nn.ReLU(), nn.Linear(hidden, 2 * latent))
        self.decoder = nn.Sequential(nn.Linear(latent, hidden), nn.ReLU(), nn.Linear(hidden, width + outputs))

    def forward(self, v: torch.Tensor):
        mu, logvar = self.encoder(v).chunk(2, dim=1)
        z = mu + torch.randn_like(mu) * (0.5 * logvar).exp()
        return self.decoder(z), mu, logvar

    @torch.no_grad()
    def sample(self, n: int, device) -> tuple[torch.Tensor, torch.Tensor]:
        v = self.decoder(torch.randn(n, self.latent, device=device))
        return v[:, : self.width], v[:, self.width :].clamp(0, 1)


def vae_loss(recon, v, *, mu, logvar) -> torch.Tensor:
    return F.mse_loss(recon, v, reduction="sum") / len(v) - 0.5 * torch.mean(
        torch.sum(1 + logvar - mu.pow(2) - logvar.exp(), dim=1))


class _HeadInput:
    """Captures what a network's ``head`` is called with (the root's feature embedding)."""

    def __init__(self, learner: nn.Module):
        self.value = None
        self.handle = learner.head.register_forward_pre_hook(self._keep)

    def _keep(self, module, args):
        self.value = args[0]


@register
class FedLGR(Method):
    name = "fedlgr"
    summary = "FedLGR on one robot: slow root, fast task layers, latent generative replay (VAE)"
    options = {"root_lr": Option(0.1, "root (encoder) learning rate as a fraction of the task layers'", low=0.0),
               "latent": Option(32, "VAE latent size", low=1),
               "gen_epochs": Option(100, "VAE epochs after each domain", low=1),
               "replay_weight": Option(1.0, "weight of the pseudo-rehearsal loss", low=0.0)}

    def start_fold(self, ctx) -> None:
        super().start_fold(ctx)
        self.generator = None

    def parameters(self, model):
        head = list(model.head.parameters())
        ids = {id(p) for p in head}
        root = [p for p in model.parameters() if id(p) not in ids]
        return [{"params": root, "lr": self.ctx.settings.lr * self.opts["root_lr"]},
                {"params": head, "lr": self.ctx.settings.lr}]

    def extra_modules(self):
        return [self.generator] if self.generator is not None else []

    def loss(self, model, x, *, y, sel, out):
        loss = F.mse_loss(out, y)
        if self.generator is not None:
            self.generator.eval()
            h, yg = self.generator.sample(len(sel), out.device)
            loss = loss + self.opts["replay_weight"] * F.mse_loss(model.head(h).float(), yg)
        return loss

    @torch.no_grad()
    def features(self, idx) -> torch.Tensor:
        learner = self.ctx.learner
        probe = _HeadInput(learner)
        was = learner.training
        learner.eval()
        out = []
        try:
            for lo in range(0, len(idx), 128):
                x, _ = self.batch(idx[lo : lo + 128])
                learner(x)
                out.append(probe.value.float())
        finally:
            probe.handle.remove()
            learner.train(was)
        return torch.cat(out)

    def end_step(self, domain, train_idx, rng) -> None:
        ctx = self.ctx
        feats = self.features(train_idx)
        data = torch.cat([feats, ctx.targets[torch.as_tensor(train_idx).to(ctx.targets.device)].to(ctx.device)], 1)
        if self.generator is not None:  # keep the earlier domains: join as many generated pairs
            h, yg = self.generator.sample(len(data), ctx.device)
            data = torch.cat([data, torch.cat([h, yg], 1)])
        g = torch.Generator().manual_seed(int(rng.integers(2**31)))
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(int(rng.integers(2**31)))
            vae = LatentVAE(feats.shape[1], self.opts["latent"]).to(ctx.device)
            opt = torch.optim.Adam(vae.parameters(), lr=1e-3)
            vae.train()
            for _ in range(self.opts["gen_epochs"]):
                for b in torch.randperm(len(data), generator=g).split(ctx.settings.batch_size):
                    v = data[b.to(data.device)]
                    recon, mu, logvar = vae(v)
                    loss = vae_loss(recon, v, mu=mu, logvar=logvar)
                    opt.zero_grad(set_to_none=True)
                    loss.backward()
                    opt.step()
        self.generator = vae.eval()

    def state_dict(self) -> dict:
        if self.generator is None:
            return {"generator": None}
        return {"generator": cpu_state(self.generator.state_dict()),
                "width": self.generator.width}

    def load_state_dict(self, state) -> None:
        if state.get("generator") is not None:
            self.generator = LatentVAE(state["width"], self.opts["latent"]).to(self.ctx.device)
            self.generator.load_state_dict(state["generator"])
            self.generator.eval()

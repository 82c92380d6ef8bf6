"""Training one step of a regime (a domain for CL/FT, all domains for joint) and prediction.

Adam (lr 0.003, no weight decay; torch's fused kernel, :func:`adam`), a linear schedule with 5 % warm-up over the
step's optimisation steps, grad-norm clipping at 1.0 (unscaled first under AMP),
fp16 autocast + GradScaler on CUDA only, batch 32, up to 60 epochs with early
stopping on the validation loss (patience 15, min delta 0.003) restoring the best
weights. MSE on targets scaled to [0, 1].

Early stopping: an epoch improves when its validation loss is below the best so far by more
than ``min_delta``; the weights of the last improving epoch are restored when the patience
runs out, when the last epoch is reached without it running out, and after a non-finite
validation loss (:func:`train_step` restores them after the loop however it ends).

``precise_bn`` (not in the paper; the run turns it on when the encoders start
from random weights): before each validation the BatchNorm running statistics are
recomputed on the epoch's training samples (torch's ``swa_utils.update_bn``, the
"PreciseBN" of Wu & Johnson 2021). Randomly initialised MobileNetV2 trained for a
few dozen steps at lr 0.003 otherwise keeps running statistics of much older
weights, and in eval mode its features stop depending on the image: the model
predicts one constant score vector.

A continual-learning method (:mod:`learners.methods`) plugs in through ``hooks``: each
epoch's samples, the batch loss, what follows each update, the network that is validated.
With ER's replay buffer (CL) every epoch mixes the n current samples with n replay
samples split evenly over the past domains (the paper's 1:1 mixing), shuffled
together (ER's ``mix=domain`` draws that mix once per domain instead, :mod:`learners.methods.er`). All randomness (shuffling, replay draws, dropout) comes from ``seed``,
so a step's result depends only on the model it starts from, the buffer and the
seed: resuming after a completed step gives the same result.
"""

from __future__ import annotations

import contextlib
import copy
import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from .replay import ReplayBuffer


@dataclass(frozen=True)
class TrainSettings:
    lr: float = 0.003
    batch_size: int = 32
    epochs: int = 60
    warmup: float = 0.05
    clip: float = 1.0
    patience: int = 15
    min_delta: float = 0.003
    amp: bool = True  # fp16 autocast + GradScaler, used on CUDA only
    precise_bn: bool = False  # recompute BatchNorm statistics on the epoch's samples before validating


def linear_schedule(optimizer, total_steps: int, warmup: float = 0.05):
    """Linear warm-up over ``warmup`` x total steps, then linear decay to 0."""
    warm = max(1, math.ceil(warmup * total_steps))

    def factor(step: int) -> float:
        if step < warm:
            return (step + 1) / warm
        return max(0.0, (total_steps - step) / max(1, total_steps - warm))

    return torch.optim.lr_scheduler.LambdaLR(optimizer, factor)


def epoch_indices(train_idx: np.ndarray, replay: ReplayBuffer | None, rng: np.random.Generator) -> np.ndarray:
    """One epoch's samples: the current ones plus as many replay samples (1:1), shuffled."""
    extra = replay.draw(len(train_idx), rng) if replay is not None else np.zeros(0, np.int64)
    return rng.permutation(np.concatenate([np.asarray(train_idx, np.int64), extra]))


def autocast(device: torch.device, amp: bool):
    """fp16 autocast on CUDA only; a no-op elsewhere."""
    if amp and device.type == "cuda":
        return torch.autocast("cuda", dtype=torch.float16)
    return contextlib.nullcontext()


@torch.no_grad()
def predict(model: nn.Module, views: torch.Tensor, *, idx, device, batch: int | None = None, amp: bool = True,
            fold: bool = True) -> np.ndarray:
    """Model outputs (on the [0, 1] target scale) for ``views[idx]``, N x 9 float64, with ``fold`` its
    convolutions' BatchNorms folded in (:func:`learners.networks.batchnorms_folded`: a copy of the
    convolutions, which a dataset's predictions repay and an epoch's validation does not)."""
    from .networks import batchnorms_folded, inference_batch

    device = torch.device(device)
    batch = batch or inference_batch(device)
    model.eval()
    idx = torch.as_tensor(np.asarray(idx, np.int64))
    out = []
    with batchnorms_folded(model) if fold else contextlib.nullcontext(model) as net:
        for lo in range(0, len(idx), batch):
            x = views[idx[lo : lo + batch].to(views.device)].to(device, non_blocking=True)
            with autocast(device, amp):
                out.append(net(x).float().cpu())
    return torch.cat(out).double().numpy() if out else np.zeros((0, 9))


def val_loss(model, views, *, targets, idx, device, amp: bool = True) -> float:
    """The validation MSE, every epoch: :func:`predict` without folding (not worth its copies)."""
    pred = predict(model, views, idx=idx, device=device, amp=amp, fold=False)
    true = targets[torch.as_tensor(np.asarray(idx, np.int64), device=targets.device)].cpu().numpy()
    return float(np.mean((pred - true) ** 2))


def update_bn(model: nn.Module, views: torch.Tensor, *, idx, device, batch: int) -> None:
    """Recompute every BatchNorm's running mean and variance on ``views[idx]`` (train-mode forward, no grad)."""
    from torch.optim.swa_utils import update_bn as _update_bn

    idx = torch.as_tensor(idx)
    batches = (views[idx[lo : lo + batch].to(views.device)].to(device) for lo in range(0, len(idx), batch))
    with torch.no_grad():
        _update_bn(batches, model)


class LoopHooks:
    """What :func:`train_step` asks of a continual-learning method at each epoch and batch; these defaults are
    plain fine-tuning. :class:`learners.methods.base.Method` extends it; a method overrides what it changes."""

    loss_fn: nn.Module = nn.MSELoss()
    rng: np.random.Generator | None = None

    def epoch_indices(self, train_idx: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        return rng.permutation(np.asarray(train_idx, np.int64))

    def epoch_size(self, n: int) -> int:
        return n

    def start_epoch(self, rng: np.random.Generator) -> None:
        """Before an epoch's first batch: ``self.rng`` is the epoch's generator (a method's own replay draws)."""
        self.rng = rng

    def loss(self, model: nn.Module, x: torch.Tensor, *, y: torch.Tensor, sel: torch.Tensor,
             out: torch.Tensor) -> torch.Tensor:
        """The training loss of a batch (``out`` = ``model(x)``, float32): MSE on the [0, 1] targets."""
        return self.loss_fn(out, y)

    def after_update(self, model: nn.Module, x, *, y, sel, out) -> None:
        """After each optimiser step (e.g. reservoir insertion, EMA update)."""

    def parameters(self, model: nn.Module):
        """What the optimiser updates (default: all of the learner's parameters); a list of param groups or params."""
        return model.parameters()

    def evaluator(self, model: nn.Module) -> nn.Module:
        """The network whose validation loss drives early stopping (default: the one that trains)."""
        return model

    def snapshot(self):
        """The method's own part of the best epoch's state (restored with the model's best weights)."""
        return None

    def restore(self, snap) -> None:
        """Restore :meth:`snapshot` (None: nothing)."""

    def extra_modules(self) -> list[nn.Module]:
        """Other trained networks (their train/eval mode follows the learner's)."""
        return []


class ReplayHooks(LoopHooks):
    """Experience replay's batch hooks: every epoch mixes the current samples 1:1 with ``self.replay``'s."""

    replay: ReplayBuffer

    def epoch_indices(self, train_idx, rng):
        return epoch_indices(train_idx, self.replay, rng)

    def epoch_size(self, n: int) -> int:
        return n * (2 if len(self.replay) else 1)


def default_hooks(replay: ReplayBuffer | None) -> LoopHooks:
    """The batch hooks of plain training: ER's replay with a buffer, fine-tuning without."""
    if replay is None:
        return LoopHooks()
    hooks = ReplayHooks()
    hooks.replay = replay
    return hooks


def adam(params, lr: float) -> torch.optim.Adam:
    """Adam without weight decay, as torch's fused kernel: one pass over each parameter per step, where the
    default on the CPU (the for-loop implementation) runs a dozen elementwise ops per parameter. Same
    algorithm; the float results differ from the for-loop's in the last bits, which training amplifies
    (``benchmarks/bench_training.py`` measures the speed). Torch's default where the device has no fused
    kernel."""
    params = list(params)
    try:
        return torch.optim.Adam(params, lr=lr, weight_decay=0.0, fused=True)
    except RuntimeError:  # parameters on a device without the fused kernel
        return torch.optim.Adam(params, lr=lr, weight_decay=0.0)


def train_step(model: nn.Module, views: torch.Tensor, *, targets: torch.Tensor, train_idx, val_idx,
               settings: TrainSettings, seed: int, device, replay: ReplayBuffer | None = None,
               on_epoch: Callable[[dict], None] | None = None, hooks=None) -> list[dict]:
    """Train ``model`` in place on ``train_idx`` (+ replay) with early stopping on ``val_idx``.

    ``views`` is uint8 N x V x 3 x H x W (on the CPU or already on ``device``),
    ``targets`` float32 N x 9 on [0, 1]. ``hooks`` is a continual-learning method
    (:class:`LoopHooks`, e.g. a :class:`learners.methods.base.Method`: each epoch's samples, the loss, what
    follows each update, the network validated); without one, ``replay`` gives ER or plain fine-tuning.
    Returns the per-epoch history.
    """
    hooks = hooks if hooks is not None else default_hooks(replay)
    device = torch.device(device)
    train_idx = np.asarray(train_idx, np.int64)
    rng = np.random.default_rng(seed)
    per_epoch = hooks.epoch_size(len(train_idx))
    steps_per_epoch = math.ceil(per_epoch / settings.batch_size)
    optimizer = adam(hooks.parameters(model), settings.lr)
    trained = [p for group in optimizer.param_groups for p in group["params"]]
    schedule = linear_schedule(optimizer, settings.epochs * steps_per_epoch, settings.warmup)
    use_amp = settings.amp and device.type == "cuda"
    scaler = torch.amp.GradScaler("cuda", enabled=use_amp)
    best, best_state, wait, history = math.inf, None, 0, []
    devices = [device.index or 0] if device.type == "cuda" else []
    with torch.random.fork_rng(devices=devices):
        torch.manual_seed(seed)
        for epoch in range(settings.epochs):
            for module in (model, *hooks.extra_modules()):
                module.train()
            start, total, seen = time.perf_counter(), 0.0, 0
            order = torch.from_numpy(hooks.epoch_indices(train_idx, rng))
            hooks.start_epoch(rng)
            for lo in range(0, len(order), settings.batch_size):
                sel = order[lo : lo + settings.batch_size]
                x = views[sel.to(views.device)].to(device, non_blocking=True)
                y = targets[sel.to(targets.device)].to(device, non_blocking=True)
                with autocast(device, settings.amp):
                    out = model(x).float()
                    loss = hooks.loss(model, x, y=y, sel=sel, out=out)
                optimizer.zero_grad(set_to_none=True)
                scaler.scale(loss).backward()
                scaler.unscale_(optimizer)
                nn.utils.clip_grad_norm_(trained, settings.clip)
                scaler.step(optimizer)
                scaler.update()
                schedule.step()
                hooks.after_update(model, x, y=y, sel=sel, out=out.detach())
                total += float(loss.detach()) * len(sel)
                seen += len(sel)
            if settings.precise_bn:
                update_bn(model, views, idx=order, device=device, batch=settings.batch_size)
            train_time = time.perf_counter() - start
            val = val_loss(hooks.evaluator(model), views, targets=targets, idx=val_idx, device=device, amp=settings.amp)
            improved = val < best - settings.min_delta
            if improved:
                best, wait = val, 0
                best_state = (copy.deepcopy(model.state_dict()), hooks.snapshot())
            else:
                wait += 1
            row = {"epoch": epoch + 1, "train_loss": total / max(1, seen), "val_loss": val, "best_val": best,
                   "improved": bool(improved), "lr": schedule.get_last_lr()[0], "samples": seen,
                   "train_s": train_time, "epoch_s": time.perf_counter() - start}
            history.append(row)
            if on_epoch:
                on_epoch(row)
            if wait >= settings.patience or not math.isfinite(val):
                break
    if best_state is not None:
        model.load_state_dict(best_state[0])
        hooks.restore(best_state[1])
    return history

"""What a continual-learning method is to the protocol: a small plugin on the training loop.

The protocol (:mod:`learners.protocol`) runs every method the same way: per fold it builds
the model, calls :meth:`Method.start_fold`, then for each step (a domain, or all domains
for a joint method) :meth:`Method.fit` (by default :func:`learners.train.train_step` with
the method's batch hooks), :meth:`Method.end_step` (what the method stores after a domain)
and :meth:`Method.predict`; the checkpoint holds :meth:`Method.state_dict`. A method adds
to the loss (:meth:`Method.loss`), chooses each epoch's samples (:meth:`Method.epoch_indices`,
e.g. replay), sees every update (:meth:`Method.after_update`), and may predict with another
network than the one it trains (:meth:`Method.predictor`, e.g. an EMA "semantic memory").

A method's options are declared as :class:`Option` s; ``edd-sim train --method NAME
--opt KEY=VALUE`` sets them, and each one is checked before any training.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
import torch
from torch import nn

from ..train import LoopHooks, predict, train_step
from edd_sim.errors import EddSimError


class MethodError(EddSimError):
    """A bad method name or option (the protocol reports it as a ProtocolError)."""


def cpu_state(state: dict) -> dict:
    """A state dict's tensors on the CPU (for checkpoints)."""
    return {n: t.cpu() for n, t in state.items()}


@dataclass(frozen=True)
class Option:
    default: Any
    help: str
    low: float | None = None  # inclusive lower bound (numbers)
    high: float | None = None  # inclusive upper bound (numbers)
    choices: tuple = ()

    def parse(self, method: str, key: str, value):
        kind = type(self.default)
        where = f"--opt {key} (method {method})"
        if isinstance(value, str) and kind is not str:
            try:
                value = kind(value) if kind is not bool else {"true": True, "false": False}[value.lower()]
            except (ValueError, KeyError):
                raise MethodError(f"{where}: expected {kind.__name__}, got {value!r}") from None
        if kind is float and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        if not isinstance(value, kind) or (kind is int and isinstance(value, bool)):
            raise MethodError(f"{where}: expected {kind.__name__}, got {value!r}")
        if kind in (int, float):
            if not math.isfinite(value) or (self.low is not None and value < self.low) \
                    or (self.high is not None and value > self.high):
                bounds = f"[{self.low if self.low is not None else '-inf'}, {self.high if self.high is not None else 'inf'}]"
                raise MethodError(f"{where}: must be a finite number in {bounds}, got {value!r}")
        if self.choices and value not in self.choices:
            raise MethodError(f"{where}: expected one of {', '.join(map(str, self.choices))}, got {value!r}")
        return value


@dataclass
class FoldContext:
    """What a method may use in a fold: the model and its training view.

    ``learner`` is what trains (the model itself, or with ``--freeze-blocks`` its
    :class:`learners.frozen.Tail` on cached trunk outputs), ``inputs`` what it reads
    (the views or the trunk outputs), ``views`` the fold's uint8 views, ``rows`` the
    dataset rows (image paths, domains). ``wrap(model)`` gives the learner of another
    model of the same architecture, ``to_inputs(views, model)`` its inputs.
    """

    model: nn.Module
    learner: nn.Module
    inputs: torch.Tensor
    views: torch.Tensor
    targets: torch.Tensor
    rows: Any  # pandas.DataFrame
    device: torch.device
    settings: Any  # learners.train.TrainSettings
    buffer_size: int
    amp: bool
    wrap: Callable[[nn.Module], nn.Module]
    to_inputs: Callable[[torch.Tensor, nn.Module], torch.Tensor]


class Method(LoopHooks):
    """The default method: plain fine-tuning of the current step's samples (no replay). Its batch hooks are
    :class:`learners.train.LoopHooks`' (a method overrides what it changes)."""

    name: ClassVar[str] = ""
    summary: ClassVar[str] = ""
    joint: ClassVar[bool] = False  # one step on all domains
    regime: ClassVar[str] = "ft"  # the RunConfig regime it corresponds to (cl: uses the replay buffer)
    options: ClassVar[dict[str, Option]] = {}
    buffer: ClassVar[str] = ""  # what --buffer sizes for this method ("" : it keeps no samples)

    def __init__(self, opts: dict | None = None):
        self.opts = {k: o.default for k, o in self.options.items()} | dict(opts or {})
        self.ctx: FoldContext | None = None
        self.loss_fn = nn.MSELoss()

    # ---------------------------------------------------------------- checks and life cycle
    @classmethod
    def check(cls, cfg) -> None:
        """Raise MethodError for a run this method cannot do (before anything is read or written)."""

    def start_fold(self, ctx: FoldContext) -> None:
        self.ctx = ctx
        self.rng: np.random.Generator | None = None

    def fit(self, train_idx, val_idx, *, seed: int, on_epoch=None) -> list[dict]:
        ctx = self.ctx
        return train_step(ctx.learner, ctx.inputs, targets=ctx.targets, train_idx=train_idx, val_idx=val_idx,
                          settings=ctx.settings, seed=seed, device=ctx.device,
                          on_epoch=on_epoch, hooks=self)

    def end_step(self, domain: str, train_idx: np.ndarray, rng: np.random.Generator) -> None:
        """After a step: what the method stores (buffer, importances, a copy of the model)."""

    def predictor(self) -> nn.Module:
        """The network that validates and predicts (the learner; an EMA copy for some methods)."""
        return self.ctx.learner

    def predictor_state(self) -> dict | None:
        """The full model's state_dict to evaluate a finished run with, when it is not the trained model."""
        return None

    def predict(self, idx) -> np.ndarray:
        return predict(self.predictor(), self.ctx.inputs, idx=idx, device=self.ctx.device, amp=self.ctx.amp)

    def state_dict(self) -> dict:
        return {}

    def load_state_dict(self, state: dict) -> None:
        """Restore what :meth:`state_dict` returned (after :meth:`start_fold`)."""

    # ---------------------------------------------------------------- helpers
    def batch(self, idx: np.ndarray):
        """(inputs, targets) of dataset rows ``idx`` on the device."""
        ctx = self.ctx
        sel = torch.as_tensor(np.asarray(idx, np.int64))
        return (ctx.inputs[sel.to(ctx.inputs.device)].to(ctx.device),
                ctx.targets[sel.to(ctx.targets.device)].to(ctx.device))

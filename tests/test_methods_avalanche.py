"""This project's EWC penalty, LwF distillation and DER++ loss against Avalanche's (avalanche-lib 0.6.0,
the test extra) on a tiny model and batch, to 1e-6."""

import copy
import os
from types import SimpleNamespace

import numpy as np
import pytest
import torch
import torch.nn.functional as F

os.environ.setdefault("WANDB_MODE", "disabled")
pytest.importorskip("avalanche", reason="avalanche-lib is the test extra (scripts/setup.sh installs it)")

from learners.methods import FoldContext, build_method  # noqa: E402
from learners.methods.derpp import der_loss  # noqa: E402
from learners.networks import regression_head  # noqa: E402


def _data(n=12, width=16, seed=0):
    g = torch.Generator().manual_seed(seed)
    return torch.randn(n, width, generator=g), torch.rand(n, 9, generator=g)


def _model(seed=0, width=16):
    torch.manual_seed(seed)
    return regression_head(width, hidden=(8,))


def _ctx(model, x, y):
    return FoldContext(model=model, learner=model, inputs=x, views=x, targets=y, rows=None,
                       device=torch.device("cpu"), settings=None, buffer_size=0, amp=False,
                       wrap=lambda m: m, to_inputs=lambda v, m: v)


def _nudge(model, seed):
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for p in model.parameters():
            p.add_(0.05 * torch.randn(p.shape, generator=g))


@pytest.mark.parametrize("batch", [1, 4])
def test_online_ewc_importance_and_penalty_match_avalanche(batch):
    from torch.utils.data import TensorDataset

    from avalanche.training.plugins import EWCPlugin
    from avalanche.training.utils import copy_params_dict

    x, y = _data()
    model = _model()
    ewc = build_method("ewc", {"lambda": "7.5", "gamma": "0.8", "fisher_batch": str(batch)})
    ewc.start_fold(_ctx(model, x, y))
    plugin = EWCPlugin(ewc_lambda=7.5, mode="online", decay_factor=0.8)
    optimizer = torch.optim.SGD(model.parameters(), lr=0.1)
    for t, idx in enumerate([np.arange(0, 6), np.arange(6, 12)]):
        _nudge(model, t + 1)
        ewc.end_step(f"D{t}", idx, np.random.default_rng(0))
        t_labels = torch.zeros(len(idx), dtype=torch.long)
        imp = plugin.compute_importances(model, torch.nn.MSELoss(), optimizer, TensorDataset(x[idx], y[idx], t_labels),
                                         "cpu", batch)
        plugin.update_importances(imp, t)
        plugin.saved_params[t] = copy_params_dict(model)  # what its after_training_exp keeps
    for n, _ in model.named_parameters():
        torch.testing.assert_close(ewc.importance[n], plugin.importances[1][n].data, atol=1e-6, rtol=0)
    _nudge(model, 9)
    strategy = SimpleNamespace(clock=SimpleNamespace(train_exp_counter=2), model=model, device="cpu",
                               loss=torch.zeros(()))
    plugin.before_backward(strategy)
    out = model(x).float()
    ours = ewc.loss(model, x, y=y, sel=torch.arange(12), out=out) - F.mse_loss(out, y)
    assert float(strategy.loss.detach()) > 0
    assert abs(float(ours.detach()) - float(strategy.loss.detach())) < 1e-6


def test_lwf_distillation_matches_avalanche():
    from avalanche.training import LearningWithoutForgetting

    x, y = _data()
    model = _model()
    lwf = build_method("lwf", {"loss": "kd", "lambda": "0.7", "temperature": "2.0"})
    lwf.start_fold(_ctx(model, x, y))
    lwf.end_step("D0", np.arange(6), np.random.default_rng(0))
    theirs = LearningWithoutForgetting(alpha=0.7, temperature=2.0)
    theirs.prev_model = copy.deepcopy(model).eval()
    theirs.prev_classes_by_task[0] = set(range(9))
    _nudge(model, 3)
    model.eval()  # dropout off: both compute the current outputs once, here
    out = model(x).float()
    ours = (lwf.loss(model, x, y=y, sel=torch.arange(12), out=out) - F.mse_loss(out, y)).detach()
    assert float(ours) > 0
    assert abs(float(ours) - float(theirs(x, out, model).detach())) < 1e-6


def test_der_loss_matches_avalanche_der():
    """Avalanche's DER strategy (classification: cross-entropy on labels, one buffer batch for both replay
    terms) trained for real on two tiny experiences; each replay batch's loss is recomputed with
    :func:`der_loss` (the label loss and the two buffer batches as Avalanche uses them)."""
    from avalanche.benchmarks.utils.classification_dataset import _make_taskaware_tensor_classification_dataset
    from avalanche.benchmarks.scenarios.dataset_scenario import benchmark_from_datasets
    from avalanche.core import SupervisedPlugin
    from avalanche.training import DER

    g = torch.Generator().manual_seed(1)

    def experience(n):  # (x, y, task label 0): Avalanche's task-aware tensor dataset
        return _make_taskaware_tensor_classification_dataset(
            torch.randn(n, 16, generator=g), torch.randint(0, 9, (n,), generator=g), task_labels=0)

    bench = benchmark_from_datasets(train=[experience(16), experience(16)], test=[experience(4), experience(4)])
    seen = []

    class Capture(SupervisedPlugin):
        def before_backward(self, strategy, **kwargs):
            if strategy.replay_loader is not None:
                m = strategy.batch_size_mem
                out, yb = strategy.mb_output, strategy.mb_y
                ours = der_loss(out[m:], yb[m:], logit_out=out[:m], stored_logits=strategy.batch_logits,
                                label_out=out[:m], label_y=yb[:m], alpha=0.3, beta=0.6,
                                label_loss=F.cross_entropy)
                seen.append((float(ours), float(strategy.loss)))

    torch.manual_seed(0)
    model = regression_head(16, hidden=(8,))
    strategy = DER(model=model, optimizer=torch.optim.SGD(model.parameters(), lr=0.05), mem_size=8,
                   batch_size_mem=4, alpha=0.3, beta=0.6, train_mb_size=4, train_epochs=1, device="cpu",
                   plugins=[Capture()], evaluator=None)
    for exp in bench.train_stream:
        strategy.train(exp)
    assert seen, "Avalanche's DER never replayed"
    for ours, theirs in seen:
        assert abs(ours - theirs) < 1e-6

"""learners.avalanche_benchmark on a sequence ``generate`` wrote: Avalanche's own Naive and Replay strategies
train through it with a regression loss, and its own metrics run."""

import os

import numpy as np
import pytest
import torch

os.environ.setdefault("WANDB_MODE", "disabled")
pytest.importorskip("avalanche", reason="avalanche-lib is the test extra (scripts/setup.sh installs it)")

from learners.avalanche_benchmark import avalanche_benchmark  # noqa: E402
from learners.torch_data import EddDataset  # noqa: E402
from tests.conftest import RENDERED_DOMAINS  # noqa: E402

SIZE = (18, 32)
ORDER = list(RENDERED_DOMAINS[::-1])  # not the dataset's order: experiences follow the order given


def _model():
    torch.manual_seed(0)
    return torch.nn.Sequential(torch.nn.AdaptiveAvgPool2d(1), torch.nn.Flatten(), torch.nn.Linear(3, 9))


def _views_model():
    torch.manual_seed(0)
    return torch.nn.Sequential(torch.nn.Flatten(2), torch.nn.Unflatten(1, (1, -1)), torch.nn.AdaptiveAvgPool2d((2, 1)),
                               torch.nn.Flatten(), torch.nn.Linear(2, 9))


def _evaluator():
    from avalanche.evaluation.metrics import loss_metrics, timing_metrics
    from avalanche.training.plugins import EvaluationPlugin

    return EvaluationPlugin(loss_metrics(epoch=True, experience=True, stream=True),
                            timing_metrics(epoch=True), loggers=[])


def test_streams_follow_the_order_and_the_folds(rendered_sequence):
    bench = avalanche_benchmark(rendered_sequence, ORDER, fold=1, folds=2, views="bbox", size=SIZE)
    train = EddDataset(rendered_sequence, domains=ORDER, fold=1, folds=2, split="train", size=SIZE)
    test = EddDataset(rendered_sequence, domains=ORDER, fold=1, folds=2, split="test", size=SIZE)
    assert len(bench.train_stream) == len(bench.test_stream) == 2
    for exp, domain in zip(bench.train_stream, ORDER):
        assert len(exp.dataset) == int((train.frame["domain"] == domain).sum()) > 0
    assert [len(e.dataset) for e in bench.test_stream] == [int((test.frame["domain"] == d).sum()) for d in ORDER]
    x, y, t = bench.train_stream[0].dataset[0]
    assert x.shape == (2, 3, *SIZE) and x.dtype == torch.float32 and 0 <= float(x.min()) <= float(x.max()) <= 1
    assert y.shape == (9,) and 0 <= float(y.min()) <= float(y.max()) <= 1 and t == 0


@pytest.mark.parametrize("name", ["naive", "replay"])
def test_avalanche_strategies_train_with_a_regression_loss(rendered_sequence, name):
    from avalanche.training import Naive, Replay

    bench = avalanche_benchmark(rendered_sequence, ORDER, fold=0, folds=2, views="full", size=SIZE)
    model = _model()
    kwargs = dict(criterion=torch.nn.MSELoss(), train_mb_size=2, train_epochs=1, eval_mb_size=4, device="cpu",
                  evaluator=_evaluator())
    optimizer = torch.optim.SGD(model.parameters(), lr=0.5)
    strategy = (Naive(model=model, optimizer=optimizer, **kwargs) if name == "naive" else
                Replay(model=model, optimizer=optimizer, mem_size=4, **kwargs))
    key = "Loss_Stream/eval_phase/test_stream"
    before = strategy.eval(bench.test_stream)[key]
    for exp in bench.train_stream:
        strategy.train(exp, num_workers=0)
    after = strategy.eval(bench.test_stream)
    assert np.isfinite(before) and after[key] < before  # one epoch per domain brings the loss down
    assert all(np.isfinite(v) for k, v in after.items() if k.startswith("Loss_Exp/eval_phase/test_stream"))
    assert any(k.startswith("Time_Epoch/train_phase") for k in strategy.evaluator.get_all_metrics())
    if name == "replay":
        buffer = strategy.plugins[0].storage_policy.buffer
        assert len(buffer) == 4 and buffer[0][1].shape == (9,)


def test_a_two_view_benchmark_trains_too(rendered_sequence):
    from avalanche.training import Naive

    bench = avalanche_benchmark(rendered_sequence, ORDER, fold=0, folds=2, views="bbox", size=SIZE)
    model = _views_model()
    strategy = Naive(model=model, optimizer=torch.optim.SGD(model.parameters(), lr=0.1),
                     criterion=torch.nn.MSELoss(), train_mb_size=2, train_epochs=1, device="cpu",
                     evaluator=_evaluator())
    strategy.train(bench.train_stream[0], num_workers=0)
    assert np.isfinite(strategy.eval(bench.test_stream[:1])["Loss_Stream/eval_phase/test_stream"])

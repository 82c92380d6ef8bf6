"""The two readings of EDD's training recipe (issue 27): the paper's text (the defaults) and the
behaviour of its released code, as options named for what they do.

- ER's ``refill``: ``kept`` downsamples what the buffer kept, ``full`` re-draws every past
  domain's quota from its whole training set after each domain;
- ER's ``mix``: ``epoch`` draws the replay mix afresh every epoch, ``domain`` once per domain;
- early stopping's ``min_delta`` (0.003 vs 0.001), and the best weights restored at the last
  epoch as well as when patience runs out (edd-sim already did this).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch

sys.path.insert(0, str(Path(__file__).parent))

from fixtures import tiny_net, tiny_run_config, write_fixture_dataset  # noqa: E402

from learners import train as T  # noqa: E402
from learners.fingerprint import resume_changes  # noqa: E402
from learners.methods.er import ER  # noqa: E402
from learners.replay import ReplayBuffer, domain_mix, quotas  # noqa: E402
from learners.train import TrainSettings, train_step  # noqa: E402

SIZES = {"A": 100, "B": 100, "C": 100, "D": 100, "E": 100}  # training images per domain


def _fill(refill: str, seed: int = 0):
    """The buffer's samples of every domain after each domain: a list of {domain: set}."""
    rng = np.random.default_rng(seed)
    buf, start, after = ReplayBuffer(60, refill), 0, []
    for domain, n in SIZES.items():
        buf.add_domain(domain, np.arange(start, start + n), rng)
        start += n
        after.append({d: set(v.tolist()) for d, v in buf.stored.items()})
    return buf, after


@pytest.mark.parametrize("refill", ["kept", "full"])
def test_both_refills_keep_the_quotas(refill):
    buf, after = _fill(refill)
    for t, stored in enumerate(after):
        q = quotas(list(SIZES)[: t + 1], 60)
        assert {d: len(v) for d, v in stored.items()} == q
    first = set(range(100))  # domain A's training set
    assert all(s["A"] <= first for s in after)
    assert len(buf) == 60


def test_kept_refill_only_drops_samples_and_full_refill_draws_new_ones():
    _, kept = _fill("kept")
    _, full = _fill("full")
    for t in range(1, len(SIZES)):
        assert kept[t]["A"] <= kept[t - 1]["A"], f"kept: domain A after domain {t + 1} is a subset of before"
        # 30, 20, 15, 12 of 100 drawn afresh: all inside the previous draw with probability < 1e-9
        assert not full[t]["A"] <= full[t - 1]["A"], f"full: domain A after domain {t + 1} re-drawn"
    seen_kept = set().union(*(s["A"] for s in kept))
    seen_full = set().union(*(s["A"] for s in full))
    assert len(seen_kept) == 60 < len(seen_full)  # the text's buffer never holds more than the first quota


def test_full_refill_state_round_trip_continues_the_same():
    rng = np.random.default_rng(3)
    buf = ReplayBuffer(60, "full")
    buf.add_domain("A", np.arange(100), rng)
    buf.add_domain("B", np.arange(100, 200), rng)
    again = ReplayBuffer.from_state(json.loads(json.dumps(buf.state_dict())))
    assert again.refill == "full"
    r1, r2 = np.random.default_rng(9), np.random.default_rng(9)
    buf.add_domain("C", np.arange(200, 300), r1)
    again.add_domain("C", np.arange(200, 300), r2)
    assert all(np.array_equal(buf.stored[d], again.stored[d]) for d in buf.domains)
    assert "pools" not in ReplayBuffer(60).state_dict()  # the default's checkpoint is as before
    with pytest.raises(ValueError, match="refill"):
        ReplayBuffer(60, "sometimes")


def _three_domain_buffer(rng):
    buf = ReplayBuffer(60)
    buf.add_domain("A", np.arange(0, 100), rng)
    buf.add_domain("B", np.arange(100, 200), rng)
    buf.add_domain("C", np.arange(200, 203), rng)  # fewer than its quota (20)
    return buf


def _per_domain(replay):
    return [int(np.sum(replay < 100)), int(np.sum((replay >= 100) & (replay < 200))),
            int(np.sum((replay >= 200) & (replay < 1000)))]


def test_domain_mix_counts():
    rng = np.random.default_rng(1)
    buf = _three_domain_buffer(rng)  # 20 + 20 + 3 = 43 samples
    stored = set(np.concatenate(list(buf.stored.values())).tolist())
    current = np.arange(1000, 1077)  # n = 77 > 43: n current samples once each, n replay
    mix = domain_mix(current, buf, rng)
    assert len(mix) == 2 * 77 and sorted(mix[mix >= 1000].tolist()) == current.tolist()
    assert _per_domain(mix[mix < 1000]) == [26, 26, 25]
    assert set(mix[mix < 1000].tolist()) <= stored
    # with replacement: domain C stores 3 samples and gives 25
    small = np.arange(1000, 1010)  # n = 10 < 43: 43 current drawn with replacement from the 10, 43 replay
    mix = domain_mix(small, buf, rng)
    assert len(mix) == 2 * 43
    assert np.sum(mix >= 1000) == 43 and set(mix[mix >= 1000].tolist()) <= set(small.tolist())
    assert _per_domain(mix[mix < 1000]) == [15, 14, 14]
    assert np.array_equal(domain_mix(current, ReplayBuffer(60), rng), current)  # nothing to replay yet


def test_domain_mix_is_the_same_set_every_epoch_of_a_domain():
    rng = np.random.default_rng(2)
    current = np.arange(1000, 1077)
    once, every = ER.hooks(60, {"mix": "domain"}), ER.hooks(60)
    once.replay = every.replay = _three_domain_buffer(rng)
    once.new_domain()
    epochs = [once.epoch_indices(current, rng) for _ in range(4)]
    assert all(np.array_equal(np.sort(e), np.sort(epochs[0])) for e in epochs)  # the same multiset ...
    assert not np.array_equal(epochs[0], epochs[1])  # ... reshuffled
    once.new_domain()  # the next domain draws its own
    assert not np.array_equal(np.sort(once.epoch_indices(current, rng)), np.sort(epochs[0]))
    drawn = [np.sort(every.epoch_indices(current, rng)) for _ in range(2)]
    assert not np.array_equal(drawn[0], drawn[1])  # the text's mix: drawn afresh each epoch
    assert once.epoch_size(77) == every.epoch_size(77) == 154 and once.epoch_size(10) == 86


def _data(n=300):
    g = torch.Generator().manual_seed(0)
    return torch.randint(0, 255, (n, 1, 3, 4, 4), dtype=torch.uint8, generator=g), torch.rand(n, 9, generator=g)


def test_train_step_reuses_the_domain_mix(monkeypatch):
    views, targets = _data()
    hooks = ER.hooks(60, {"mix": "domain"})
    rng = np.random.default_rng(0)
    hooks.replay.add_domain("A", np.arange(0, 100), rng)
    hooks.replay.add_domain("B", np.arange(100, 200), rng)
    seen = []
    original = hooks.epoch_indices
    monkeypatch.setattr(hooks, "epoch_indices", lambda idx, r: seen.append(original(idx, r)) or seen[-1])
    settings = TrainSettings(batch_size=16, epochs=4, patience=10, min_delta=0.0, amp=False)
    hooks.new_domain()
    hist = train_step(tiny_net(), views, targets=targets, train_idx=np.arange(200, 230), val_idx=np.arange(230, 240),
                      settings=settings, seed=0, device="cpu",
                      hooks=hooks)
    assert [h["samples"] for h in hist] == [120] * 4  # 60 current (30 drawn again to match the buffer's 60) + 60
    assert all(np.array_equal(np.sort(s), np.sort(seen[0])) for s in seen)


def _scripted(monkeypatch, losses):
    it = iter(losses)
    monkeypatch.setattr(T, "val_loss", lambda *a, **k: next(it))


@pytest.mark.parametrize("min_delta, best_epoch", [(0.003, 1), (0.001, 3)])
def test_best_weights_restored_at_the_last_epoch(monkeypatch, min_delta, best_epoch):
    """The loop ends at its last epoch (patience not run out): the best epoch's weights come back.
    Epoch 3 improves on epoch 1 by 0.002: an improvement under min delta 0.001, not under 0.003."""
    views, targets = _data(40)
    model, snapshots = tiny_net(), []
    _scripted(monkeypatch, [0.030, 0.0295, 0.028, 0.029, 0.0285])
    settings = TrainSettings(lr=0.5, batch_size=8, epochs=5, patience=15, min_delta=min_delta, amp=False)
    hist = train_step(model, views, targets=targets, train_idx=np.arange(30), val_idx=np.arange(30, 40),
                      settings=settings, seed=0, device="cpu",
                      on_epoch=lambda row: snapshots.append({k: v.clone() for k, v in model.state_dict().items()}))
    assert len(hist) == 5 and [h["improved"] for h in hist].count(True) == (1 if min_delta == 0.003 else 2)
    final = model.state_dict()
    assert all(torch.allclose(final[k], snapshots[best_epoch - 1][k]) for k in final)
    assert not all(torch.allclose(final[k], snapshots[-1][k]) for k in final)


def test_resume_with_other_replay_options_is_refused(tmp_path):
    df = pd.DataFrame({"image_id": []})
    text = tiny_run_config(tmp_path, regime="cl")
    recorded = {"config": tiny_run_config(tmp_path, regime="cl", method_options={"refill": "full"}).to_dict()}
    found = resume_changes(tmp_path, recorded, cfg=text, fingerprint={}, df=df)
    assert len(found) == 1 and "method_options" in found[0] and "full" in found[0]
    recorded = {"config": tiny_run_config(tmp_path, regime="cl", min_delta=0.001).to_dict()}
    assert any("min_delta" in f for f in resume_changes(tmp_path, recorded, cfg=text, fingerprint={}, df=df))
    # an option given at its default is the same run; a run recorded before the options resumes
    explicit = tiny_run_config(tmp_path, regime="cl", method_options={"refill": "kept", "mix": "epoch"})
    assert resume_changes(tmp_path, {"config": text.to_dict()}, cfg=explicit, fingerprint={}, df=df) == []


def test_run_records_its_recipe_and_refuses_another(tmp_path):
    import yaml
    from typer.testing import CliRunner

    from edd_sim.cli import app

    data = write_fixture_dataset(tmp_path / "data", ("Home", "BigOffice-2"), 6, size=(36, 64), seed=4)
    args = ["train", str(data), "--domains", "Home,BigOffice-2", "--folds", "2", "--epochs", "2", "--weights",
            "none", "--size", "32x18", "--workers", "1", "--threads", "1", "--quiet", "--out", str(tmp_path / "r"),
            "--min-delta", "0.001"]
    runner = CliRunner()
    res = runner.invoke(app, [*args, "--opt", "refill=full", "--opt", "mix=domain"])
    assert res.exit_code == 0, res.output
    recipe = yaml.safe_load((tmp_path / "r" / "config.yaml").read_text())["resolved"]["recipe"]
    assert recipe["early_stopping"]["min_delta"] == pytest.approx(0.001)
    assert recipe["replay"]["refill"].startswith("full") and recipe["replay"]["mix"].startswith("domain")
    res = runner.invoke(app, [*args, "--opt", "refill=full"])
    assert res.exit_code == 2 and "different config" in res.output and "mix" in res.output
    res = runner.invoke(app, [*args, "--opt", "refill=full", "--opt", "mix=domain"])  # the same: resumes (done)
    assert res.exit_code == 0, res.output

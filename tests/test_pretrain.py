"""Sim pretraining (edd-sim pretrain), the weights it writes and the checks train makes of them."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import sys
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("torchvision")

sys.path.insert(0, str(Path(__file__).parent))
from fixtures import write_fixture_dataset  # noqa: E402
from learners import weights as W  # noqa: E402
from learners.pretrain import IGNORE, PretrainConfig, PretrainError, class_weights, dense_loss, dense_net  # noqa: E402


@pytest.fixture(scope="module")
def pretrained(tmp_path_factory):
    """A tiny real pretraining run: 2 domains x 3 rendered scenes, 1 epoch at 64x36."""
    from learners.pretrain import pretrain

    out = tmp_path_factory.mktemp("pretrain")
    cfg = PretrainConfig(domains=("Kitchen", "Lobby"), per_domain=3, seed=7, size=(36, 64), epochs=1,
                         batch_size=4, workers=1, threads=1)
    weights = pretrain(cfg, out, progress=False, log=lambda *_: None)
    return cfg, out, weights


def test_pretrain_writes_torchvision_features_weights_and_a_card(pretrained):
    from torchvision.models import mobilenet_v2

    cfg, out, weights = pretrained
    state = torch.load(weights, map_location="cpu", weights_only=True)
    mobilenet_v2(weights=None).features.load_state_dict(state, strict=True)  # torchvision-compatible
    card = json.loads((out / "encoder.json").read_text())
    assert card["sha256"] == hashlib.sha256(weights.read_bytes()).hexdigest()
    assert card["corpus"]["domains"] == ["Kitchen", "Lobby"] and card["corpus"]["n_scenes"] == 6
    assert card["corpus"]["seed"] == 7 and card["paper_domains_in_corpus"] == []
    assert "adult" in card["targets"]["semantic_classes"] and card["steps"] == 5  # 18 views / batch 4
    assert len(card["history"]) == 1 and np.isfinite(card["history"][0]["loss"])
    assert card["wall_time_s"]["train"] > 0


def test_pretrain_resumes_and_refuses_other_settings(pretrained):
    from learners.pretrain import pretrain

    cfg, out, weights = pretrained
    before = weights.read_bytes()
    logs = []
    pretrain(cfg, out, progress=False, log=logs.append)  # everything is there: nothing is rendered or trained again
    assert not any("pretrain epoch" in line for line in logs) and weights.read_bytes() == before
    import dataclasses

    with pytest.raises(PretrainError, match="other settings .*seed"):
        pretrain(dataclasses.replace(cfg, seed=8), out, progress=False)


def test_dense_targets_ignore_hidden_pixels(pretrained):
    from learners.pretrain import load_corpus

    cfg, out, _ = pretrained
    corpus = load_corpus(sorted((out / "corpus").glob("*.npz")), cfg)
    assert len(corpus.views) == 3 * 6
    full, social, env = corpus.semantic[0], corpus.semantic[1], corpus.semantic[2]
    assert (full != IGNORE).all()  # the full image: every pixel has a class
    agent = social != IGNORE  # the social view: only the agents' silhouettes carry targets
    assert 0 < agent.mean() < 0.5 and (env[agent] == IGNORE).all()


def test_dense_net_shapes_and_loss():
    torch.manual_seed(0)
    net = dense_net(5)
    logits, depth, layout = net(torch.randint(0, 255, (2, 3, 36, 64), dtype=torch.uint8))
    assert logits.shape == (2, 5, 36, 64) and depth.shape == (2, 36, 64) and layout is None
    assert dense_net(5, 7)(torch.zeros(2, 3, 36, 64, dtype=torch.uint8))[2].shape == (2, 7)
    semantic = torch.full((2, 36, 64), IGNORE, dtype=torch.uint8)
    semantic[:, :10] = 1
    loss, ce, l1 = dense_loss(logits, depth, semantic=semantic, depth=torch.ones(2, 36, 64), weights=torch.ones(5),
                              depth_weight=1.0)
    assert torch.isfinite(loss) and l1.item() == pytest.approx(depth[:, :10].abs().mean().item(), rel=1e-5)
    w = class_weights(np.array([[0, 0, 0, 1, IGNORE]], np.uint8), 3)
    assert w[2] == 0 and w[1] > w[0]


def test_bad_pretrain_settings():
    from learners.pretrain import check_config

    for kw, message in [({"domains": ("Atlantis",)}, "unknown domain"), ({"epochs": 0}, "--epochs"),
                        ({"lr": float("nan")}, "--lr"), ({"size": (8, 8)}, "--size")]:
        with pytest.raises(PretrainError, match=message):
            check_config(PretrainConfig(**kw))


# ---------------------------------------------------------------- weights checks
def test_weights_of_another_architecture_or_corrupt_are_refused(tmp_path):
    from torchvision.models import resnet18

    torch.save(resnet18(weights=None).state_dict(), tmp_path / "resnet.pt")
    with pytest.raises(W.WeightsError, match="not MobileNetV2 features weights"):
        W.features_state(tmp_path / "resnet.pt")
    (tmp_path / "junk.pt").write_bytes(b"\x00garbage" * 100)
    with pytest.raises(W.WeightsError, match="not a readable torch weights file"):
        W.features_state(tmp_path / "junk.pt")
    with pytest.raises(W.WeightsError, match="no such file"):
        W.resolve(str(tmp_path / "nope.pt"))


def test_card_overlap_and_mismatch_are_refused(pretrained, tmp_path):
    cfg, out, weights = pretrained
    card = W.read_card(weights)
    W.check_card(card, weights, domains=["Home", "BigOffice-2"], scene_seeds=[1, 2, 3])  # disjoint: fine
    with pytest.raises(W.WeightsError, match="pretrained on Kitchen"):
        W.check_card(card, weights, domains=["Home", "Kitchen"], scene_seeds=[])
    from edd_sim.scene.sampling import scene_seed

    with pytest.raises(W.WeightsError, match="scene seed"):
        W.check_card(card, weights, domains=["Home"], scene_seeds=[scene_seed(7, "Lobby", 2)])
    other = tmp_path / "encoder.pt"  # a card that describes another file
    other.write_bytes(weights.read_bytes() + b"x")
    (tmp_path / "encoder.json").write_text(json.dumps(card))
    with pytest.raises(W.WeightsError, match="describes another file"):
        W.read_card(other)


def test_scene_seeds_are_read_from_the_sidecars_and_follow_an_edit(tmp_path):
    import os

    import pandas as pd

    paths = []
    for i, seed in enumerate([5, None, 9]):
        p = tmp_path / f"s{i}.json"
        p.write_text(json.dumps({"config": {}, **({} if seed is None else {"seed": seed})}))
        paths.append(str(p))
    table = pd.DataFrame({"scene_path": paths + [None]})
    assert W.dataset_scene_seeds(table) == [5, 9]
    assert W.dataset_scene_seeds(table) == [5, 9]  # the second read is the remembered one
    Path(paths[0]).write_text(json.dumps({"seed": 123456}))  # another size: parsed again
    st = os.stat(paths[2])
    Path(paths[2]).write_text(json.dumps({"seed": 8}))  # the same size: the new mtime tells
    os.utime(paths[2], ns=(st.st_atime_ns, st.st_mtime_ns + 1))
    assert W.dataset_scene_seeds(table) == [123456, 8]
    assert W.dataset_scene_seeds(pd.DataFrame({"image_id": ["a"]})) == []


def test_train_refuses_bad_weights_before_any_work(pretrained, tmp_path):
    """One line, exit 2, no run folder, for a corrupt file and for a card that overlaps the data."""
    from typer.testing import CliRunner

    from edd_sim.cli import app

    _, _, weights = pretrained
    data = write_fixture_dataset(tmp_path / "data", ("Home", "Kitchen"), 4, size=(36, 64))
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not torch")
    args = ["train", str(data), "--domains", "Home,Kitchen", "--folds", "2", "--epochs", "1", "--size", "64x36",
            "--quiet"]
    for w, message in [(junk, "not a readable torch weights file"), (weights, "pretrained on Kitchen")]:
        out = tmp_path / f"run-{w.stem}"
        res = CliRunner().invoke(app, [*args, "--weights", str(w), "--out", str(out)])
        assert res.exit_code == 2 and message in res.output, res.output
        assert "Traceback" not in res.output and len(res.output.strip().splitlines()) == 1
        assert not out.exists() or not any(p for p in out.iterdir() if p.name != ".lock")


def test_sim_weights_load_into_both_branches_and_are_recorded(pretrained):
    from learners.networks import build_model

    _, _, weights = pretrained
    model, info = build_model("dual", str(weights))
    state = torch.load(weights, map_location="cpu", weights_only=True)
    for encoder in model.encoders():
        assert torch.equal(encoder.features[0][0].weight, state["0.0.weight"])
    assert info["loaded"] and info["init"] == "sim" and info["card"]["domains"] == ["Kitchen", "Lobby"]


def test_shipped_weights_are_listed():
    names = [name for name, _, _ in W.available()]
    assert names[0] == "imagenet" and "sim" in names


@pytest.mark.parametrize("path", sorted((Path(__file__).resolve().parents[1] / "assets" / "weights").glob("*.pt")),
                         ids=lambda p: p.name)
def test_every_shipped_encoder_has_the_card_that_describes_it(path):
    """Each file under assets/weights is what its card says: its sha256, the size in its name, a corpus outside
    the paper's domains, and the card's own settings (so `edd-sim train --weights FILE` accepts it)."""
    card = json.loads(W.card_path(path).read_text())
    assert card["sha256"] == hashlib.sha256(path.read_bytes()).hexdigest()
    h, w = card["corpus"]["size"]
    assert path.stem.endswith(f"-{h}x{w}") and card["settings"]["size"] == [h, w]
    assert card["paper_domains_in_corpus"] == []
    W.features_state(path)  # a strict load into mobilenet_v2().features


# ---------------------------------------------------------------- frozen blocks
@pytest.mark.parametrize("k", [14, 19])
def test_frozen_blocks_train_only_the_tail_and_predict_as_the_whole_model(tmp_path, pretrained, k):
    import pandas as pd

    from learners import metrics as M
    from learners.evaluation import evaluate_run, load_fold_model
    from learners.protocol import RunConfig
    from learners.runner import run_experiment

    _, _, weights = pretrained
    data = write_fixture_dataset(tmp_path / "data", ("Home", "BigOffice-2"), 6, size=(36, 64), seed=4)
    cfg = RunConfig(data=str(data), domains=("Home", "BigOffice-2"), order=None, folds=2, epochs=2,
                    weights=str(weights), size=(36, 64), workers=1, threads=1, freeze_blocks=k)
    run = run_experiment(cfg, tmp_path / "run", progress=False, log=lambda *_: None)
    model, _ = load_fold_model(run, 0, cfg=cfg)
    state = torch.load(weights, map_location="cpu", weights_only=True)
    for encoder in model.encoders():  # the frozen blocks kept their pretrained weights and BatchNorm statistics
        frozen = {n: t for n, t in encoder.features.state_dict().items() if int(n.split(".")[0]) < k}
        assert frozen and all(torch.equal(t, state[n]) for n, t in frozen.items())
    assert not torch.equal(model.head[0].weight, build_fresh_head(cfg, k))  # and the head trained
    evaluate_run(run, data=str(data), log=lambda *_: None)  # the whole network on the views, as stress and probe use it
    preds = pd.read_csv(run / "predictions.csv")
    again = pd.read_csv(run / "eval" / "data" / "predictions.csv").sort_values(["fold", "image_id"])
    final = preds[preds["step"] == 1].sort_values(["fold", "image_id"])
    np.testing.assert_allclose(again[M.PRED].to_numpy(), final[M.PRED].to_numpy(), atol=1e-6)

    # a second run on the same views reuses the folds' trunk outputs from the shared cache: same predictions
    trunks = sorted((run / "cache").glob(f"trunk-k{k}-*.npy"))
    assert len(trunks) == 3  # one file per view: bbox's social view is the same in both folds
    stamps = [t.stat().st_mtime_ns for t in trunks]
    if k == 19:  # pooled at once: N x 1280 x 1 x 1 per view
        assert np.load(trunks[0], mmap_mode="r").shape[1:] == (1280, 1, 1)
    shared = run_experiment(dataclasses.replace(cfg, cache=str(run / "cache")), tmp_path / "shared",
                            progress=False, log=lambda *_: None)
    assert [t.stat().st_mtime_ns for t in trunks] == stamps
    assert sorted((run / "cache").glob(f"trunk-k{k}-*.npy")) == trunks
    assert (shared / "predictions.csv").read_bytes() == (run / "predictions.csv").read_bytes()


def build_fresh_head(cfg, k):
    """The head's first weights as the run initialised them (seeded per fold), before training."""
    from learners.networks import build_model
    from learners.protocol import seed_of

    with torch.random.fork_rng():
        torch.manual_seed(seed_of(cfg.seed, "init", 0))
        model, _ = build_model(cfg.arch, cfg.weights)
    return model.head[0].weight


def test_freeze_blocks_range_is_checked(tmp_path):
    from learners.protocol import ProtocolError, RunConfig, check_settings

    with pytest.raises(ProtocolError, match="--freeze-blocks must be at most 19"):
        check_settings(RunConfig(data=str(tmp_path), freeze_blocks=20))


def test_layout_targets_say_where_agents_are_relative_to_the_robot():
    from learners.layout import NAMES, layout_targets
    from learners.pretrain import layout_loss

    classes = ("floor", "wall", "adult", "child", "dog", "cat", "robot")
    semantic = np.zeros((40, 80), np.uint8)
    depth = np.full((40, 80), 5.0, np.float32)
    semantic[20:40, 10:20] = classes.index("robot")  # 20 px high, centre (14.5, 29.5)
    depth[20:40, 10:20] = 3.0
    semantic[20:40, 50:60] = classes.index("adult")  # one person 40 px (two robot heights) to the right
    t = dict(zip(NAMES, layout_targets(semantic, depth, classes)))
    assert t["people_present"] == 1 and t["animals_present"] == 0 and t["people_blobs"] == 1
    assert t["people_dx"] == pytest.approx(2.0) and t["people_dy"] == pytest.approx(0.0)
    assert t["people_depth_diff"] == pytest.approx(2.0) and t["people_nearest"] == pytest.approx(35.5 / 20, abs=0.05)
    assert t["people_within_1"] == 0 and t["people_within_4"] == 1
    assert t["area_adult"] == pytest.approx(np.sqrt(200 / 3200)) and t["area_child"] == 0
    semantic[20:40, 65:70] = classes.index("child")  # a second, separate person
    assert dict(zip(NAMES, layout_targets(semantic, depth, classes)))["people_blobs"] == 2
    no_robot = dict(zip(NAMES, layout_targets(np.zeros((40, 80), np.uint8), depth, classes)))
    assert all(v == 0 for v in no_robot.values())
    target = torch.ones(3, len(NAMES))
    seen = torch.tensor([True, True, False])  # the environmental view hides the agents: no layout target
    predicted = torch.zeros(3, len(NAMES))
    predicted[2] = 100.0
    assert layout_loss(predicted, target, seen).item() == pytest.approx(1.0)


def test_views_without_a_pool_are_cached_once_for_all_folds(tmp_path, pretrained, monkeypatch):
    """Silhouette views draw no decoys from the fold's training images: one views file serves every fold, and
    each view's trunk outputs are kept once, by its pixels; a second run on the shared cache computes nothing
    again, a run that builds its views anew for each fold (the per-fold files bbox uses) predicts byte for byte
    the same, and a bbox run reuses the silhouette run's social view (the same pixels) in both folds."""
    import dataclasses

    from learners import runner
    from learners.protocol import RunConfig
    from learners.runner import run_experiment

    _, _, weights = pretrained
    data = write_fixture_dataset(tmp_path / "data", ("Home", "BigOffice-2"), 6, size=(36, 64), seed=4)
    cfg = RunConfig(data=str(data), domains=("Home", "BigOffice-2"), order=None, folds=2, epochs=1,
                    weights=str(weights), size=(36, 64), workers=1, threads=1, freeze_blocks=19,
                    strategy="silhouette", cache=str(tmp_path / "shared"))
    run = run_experiment(cfg, tmp_path / "run", progress=False, log=lambda *_: None)
    shared = tmp_path / "shared"
    cached = sorted(p.name for p in shared.glob("*.npy"))
    assert len(cached) == 3 and cached[2] == "views-silhouette.npy", cached
    assert all(name.startswith("trunk-k19-") for name in cached[:2])
    stamps = {p: p.stat().st_mtime_ns for p in shared.glob("*.npy")}
    again = run_experiment(cfg, tmp_path / "second", progress=False, log=lambda *_: None)
    assert {p: p.stat().st_mtime_ns for p in stamps} == stamps
    assert (again / "predictions.csv").read_bytes() == (run / "predictions.csv").read_bytes()

    def per_fold(cfg, k, cache):  # every fold its own views file, as for views drawn from the fold's pool
        return cache / f"views-{cfg.strategy}-fold{k}.npy"

    with monkeypatch.context() as patch:
        patch.setattr(runner, "views_file", per_fold)
        fresh = run_experiment(dataclasses.replace(cfg, cache=str(tmp_path / "per-fold")), tmp_path / "again",
                               progress=False, log=lambda *_: None)
    built = sorted(p.name for p in (tmp_path / "per-fold").glob("*.npy"))
    assert built == sorted(cached[:2] + ["views-silhouette-fold0.npy", "views-silhouette-fold1.npy"]), built
    assert (fresh / "predictions.csv").read_bytes() == (run / "predictions.csv").read_bytes()

    bbox = run_experiment(dataclasses.replace(cfg, strategy="bbox"), tmp_path / "bbox", progress=False,
                          log=lambda *_: None)
    new = sorted(p.name for p in shared.glob("trunk-*.npy") if p not in stamps)
    assert len(new) == 2, new  # the environmental view of each fold; the social view was there
    assert {p: p.stat().st_mtime_ns for p in stamps} == stamps
    assert (bbox / "predictions.csv").exists()

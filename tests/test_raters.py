"""The simulated raters' response model: MannersDB's answer figures on sampled Home scenes, the exact
expected label, the manifest's rater version and ``edd-sim info``'s rater section. No rendering:
labels come from the SceneConfig."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from edd_sim.labels import rater_stats as RS
from edd_sim.cli import app
from edd_sim.constants import ACTIONS
from edd_sim.data.generate import GenerateError, _annotation_csv, generate
from edd_sim.data.scene_jobs import annotate
from edd_sim.io import encode_png, write_json
from edd_sim.labels.norm_model import expected_scores
from edd_sim.labels.raters import (LEGACY_VERSION, RaterModel, default_model, expected_label, label, rate, raters_file,
                            version)
from edd_sim.labels.raters_fit import cut_points, fit
from edd_sim.scene.sampling import sample_scene, scene_seed
from edd_sim.scene.spec import get_spec

N_HOME = 200  # sampled Home scenes (dataset seed 0, the demo's): ~10 s on one core


@pytest.fixture(scope="module")
def home():
    return RS.sample_scores(N_HOME, 0)


def test_shipped_model_is_ordinal_and_versioned():
    model = default_model()
    assert model.version.startswith("ordinal-probit-") and model.version != LEGACY_VERSION
    assert model.thresholds.shape == (9, 4) and np.all(np.diff(model.thresholds, axis=1) > 0)
    assert 0 < model.leniency_sd < model.sigma.min()
    probs = model.answer_probs(np.full(9, 3.0))
    assert probs.shape == (9, 5) and np.allclose(probs.sum(-1), 1) and (probs >= 0).all()


def test_expected_label_is_the_exact_expectation():
    """Closed form = probability-weighted mean answer = Monte-Carlo mean of many raters."""
    model = default_model()
    scores = np.array([[1.0, 1.7, 2.4, 3.0, 3.3, 3.9, 4.4, 5.0, 2.9], [3.1] * 9])
    exact = model.expected(scores)
    assert np.allclose(exact, (model.answer_probs(scores) * np.arange(1, 6)).sum(-1), atol=1e-12)
    n = 40_000
    for s, e in zip(scores, exact):
        ratings = model.rate(s, np.random.default_rng(7), n)
        mean, se = ratings.mean(0), ratings.std(0) / np.sqrt(n)
        assert np.all(np.abs(mean - e) < 4.5 * se + 1e-3), (mean, e)
        assert np.allclose(RS.answer_shares(ratings), model.answer_probs(s), atol=0.012)
    grid = np.linspace(0.5, 5.5, 51)[:, None].repeat(9, 1)
    assert np.all(np.diff(model.expected(grid), axis=0) > 0)  # a higher norm score, a higher expected label
    assert np.all((model.expected(grid) > 1) & (model.expected(grid) < 5))


def test_raters_are_deterministic_and_configurable():
    scores = np.linspace(1.5, 4.5, 9)
    a = rate(scores, np.random.default_rng(3), n_raters=5)
    assert a.shape == (5, 9) and np.array_equal(a, rate(scores, np.random.default_rng(3), n_raters=5))
    assert set(np.unique(a)) <= {1, 2, 3, 4, 5} and a.dtype.kind == "i"
    assert np.allclose(label(a), a.mean(0))
    with pytest.raises(ValueError, match="at least 1"):
        rate(scores, np.random.default_rng(0), n_raters=0)


def test_sampled_home_meets_mannersdb_answer_shares_and_disagreement(home):
    scores, seeds = home
    rep = RS.report(scores, seeds)
    people = RS.human()
    assert rep.tv_pooled(exact=True) <= 0.03 and rep.tv_by_action(exact=True).max() <= 0.06
    assert rep.tv_pooled() <= 0.03  # the 3 raters generate would draw for these scenes
    assert abs(rep.sd_mean_3 - people.sd_mean_3) <= 0.05 and abs(people.sd_mean_3 - 1.04) < 0.01
    assert abs(rep.sd_median_15 - people.sd_median_all) <= 0.05 and abs(people.sd_median_all - 1.18) < 0.01
    sampled_sd3 = RS.within_sd(RS.simulate(scores, seeds, n_raters=3)).mean()
    assert abs(sampled_sd3 - rep.sd_mean_3) < 0.04  # the exact mean SD at 3 raters is what sampling gives
    assert "worst action TV" in RS.format_report(rep)


def test_fit_meets_the_shares_exactly_and_finds_the_shipped_spread(home):
    """Refitting on other scenes (the same procedure as ``python -m edd_sim.labels.raters_fit``) gives the shipped
    latent SD within a small margin, and its cut points give the target shares exactly."""
    scores, _ = home
    data = json.loads(raters_file().read_text())
    figures = data["mannersdb"]
    cumulative = np.cumsum([figures["shares"][a] for a in ACTIONS], axis=1)[:, :4]
    shipped = data["fit"]["latent_sd"]
    tau = cut_points(scores, cumulative, shipped)
    model = RaterModel("test", tau, 0.5, np.full(9, np.sqrt(shipped**2 - 0.25)))
    assert np.allclose(RS.expected_shares(scores, model), [figures["shares"][a] for a in ACTIONS], atol=1e-8)
    result = fit(scores, figures, seed=1)
    assert abs(result["sigma"] - shipped) < 0.1
    assert abs(result["sd_mean_3"] - figures["sd_mean_3_raters"]) < 0.02


def test_other_domains_use_the_same_model_with_their_modifiers():
    spec = get_spec("MeetingRoom")
    seed = scene_seed(0, "MeetingRoom", 0)
    config = sample_scene(spec, seed)
    labels = annotate(config, spec, seed=seed)
    scores = expected_scores(config, spec)
    assert np.allclose([labels["norm_scores"][a] for a in ACTIONS], scores, atol=1e-6)
    assert np.allclose([labels["expected"][a] for a in ACTIONS], expected_label(scores), atol=1e-6)
    assert labels["raters"] == version() and len(labels["ratings"]) == 3
    home = expected_label(expected_scores(config, get_spec("Home")))
    assert expected_label(scores)[0] <= home[0]  # a meeting-room's vacuuming norm, through the same raters
    assert len(annotate(config, spec, seed=seed, n_raters=7)["ratings"]) == 7


# ---------------------------------------------------------------- the manifest's rater model
def _manifest(root: Path, **extra) -> Path:
    path = root / "Rendered" / "manifest.json"
    write_json(path, {"generator": "edd-sim 0.1.0", "seed": 0, "size": [256, 144], "robot": "Pepper",
                      "n_raters": 3, "domains": {"Home": 1}, **extra})
    return path


def test_resuming_with_another_rater_model_is_refused(tmp_path: Path):
    legacy = _manifest(tmp_path / "legacy")  # made before rater versions: the rounded Gaussian raters
    with pytest.raises(GenerateError, match=re.escape(f"rater model {LEGACY_VERSION}, this edd-sim's from {version()}")):
        generate(["Home"], 1, seed=0, out=tmp_path / "legacy", progress=False)
    other = _manifest(tmp_path / "other", raters="ordinal-probit-0+00000000")
    result = CliRunner().invoke(app, ["generate", "--out", str(tmp_path / "other"), "--domains", "Home",
                                      "--per-domain", "1"])
    assert result.exit_code == 2 and "ordinal-probit-0+00000000" in result.output
    message = [line for line in result.output.splitlines() if line.strip()]
    assert len(message) == 1, result.output
    _manifest(tmp_path / "count", raters=version())
    with pytest.raises(GenerateError, match="n_raters=3, not 5"):
        generate(["Home"], 1, seed=0, out=tmp_path / "count", progress=False, n_raters=5)
    for path in (legacy, other):  # nothing was rendered or rewritten
        assert json.loads(path.read_text())["domains"] == {"Home": 1}
        assert not (path.parent / "Pepper").exists()


# ---------------------------------------------------------------- edd-sim info
def _write_labelled(root: Path, domain: str, n: int, seed: int, legacy: bool = False) -> None:
    """The files generate writes for ``n`` scenes, with a blank image instead of a render."""
    folder = root / "Rendered" / "Pepper"
    spec = get_spec(domain)
    names = []
    for i in range(n):
        s = scene_seed(seed, domain, i)
        sidecar = {"image_id": f"Pepper_{domain}_{i}", "seed": s, **annotate(sample_scene(spec, s), spec, seed=s)}
        if legacy:  # what the rounded Gaussian raters wrote: no norm_scores, no rater version
            sidecar.pop("norm_scores")
            sidecar.pop("raters")
        (folder / "Images").mkdir(parents=True, exist_ok=True)
        (folder / "Images" / f"{domain}_{i}.png").write_bytes(encode_png(np.zeros((36, 64, 3), np.uint8)))
        write_json(folder / "Scenes" / f"{domain}_{i}.json", sidecar)
        names.append(f"{domain}_{i}")
    (folder / "Annotations").mkdir(exist_ok=True)
    (folder / "Annotations" / f"{domain}.csv").write_bytes(_annotation_csv(folder, domain, names))


def test_info_shows_each_domains_answers_beside_mannersdb(tmp_path: Path):
    _write_labelled(tmp_path, "Home", 12, 0)
    _write_labelled(tmp_path, "MeetingRoom", 6, 0, legacy=True)  # old datasets stay readable
    result = CliRunner().invoke(app, ["info", str(tmp_path)])
    assert result.exit_code == 0, result.output
    text = result.output
    assert "Rater answers" in text and "per action" in text
    assert any(line.startswith("MannersDB") for line in text.splitlines())
    from edd_sim.data.dataset import load_dataset
    from edd_sim.data.info import summarise

    answers = summarise(load_dataset(tmp_path))["answers"]
    assert list(answers.index) == ["Home", "MeetingRoom", "MannersDB, 3 raters", "MannersDB, all raters"]
    people = answers.loc["MannersDB, 3 raters"]
    assert np.allclose(people[["1", "2", "3", "4", "5"]].astype(float), RS.human().pooled)
    assert np.isclose(float(people["SD mean"]), RS.human().sd_mean_3)
    assert np.isclose(float(answers.loc["Home", [str(k) for k in range(1, 6)]].astype(float).sum()), 1.0)
    assert 0 <= float(answers.loc["Home", "TV"]) < 0.2 and 0.5 < float(answers.loc["Home", "SD mean"]) < 1.5
    assert answers.loc["Home", "raters"] == "3"
    real = RS.real_domain_shares()["MeetingRoom"]
    meeting = answers.loc["MeetingRoom", [str(k) for k in range(1, 6)]].astype(float).to_numpy()
    assert np.isclose(float(answers.loc["MeetingRoom", "TV real"]), RS.tv(meeting, real))
    assert np.isclose(float(answers.loc["MeetingRoom", "mean"]), meeting @ np.arange(1, 6))


def test_rater_stats_out_writes_the_tables_and_values_the_page_renders(tmp_path: Path, capsys):
    from edd_sim import results

    assert RS.main(["--scenes", "20", "--seed", "0", "--out", str(tmp_path / "raters-home.json")]) == 0
    data = results.read("raters-home", tmp_path)
    assert data["name"] == "raters-home" and "assets/norms" in data["code"]["paths"]
    page = (Path(__file__).resolve().parent.parent / "docs" / "raters.md").read_text()
    tables = [m["ref"].rsplit(":", 1)[1] for m in results.BLOCK.finditer(page) if m["ref"].startswith("raters-home:")]
    values = [m["ref"].rsplit(":", 1)[1] for m in results.VALUE.finditer(page) if m["ref"].startswith("raters-home:")]
    assert {"actions", "targets", "cuts"} <= set(tables) and values
    assert set(tables) <= set(data["tables"]) and set(values) <= set(data["values"])
    assert len(data["tables"]["actions"]["rows"]) == len(ACTIONS) + 1
    cuts = np.array([[float(x) for x in row[1:]] for row in data["tables"]["cuts"]["rows"]])
    assert np.allclose(cuts, default_model().thresholds, atol=0.005)
    for figure, target, recorded, judged in data["tables"]["targets"]["rows"]:
        got = float(recorded.split()[0])
        if target.startswith("≤"):
            ok = got <= float(target.split()[1])
        else:
            centre, tol = (float(x) for x in target.split(" ± "))
            ok = abs(got - centre) <= tol + 1e-9
        assert judged == ("met" if ok else "not met"), figure
    assert RS.main(["--domain", "Nowhere", "--scenes", "20"]) == 2
    assert "unknown domain 'Nowhere'" in capsys.readouterr().err

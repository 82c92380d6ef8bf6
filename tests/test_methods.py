"""The method registry and the protocol's method hooks: ER/FT/joint byte-identical when re-run, every
method through the protocol (resume, predictions.csv), bad method input."""

import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

sys.path.insert(0, str(Path(__file__).parent))
from fixtures import tiny_run_config, write_fixture_dataset  # noqa: E402

from learners.protocol import ProtocolError, RunConfig, load_inputs  # noqa: E402
from learners.runner import run_experiment  # noqa: E402

# ER, FT and joint, the methods whose behaviour is the training loop's own (no method state). Their
# predictions are compared only with predictions made in the same test: a tiny run from random weights is
# chaotic (Adam's first steps are +-lr whatever the gradient's size), so the last bits that differ between
# CPUs and kernels (ATEN_CPU_CAPABILITY=default vs avx2) change its predictions by whole points on the
# 1-5 scale. A hash or a tolerance recorded on one machine would test the machine, not the code.
PLAIN = {
    "cl": {},
    "ft-single": dict(regime="ft", arch="single", strategy="nodec"),
    "joint": dict(regime="joint"),
    "cl-frozen": dict(freeze_blocks=14, buffer=5),
}


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    return write_fixture_dataset(tmp_path_factory.mktemp("methods"), ("Home", "BigOffice-2"), 6, size=(36, 64), seed=4)


def cfg(data, **kw):
    return tiny_run_config(data, **{"epochs": 2, **kw})


def _quiet(*_):
    pass


@pytest.mark.parametrize("name", list(PLAIN))
def test_er_ft_joint_are_byte_identical_when_run_again_or_resumed(tmp_path, data, name):
    """Same machine, same thread count: a second run (interrupted after its first step and resumed, where
    there are two) writes the same predictions.csv byte for byte."""
    c = cfg(data, **PLAIN[name])
    full = run_experiment(c, tmp_path / "full", progress=False, log=_quiet)
    if c.regime != "joint":
        assert run_experiment(c, tmp_path / "again", progress=False, log=_quiet, stop_after=1) is None
    again = run_experiment(c, tmp_path / "again", progress=False, log=_quiet)
    assert (again / "predictions.csv").read_bytes() == (full / "predictions.csv").read_bytes()


def test_regimes_name_their_methods_and_a_method_sets_the_regime(data):
    assert cfg(data).method == "er" and cfg(data, regime="ft").method == "ft"
    assert cfg(data, regime="joint").method == "joint"
    assert cfg(data, method="derpp").regime == "cl" and cfg(data, method="ewc").regime == "ft"
    assert RunConfig.from_dict(cfg(data, method="derpp", method_options={"alpha": 0.2}).to_dict()).method_options \
        == {"alpha": 0.2}


@pytest.mark.parametrize("kw, message", [
    ({"method": "mas"}, "unknown method 'mas'; allowed: er, ft, joint"),
    ({"method": "ft", "method_options": {"alpha": "0.1"}}, "--opt alpha: not an option of method 'ft' .it takes none"),
    ({"method": "er", "method_options": {"alpha": "0.1"}}, "--opt alpha: not an option of method 'er' .its options: "
                                                            "refill, mix"),
    ({"method": "er", "method_options": {"mix": "weekly"}}, "--opt mix .method er.: expected one of epoch, domain"),
    ({"method": "derpp", "method_options": {"gamma": "1"}}, "--opt gamma: not an option of method 'derpp' .its options"),
    ({"method": "derpp", "method_options": {"alpha": "x"}}, "--opt alpha .method derpp.: expected float"),
    ({"method": "derpp", "method_options": {"alpha": "-1"}}, "--opt alpha .method derpp.: must be a finite number"),
    ({"method": "derpp", "buffer": 0}, "--buffer must be an integer of at least 1"),
])
def test_bad_method_input_fails_before_training(data, kw, message):
    with pytest.raises(ProtocolError, match=message):
        load_inputs(cfg(data, **kw))


TRAINED = ["derpp", "ewc", "lwf", "duca", "darepp", "fedlgr"]


@pytest.mark.parametrize("method", TRAINED)
def test_every_method_runs_the_protocol_and_resumes_to_the_same_predictions(tmp_path, data, method):
    """Interrupted after the first step and resumed: the same predictions.csv as without the interruption
    (the method's state travels in the checkpoint); metrics recomputable from predictions.csv."""
    from learners import metrics as M

    fast = {"fedlgr": {"gen_epochs": "5"}}.get(method, {})  # a smaller generator fit: the test is about plumbing
    c = cfg(data, method=method, arch="single", strategy="nodec", epochs=2, buffer=6, method_options=fast)
    full = run_experiment(c, tmp_path / "full", progress=False, log=_quiet)
    assert run_experiment(c, tmp_path / "part", progress=False, log=_quiet, stop_after=1) is None
    part = run_experiment(c, tmp_path / "part", progress=False, log=_quiet)
    preds = pd.read_csv(full / "predictions.csv")
    pd.testing.assert_frame_equal(pd.read_csv(part / "predictions.csv"), preds)
    assert sorted(preds["step"].unique()) == [0, 1] and np.isfinite(preds.filter(like="pred:").to_numpy()).all()
    summary = M.summarise(preds, ["Home", "BigOffice-2"])
    import json
    assert json.loads((full / "metrics.json").read_text())["summary"] == json.loads(json.dumps(summary["summary"]))
    import yaml
    recorded = yaml.safe_load((full / "config.yaml").read_text())
    assert recorded["config"]["method"] == method and recorded["resolved"]["method"]["name"] == method
    # a resume with another method is refused
    with pytest.raises(ProtocolError, match="method"):
        run_experiment(cfg(data, method="ft", arch="single", strategy="nodec", epochs=2, buffer=6), tmp_path / "full",
                       progress=False, log=_quiet)


def test_comparison_layout_has_rmse_pcc_ccc_and_bwt_with_three_decimals():
    from learners import metrics as M

    rng = np.random.default_rng(3)
    rows = []
    for fold in (0, 1):
        for step, through in enumerate(["Home", "Hallway"]):
            for domain in ("Home", "Hallway"):
                true = rng.uniform(1, 5, (4, 9))
                rows.append(pd.DataFrame({"fold": fold, "step": step, "trained_through": through, "domain": domain,
                                          "image_id": [f"{domain}_{i}" for i in range(4)],
                                          **dict(zip(M.PRED, (true + rng.normal(0, 0.5, true.shape)).T)),
                                          **dict(zip(M.TRUE, true.T))}))
    summary = M.summarise(pd.concat(rows, ignore_index=True), ["Home", "Hallway"])["summary"]
    table = M.comparison_table({"a": summary})
    assert list(table.columns) == ["run", "overall rmse", "overall pcc", "overall ccc", "overall bwt"]
    rmse = summary["overall"]["rmse"]
    assert table["overall rmse"][0] == f"{rmse['mean']:.3f} ({rmse['sd']:.3f})"


def test_table_refuses_an_unknown_layout(tmp_path):
    from typer.testing import CliRunner

    from edd_sim.cli import app

    res = CliRunner().invoke(app, ["table", str(tmp_path), "--layout", "wide"])
    assert res.exit_code == 2 and "--layout 'wide': expected paper or comparison" in res.output


@pytest.mark.parametrize("args, message", [
    (["--regime", "ft", "--method", "derpp"], "--regime ft and --method derpp disagree"),
    (["--method", "derpp", "--opt", "alpha"], "--opt 'alpha': expected KEY=VALUE"),
    (["--method", "lwf", "--opt", "loss=l1"], "--opt loss (method lwf): expected one of mse, kd, got 'l1'"),
    (["--method", "nope"], "unknown method 'nope'"),
])
def test_train_cli_method_errors_are_one_line(tmp_path, data, args, message):
    from typer.testing import CliRunner

    from edd_sim.cli import app

    res = CliRunner().invoke(app, ["train", str(data), "--out", str(tmp_path / "run"), "--weights", "none",
                                   "--domains", "Home,BigOffice-2", "--folds", "2", "--quiet", *args])
    assert res.exit_code == 2 and message in res.output and "Traceback" not in res.output, res.output
    assert not (tmp_path / "run").exists()

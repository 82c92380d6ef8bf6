"""scripts/linear_probe.py end to end: a finished run on rendered scenes, probed with two encoders."""

import json
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "scripts"))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from fixtures import tiny_run_config  # noqa: E402
from conftest import RENDERED_DOMAINS  # noqa: E402


@pytest.fixture(scope="module")
def probed(rendered_sequence, tmp_path_factory):
    """A tiny dual EDD run on the rendered sequence, probed with its own (sim) encoder and a random one."""
    import torch
    from torchvision.models import mobilenet_v2

    import linear_probe
    from learners.runner import run_experiment

    tmp = tmp_path_factory.mktemp("linear-probe")
    run = tmp / "runs" / "edd-cl"
    cfg = tiny_run_config(rendered_sequence, domains=RENDERED_DOMAINS, weights="sim", cache=str(tmp / "cache"))
    run_experiment(cfg, run, progress=False, log=lambda *_: None)
    torch.manual_seed(0)
    random = tmp / "random-encoder.pt"
    torch.save(mobilenet_v2().features.state_dict(), random)
    out = tmp / "linear-probe.json"
    assert linear_probe.main([str(run), "--weights", f"run,{random}", "--out", str(out)]) == 0
    return json.loads(out.read_text())


def rows_of(table: dict) -> list[dict]:
    return [dict(zip(table["columns"], row)) for row in table["rows"]]


def test_every_run_is_probed_with_each_encoder_and_the_column_names_it(probed):
    rows = rows_of(probed["tables"]["probe"])
    assert {r["encoder"] for r in rows} == {"sim", "random-encoder"}
    assert all(r["run"].endswith("/edd-cl") for r in rows)
    by = {(r["encoder"], r["row"]): r for r in rows}
    views = [row for (enc, row) in by if enc == "sim" and "view" in row]
    assert views and all(("random-encoder", row) in by for row in views)


def test_what_does_not_read_the_image_is_the_same_for_both_encoders_and_the_views_are_not(probed):
    by = {(r["encoder"], r["row"]): r["test RMSE"] for r in rows_of(probed["tables"]["probe"])}
    for row in ("no-image floor (train mean)", "mask geometry (GT masks)", "domain only (no image)"):
        assert by["sim", row] == by["random-encoder", row]
    assert by["sim", "social view, block 19"] != by["random-encoder", "social view, block 19"]

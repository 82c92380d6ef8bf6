"""The office norms fitted to the real datasets' per-domain answer shares, and how they were read."""

from __future__ import annotations

import base64
import io
import json
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from edd_sim.constants import ACTIONS, PAPER_DOMAINS
from edd_sim.labels import norms_fit as NF
from edd_sim.scene.spec import Norms, get_spec, load_spec

ROOT = Path(__file__).resolve().parents[1]
LEVELS = np.arange(1, 6)


def test_the_real_shares_are_shares_of_all_six_domains():
    real = NF.read_real(NF.default_answers())
    assert set(real) == set(PAPER_DOMAINS)
    for shares in real.values():
        assert shares.shape == (5,) and abs(shares.sum() - 1) < 1e-3 and (shares > 0).all()


@pytest.mark.parametrize("domain", NF.OFFICES)
def test_shipped_office_norms_answer_like_the_real_domain(domain: str):
    """Fresh scenes (a seed neither the fit nor the results file uses): mean and share of 5s near the real."""
    real = NF.read_real(NF.default_answers())[domain]
    spec = get_spec(domain)
    shares = NF.pooled_shares(NF.scores(NF.sample(spec, 300, 9107), spec.norms))
    assert abs(shares @ LEVELS - real @ LEVELS) <= 0.1
    assert abs(shares[-1] - real[-1]) <= 0.04


def test_home_keeps_no_modifiers():
    assert not get_spec("Home").norms.offsets and not get_spec("Home").norms.terms


def test_the_fit_finds_a_shift_it_is_shown():
    """Shares made with every offset 0.4 lower than declared: the fit's offsets come back about there."""
    spec = get_spec("BigOffice-2")
    scenes = NF.sample(spec, 120, 5)
    lowered = {a: spec.norms.offsets.get(a, 0.0) - 0.4 for a in ACTIONS}
    target = NF.pooled_shares(NF.scores(scenes, Norms(lowered, spec.norms.terms)))
    offsets, loss = NF.fit_offsets(spec, scenes, target)
    got = NF.pooled_shares(NF.scores(scenes, Norms(offsets, spec.norms.terms)))
    assert abs(got @ LEVELS - target @ LEVELS) < 0.02 and loss < 5
    assert abs(np.mean(list(offsets.values())) - np.mean(list(lowered.values()))) < 0.1


def test_written_offsets_are_what_the_spec_then_reads(tmp_path: Path):
    path = tmp_path / "small-office.yaml"
    path.write_text(Path(get_spec("SmallOffice").path).read_text())
    spec = load_spec(path)
    offsets = {a: round(-0.1 * i, 2) for i, a in enumerate(ACTIONS)}
    NF.write_offsets(spec, offsets)
    again = load_spec(path)
    assert dict(again.norms.offsets) == offsets and again.norms.terms == spec.norms.terms
    path.write_text(path.read_text().replace("  offsets: {", "  offsets:\n    {"))
    with pytest.raises(NF.NormsFitError, match="offsets"):
        NF.write_offsets(replace(spec, path=str(path)), offsets)


def test_bad_answers_file_is_one_line_and_exit_2(tmp_path: Path, capsys):
    bad = tmp_path / "answers.json"
    bad.write_text(json.dumps({"domains": {"Home": {"shares": [0.2] * 5}}}))
    assert NF.main(["--answers", str(bad), "--out", str(tmp_path / "r.json")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and str(bad) in err and "--answers" in err
    assert not (tmp_path / "r.json").exists()


def test_histograms_are_read_back_from_a_notebooks_figures(tmp_path: Path):
    """Figures drawn the way the paper's notebook draws them, with known counts, read to a few counts."""
    matplotlib = pytest.importorskip("matplotlib")
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import pandas as pd

    sys.path.insert(0, str(ROOT / "scripts"))
    try:
        import read_histograms as RH
    finally:
        sys.path.remove(str(ROOT / "scripts"))
    known = {"A": [1040, 1290, 1110, 1900, 745], "B": [6340, 5590, 4130, 8010, 3700]}
    outputs = []
    plt.close("all")  # pandas draws into the current figure: one left open by an earlier test would be reused
    for counts in known.values():
        scores = pd.Series(np.repeat(LEVELS, counts))
        plt.figure()  # a notebook cell's own figure, at matplotlib's default size
        scores.hist(bins=[0.5, 1.5, 2.5, 3.5, 4.5, 5.5], edgecolor="black")
        buffer = io.BytesIO()
        plt.savefig(buffer, format="png")
        plt.close()
        png = base64.b64encode(buffer.getvalue()).decode()
        outputs.append({"output_type": "display_data", "data": {"image/png": png}})
    notebook = tmp_path / "n.ipynb"
    notebook.write_text(json.dumps({"cells": [{"cell_type": "code", "source": [], "outputs": outputs}]}))
    out = tmp_path / "answers.json"
    assert RH.main([str(notebook), "0", "A=250", "B=1000", "--out", str(out)]) == 0
    read = json.loads(out.read_text())["domains"]
    for name, counts in known.items():
        per_pixel = read[name]["counts_per_pixel"]
        assert np.allclose(read[name]["counts"], counts, atol=per_pixel), (name, read[name]["counts"])
    assert RH.main([str(notebook), "0", "A=250"]) == 2  # one DOMAIN=STEP per figure

"""`make demo`'s orchestrator end to end, at a tiny size: rendered default and the real-data path."""

from __future__ import annotations

import sys
from pathlib import Path

import pandas as pd
import pytest

sys.path.insert(0, str(Path(__file__).parent))
from fixtures import write_fixture_dataset  # noqa: E402

from edd_sim.constants import PAPER_DOMAINS  # noqa: E402
from edd_sim.data.dataset import load_dataset  # noqa: E402
from edd_sim.demo import RUNS, DemoConfig, run_demo  # noqa: E402
from learners.claims import FOLDS_ONLY, NO_DIFFERENCE  # noqa: E402

TINY = dict(per_domain=6, folds=2, epochs=1, train_size=(36, 64), workers=1, threads=1, severities=(2,),
            shifts=("dim:3",), per_shift=1, pairs=1)


def _check_report(written: dict, out, references: list[str]) -> str:
    for name in ("results", "stress", "probe", "recording", "report", *[f"run {r}" for r in RUNS]):
        assert written[name].exists(), name
    results = pd.read_csv(out / "results.csv")
    assert list(results["run"]) == [*RUNS, *references]
    report = (out / "report.md").read_text()
    assert "| edd-cl" in report and "stress/summary.md" in report and "probe/summary.md" in report
    assert written["recording"].stat().st_size > 10_000
    # the stress test compares the bbox and silhouette runs on the same corruptions
    full = pd.read_csv(out / "stress" / "details" / "robustness-full.csv")
    assert set(full["strategy"]) == {"bbox", "silhouette"}
    assert set(full["corruption"]) == {"none", "missed", "dilate"}
    return report


@pytest.mark.slow
def test_demo_on_rendered_default(tmp_path):
    out = tmp_path / "demo"
    written = run_demo(DemoConfig(out=out, **TINY), log=lambda *a: None)
    report = _check_report(written, out, ["train mean (no image)", "norm model (noise-free truth)",
                                          "perception oracle (29 features)", "mask geometry (GT masks)"])
    assert "Fraction of the floor-to-ceiling gap closed" in report and (out / "gap.csv").exists()
    claims = pd.read_csv(out / "claims.csv")  # one dataset: intervals over its folds, flagged as such
    assert len(claims) == 5 and set(claims["verdict"]) <= {"holds", "reversed", NO_DIFFERENCE}
    assert claims["unit"].str.contains(FOLDS_ONLY, regex=False).all()
    assert "rendered images per paper domain" in report
    assert written["contact sheet"].exists()
    assert len(load_dataset(out / "data")) == 6 * len(PAPER_DOMAINS)


@pytest.mark.slow
def test_demo_on_real_data_layout(tmp_path):
    """DATA=...: trains on the (here: fixture) real layout, which has no masks, from a segmenter's Detections."""
    pytest.importorskip("mediapipe")
    real = write_fixture_dataset(tmp_path / "real", domains=PAPER_DOMAINS, per_domain=6, sidecars=False,
                                 collection="OfficeDB")
    out = tmp_path / "demo"
    written = run_demo(DemoConfig(out=out, data=real, **TINY), log=lambda *a: None)
    report = _check_report(written, out, ["train mean (no image)"])  # real data: no noise-free truth
    assert "real datasets at" in report
    assert (out / "detections-mediapipe.npz").exists()
    gap = pd.read_csv(out / "probe" / "sim_to_real.csv")
    assert set(gap["comparison"]) == {"sim-to-real"}, "a run trained on real data reports the sim-to-real gap"


@pytest.mark.slow
def test_parallel_demo_runs_equal_sequential_runs(tmp_path):
    """The six runs trained two at a time (one process and one torch thread each, in the demo's shared pool
    that has rendered scenes before) write the same predictions byte for byte as the same runs one after
    another with one thread."""
    from edd_sim.data.generate import generate
    from edd_sim.data.scene_jobs import shared_pool
    from edd_sim.demo import _train

    data = write_fixture_dataset(tmp_path / "data", PAPER_DOMAINS, 6, size=(36, 64), seed=3)
    runs = {}
    for workers in (1, 2):
        cfg = DemoConfig(out=tmp_path / f"w{workers}", **{**TINY, "threads": 1}, train_workers=workers)
        with shared_pool(workers):
            generate(["Home"], 2, seed=0, out=tmp_path / f"rendered{workers}", width=64, height=36, workers=workers,
                     progress=False)
            runs[workers] = _train(cfg, data, cfg.out, log=lambda *a: None)
    assert list(runs[2]) == list(RUNS)
    for name in RUNS:
        assert (runs[2][name] / "predictions.csv").read_bytes() == (runs[1][name] / "predictions.csv").read_bytes(), name

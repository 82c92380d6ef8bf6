"""A run folder's pictures: training curves, the R matrix and the robustness curves (static PNGs)."""

from __future__ import annotations

from pathlib import Path

from .plots import pyplot, r_matrix_heatmap, robustness_curves, training_curves
from .rerun_run import mean_r, read_run


def run_report(run_dir: str | Path, out: str | Path | None = None) -> list[Path]:
    """training-curves.png, R-matrix.png (mean over folds) and robustness.png (if RUN/stress/*.csv) of a run."""
    run = read_run(run_dir)
    out = Path(out) if out is not None else run.path / "plots"
    plt = pyplot()
    written = []
    if run.history is not None and not run.history.empty:
        fig = training_curves(run.history, path=out / "training-curves.png")
        plt.close(fig)
        written.append(out / "training-curves.png")
    if run.R:
        fig = r_matrix_heatmap(mean_r(run.R, run.order), path=out / "R-matrix.png",
                               title=f"R (mean over {len(run.R)} folds): RMSE after training row on column")
        plt.close(fig)
        written.append(out / "R-matrix.png")
    if run.stress is not None:
        fig = robustness_curves(run.stress, path=out / "robustness.png")
        plt.close(fig)
        written.append(out / "robustness.png")
    return written

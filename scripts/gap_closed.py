"""Fraction of the floor-to-ceiling RMSE gap that finished runs close, on the reference rows of one run.

    python scripts/gap_closed.py REFERENCE_RUN RUN [RUN ...] [--out RESULTS.json --name NAME]

The floor and ceiling come from REFERENCE_RUN's splits (``learners.references``): every RUN must have the
same scenes, labels and folds (for instance the same seed rendered in another style). Each line also gives
the RMSE difference from the first RUN with its 95 % t-interval over the folds (``learners.claims``; folds of
one dataset, so not a replication). With ``--out`` the lines are also a results file (``edd_sim.results``, table
``runs``) named ``--name``, for the docs to render.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from learners.claims import fold_differences, interval, interval_text  # noqa: E402
from learners.references import LABELS, gap_row, gap_text, reference_summaries  # noqa: E402


def main(argv: list[str]) -> None:
    import argparse

    from edd_sim import results

    parser = argparse.ArgumentParser(prog="python scripts/gap_closed.py", description=__doc__.splitlines()[0])
    parser.add_argument("reference", type=Path, help="the run whose splits give the floor and the ceiling")
    parser.add_argument("runs", type=Path, nargs="+", help="finished runs on the same scenes, labels and folds")
    parser.add_argument("--out", type=Path, help="also write the lines as a results file")
    parser.add_argument("--name", help="the results file's name (with --out)")
    args = parser.parse_args(argv)
    if (args.out is None) != (args.name is None):
        parser.error("--out and --name go together")
    out, name = args.out, args.name
    recorder = results.start(name or "gap", code=["learners", "scripts/gap_closed.py"])
    reference, runs = args.reference, args.runs
    refs = reference_summaries(reference, names=tuple(LABELS))
    floor, ceiling = refs[LABELS["floor"]], refs[LABELS["ceiling"]]
    first = json.loads((runs[0] / "metrics.json").read_text())["summary"]
    rows = []
    for run in runs:
        metrics = json.loads((run / "metrics.json").read_text())
        gap = gap_row(metrics, floor, ceiling=ceiling)
        diff = interval(fold_differences({0: metrics["summary"]}, {0: first}, metric="rmse"), -1)
        print(f"{run}: RMSE {metrics['summary']['overall']['rmse']['mean']:.3f}, RMSE gap closed "
              f"{gap_text(gap, 'rmse')}, CCC gap closed {gap_text(gap, 'ccc')}; RMSE minus {runs[0].name}'s "
              f"{interval_text(diff)}")
        rows.append([str(run), f"{metrics['summary']['overall']['rmse']['mean']:.3f}", gap_text(gap, "rmse"),
                     gap_text(gap, "ccc"), interval_text(diff)])
    if out is not None:
        table = results.table(["run", "RMSE", "RMSE gap closed", "CCC gap closed",
                               f"RMSE minus {runs[0].name}'s [95 % interval over folds]"], rows)
        print(f"wrote {recorder.write(out, {'runs': table})}")


if __name__ == "__main__":
    main(sys.argv[1:])

"""The demo's results file (``OUT/results.json``, :mod:`edd_sim.results`): its tables and headline figures,
read back from the CSVs the demo's steps wrote, with the command, commit, machine and load.

``python scripts/figures.py record demo OUT/results.json`` copies it to ``docs/results/demo.json``, from which
the README and the demo page render their tables.
"""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from edd_sim import results

# The code the demo's figures depend on: a change to any of it makes the recorded figures stale.
CODE = ("edd_sim", "learners", "viz", "scenes", "assets")
HEADLINE = ["overall rmse", "overall pcc", "overall ccc", "overall bwt"]
# The demo's pictures the docs show: docs path -> path in OUT (copied by `scripts/figures.py record demo`).
PICTURES = {"docs/robustness-demo.png": "stress/robustness.png"}
WHAT = {"edd-cl": "EDD, replay", "edd-sil-cl": "silhouette views", "single-cl": "one full-image branch",
        "edd-ft": "no replay", "edd-joint": "all domains at once", "edd-cl-cup": "Complexity-up order",
        "floor": "the floor", "ceiling": "the ceiling"}


def _frame_table(frame: pd.DataFrame, columns: list[str] | None = None, names: dict | None = None) -> dict:
    frame = frame if columns is None else frame[columns]
    return results.table([(names or {}).get(c, c) for c in frame.columns], frame.fillna("--").to_numpy())


def _key(run: str) -> str:
    """A run's key in the values: its name, or the reference's short name (``floor``, ``ceiling``, ...)."""
    from learners.references import LABELS

    return {label: short for short, label in LABELS.items()}.get(run, run)


def _fmt(x: float, digits: int = 3) -> str:
    return "--" if pd.isna(x) else f"{x:.{digits}f}"


def _stress_table(mce: pd.DataFrame) -> dict:
    rows = [[r.run, r.corruption, _fmt(r.rmse_mean), f"{r.rmse_increase:+.3f}", _fmt(r.ce_nomask, 2),
             _fmt(r.ce_vs_ref, 2)] for r in mce.itertuples()]
    return results.table(["run", "corruption", "RMSE (mean over severities)", "RMSE increase", "CE vs no masks",
                          "CE vs bbox"], rows)


def _probe_tables(probe: Path) -> dict:
    shifts = pd.read_csv(probe / "shift_metrics.csv")
    shifts = shifts[shifts["domain"] == "overall"]
    shift_rows = [[r.shift, str(r.n), f"{r.rmse:.3f} ({r.rmse_sd:.3f})", f"{r.d_rmse:+.3f} ({r.d_rmse_sd:.3f})",
                   f"{r.ccc:.3f} ({r.ccc_sd:.3f})"] for r in shifts.itertuples()]
    pairs = pd.read_csv(probe / "counterfactual.csv")
    pairs = pairs[pairs["action"] == "all"]
    pair_rows = [[r.kind, str(r.pairs), f"{r.consistency:.2f} ({_fmt(r.consistency_sd, 2)})"]
                 for r in pairs.itertuples()]
    return {"probe-shifts": results.table(["set", "images", "RMSE (SD)", "change (SD)", "CCC (SD)"], shift_rows),
            "probe-pairs": results.table(["pair kind", "pairs", "consistency (SD over folds)"], pair_rows)}


def _timings_table(timings: dict[str, dict]) -> dict:
    rows = [[name, f"{t['wall']:.0f}", f"{(t['user'] + t['sys']) / max(t['wall'], 1e-9):.2f}"]
            for name, t in timings.items()]
    total = sum(t["wall"] for t in timings.values())
    rows.append(["all", f"{total:.0f}", f"{sum(t['user'] + t['sys'] for t in timings.values()) / max(total, 1e-9):.2f}"])
    return results.table(["step", "wall (s)", "cores busy"], rows)


def write(recorder: results.Recorder, out: Path, *, timings: dict[str, dict], setting: str) -> Path:
    """Gather the demo's figures from its CSVs in ``out`` and write ``out/results.json``."""
    frame = pd.read_csv(out / "results.csv", dtype=str, keep_default_na=False)  # the demo's own formatting
    tables: dict[str, dict] = {}
    values: dict[str, str] = {"setting": setting}
    names = {c: c.replace("rmse", "RMSE").replace("pcc", "PCC").replace("ccc", "CCC").replace("bwt", "BWT")
             for c in frame.columns}
    headline = frame[["run", *HEADLINE]].copy()
    if (out / "gap.csv").exists():
        gap = pd.read_csv(out / "gap.csv", dtype=str, keep_default_na=False).set_index("run")
        headline["RMSE gap closed"] = [gap.loc[r, "RMSE gap closed"] for r in headline["run"]]
        values.update({f"gap.{_key(r)}": gap.loc[r, "RMSE gap closed"] for r in gap.index})
    headline["run"] = [f"{r} ({WHAT[_key(r)]})" if _key(r) in WHAT and _key(r) == r else
                       f"{r}: {WHAT[_key(r)]}" if _key(r) in WHAT else r for r in headline["run"]]
    tables["results"] = _frame_table(headline, names=names)
    tables["results-by-domain"] = _frame_table(frame, names=names)
    for metric in ("rmse", "bwt"):
        values.update({f"{metric}.{_key(run)}": v for run, v in zip(frame["run"], frame[f"overall {metric}"])})
    if (out / "claims.csv").exists():
        claims = pd.read_csv(out / "claims.csv", dtype=str, keep_default_na=False)
        tables["claims"] = _frame_table(claims, ["claim", "run", "metric", "run value", "edd-cl value",
                                                 "difference [95 % interval]", "detectable", "verdict",
                                                 "paper (real data)", "against the paper"])
    mce = out / "stress" / "details" / "mce.csv"
    if mce.exists():
        tables["stress"] = _stress_table(pd.read_csv(mce))
    if (out / "probe" / "shift_metrics.csv").exists():
        tables.update(_probe_tables(out / "probe"))
    tables["timings"] = _timings_table(timings)
    values["wall"] = f"{sum(t['wall'] for t in timings.values()) / 60:.1f}"
    pictures = {docs: rel for docs, rel in PICTURES.items() if (out / rel).exists()}
    return recorder.write(out / "results.json", tables, values, pictures=pictures)

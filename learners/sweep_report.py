"""What ``edd-sim sweep`` shows and writes: the live table of trials, and the tables at the end.

:class:`LiveTable`, fed by Ray Tune's callbacks (:func:`tune_callback`), keeps each trial's state (pending, running,
done, failed), its last message (``fold 2/5 Hallway: 9 epochs, ...``) and, when finished,
its overall RMSE, PCC, CCC and BWT, redrawn in place on a terminal (rich) and as one line
per change elsewhere (logs, CI). :func:`summarise` writes ``OUT/trials.csv`` and the paper's
table for every finished trial (``OUT/results.md``, ``results.csv``), with the no-image floor
and the noise-free ceiling computed on the splits of each domain order in the grid; a sweep over
data seeds gets the pooled tables and the claims' verdicts instead (:mod:`learners.claims_report`).
"""

from __future__ import annotations

import hashlib
import json
import sys
import time
from pathlib import Path

import pandas as pd

METRIC_COLUMNS = ("rmse", "pcc", "ccc", "bwt")


def one_line(error) -> str:
    """A trial's error as one line: the innermost cause's type and first line."""
    cause = error
    while getattr(cause, "cause", None) is not None and cause.cause is not cause:
        cause = cause.cause
    text = str(cause).strip().splitlines()
    return f"{type(cause).__name__}: {text[0] if text else ''}".strip()


def tune_callback(table: "LiveTable"):
    """A Ray Tune callback that feeds ``table`` (Ray is imported here, after the session is set up)."""
    from ray.tune import Callback

    class _Feed(Callback):
        def on_trial_start(self, iteration, trials, trial, **info):
            table.on_trial_start(trial)

        def on_trial_result(self, iteration, trials, trial, result, **info):
            table.on_trial_result(trial, result)

        def on_trial_complete(self, iteration, trials, trial, **info):
            table.on_trial_complete(trial)

        def on_trial_error(self, iteration, trials, trial, **info):
            table.on_trial_error(trial)

        def on_trial_recover(self, iteration, trials, trial, **info):
            table.on_trial_recover(trial)

    return _Feed()


class LiveTable:
    """Trial states, shown as a live table (terminal) or a line per change."""

    def __init__(self, names: list[str], enabled: bool = True, stream=None):
        self.rows = {n: {"state": "pending", "message": "", "started": None, "elapsed": None} for n in names}
        # None: sys.stdout at each write (Tune pickles its callbacks, this table with them: a stdout replaced
        # by a test's capture or a notebook may not pickle)
        self.enabled, self._stream = enabled, stream
        self._live = None

    @property
    def stream(self):
        return self._stream or sys.stdout

    # Tune's events (called in the driver)
    def on_trial_start(self, trial):
        self._set(trial, state="running", started=time.monotonic(), message="started")

    def on_trial_result(self, trial, result):
        self._set(trial, message=str(result.get("log", "")), **{m: result[m] for m in METRIC_COLUMNS if m in result})

    def on_trial_complete(self, trial):
        self._set(trial, state="done")

    def on_trial_error(self, trial):
        self._set(trial, state="failed", message="failed (see the summary)")

    def on_trial_recover(self, trial):
        self._set(trial, state="retrying", message="re-run after a failure")

    # the display
    def _set(self, trial, **values):
        name = trial.config["name"]
        row = self.rows.setdefault(name, {"state": "pending", "message": "", "started": None, "elapsed": None})
        row.update(values)
        if row["started"] is not None and row["state"] in ("done", "failed"):
            row["elapsed"] = time.monotonic() - row["started"]
        if not self.enabled:
            return
        if self._live is not None:
            self._live.update(self.render())
        elif "state" in values or row["state"] == "done":
            counts = self.counts()
            print(f"[{', '.join(f'{n} {s}' for s, n in counts.items())}] {name}: {row['state']}"
                  f"{' - ' + row['message'] if row['message'] else ''}", file=self.stream, flush=True)

    def counts(self) -> dict:
        out = {}
        for row in self.rows.values():
            out[row["state"]] = out.get(row["state"], 0) + 1
        return out

    def render(self):
        from rich.table import Table

        table = Table(title="sweep: " + ", ".join(f"{n} {s}" for s, n in self.counts().items()))
        for column in ("trial", "state", "time", *(m.upper() for m in METRIC_COLUMNS), "last message"):
            table.add_column(column, justify="right" if column not in ("trial", "state", "last message") else "left")
        now = time.monotonic()
        for name, row in self.rows.items():
            elapsed = row["elapsed"] if row["elapsed"] is not None else (now - row["started"] if row["started"] else None)
            table.add_row(name, row["state"], f"{elapsed:.0f}s" if elapsed is not None else "",
                          *(f"{row[m]:.3f}" if isinstance(row.get(m), float) else "" for m in METRIC_COLUMNS),
                          row["message"][:60])
        return table

    def __enter__(self):
        if self.enabled and getattr(self.stream, "isatty", lambda: False)():
            from rich.live import Live

            self._live = Live(self.render(), refresh_per_second=1, transient=False)
            self._live.__enter__()
        return self

    def __exit__(self, *exc):
        if self._live is not None:
            self._live.update(self.render())
            self._live.__exit__(*exc)
            self._live = None
        return False


def summarise(sweep, out: Path, *, trials, runs: dict, skipped: list[str], results: dict, log=print) -> dict:
    """Write trials.csv, results.md and results.csv; returns {"trials": frame, "failed": {name: error},
    "written": {name: path}}."""
    from .protocol import write_csv

    rows, failed = [], {}
    for trial in trials:
        run = runs[trial.name]
        metrics, error = results.get(trial.name, (None, None))
        if trial.name in skipped:
            state, metrics = "finished before", _headline(run)
        elif metrics is not None:
            state = "done"
        elif error is not None:
            state = "failed"
            failed[trial.name] = error
        else:
            state = "not run"
        rows.append({"trial": trial.name, "state": state, **trial.axes, **(metrics or {}), "error": error or "",
                     "run": str(run)})
    frame = pd.DataFrame(rows)
    write_csv(out / "trials.csv", frame)
    written = {"trials": out / "trials.csv"}
    done = [t for t in trials if (runs[t.name] / "metrics.json").exists() and t.name not in failed]
    if done:
        written.update(write_results(done, runs, out))
    for name, error in failed.items():
        log(f"failed: {name}: {error}")
    counts = frame["state"].value_counts().to_dict()
    log(f"sweep {sweep.name}: " + ", ".join(f"{n} {s}" for s, n in counts.items())
        + "; " + ", ".join(f"{k}: {v}" for k, v in written.items()))
    return {"trials": frame, "failed": failed, "written": written}


def _headline(run: Path) -> dict:

    return headline(run)


def write_results(done, runs: dict, out: Path) -> dict:
    """The paper's table (Overall / Home / Office x RMSE, PCC, CCC, BWT, mean (SD) over folds) for every
    finished trial, then the floor and ceiling on the splits of each domain order the trials use."""
    from edd_sim.io import atomic_write
    from edd_sim.io import markdown_table

    from . import metrics as M
    from .evaluation import run_order
    from .protocol import write_csv
    from .references import gap_text

    metrics = {t.name: json.loads((runs[t.name] / "metrics.json").read_text()) for t in done}
    if any(getattr(t, "seed", None) is not None for t in done):
        return _pooled_results(done, runs, metrics, out)
    summaries = {name: m["summary"] for name, m in metrics.items()}
    tables: dict = {}  # the datasets the references are computed on and the references, each made once
    first_of_order = {}
    for t in done:  # the floor (mean of the domains seen so far) depends on the order; the splits do not
        if t.config.regime != "joint":
            first_of_order.setdefault(tuple(run_order(runs[t.name])), runs[t.name])
    if not first_of_order:
        first_of_order[()] = runs[done[0].name]
    many = len(first_of_order) > 1
    for order, run in first_of_order.items():
        for label, summary in run_references(run, tables).items():
            summaries[f"{label} [{'>'.join(order)}]" if many else label] = summary["summary"]
    frame = M.paper_table(summaries)
    write_csv(out / "results.csv", frame)
    text = ("The paper's table for every finished trial (mean (SD) over folds; RMSE and BWT lower is better), "
            "with the no-image floor and the noise-free ceiling on the same splits.\n\n"
            + markdown_table(frame.columns, frame.to_numpy()) + "\n")
    written = {"results": out / "results.md", "results.csv": out / "results.csv"}
    gaps = gap_table(done, runs, metrics=metrics, tables=tables)
    if gaps is not None:
        write_csv(out / "gap.csv", gaps)
        shown = pd.DataFrame([[r["trial"], *(gap_text(r, m) for m in ("rmse", "pcc", "ccc"))]
                              for r in gaps.to_dict("records")],
                             columns=["trial", "RMSE gap closed", "PCC gap closed", "CCC gap closed"])
        text += ("\nFraction of the floor-to-ceiling gap each trial closes (0: the no-image floor, 1: the "
                 "noise-free ceiling), mean (SD) over folds, each fold against its own floor and ceiling.\n\n"
                 + markdown_table(shown.columns, shown.to_numpy()) + "\n")
        written["gap.csv"] = out / "gap.csv"
    atomic_write(out / "results.md", text.encode())
    return written


def _pooled_results(done, runs: dict, metrics: dict, out: Path) -> dict:
    """A sweep over data seeds: the trials as conditions (a trial without its seed) x seeds, and the floor
    and ceiling per seed on the splits of its first trial, for :func:`learners.claims_report.write_report`."""
    from .claims_report import write_report

    conditions, first, tables = {}, {}, {}
    for t in done:
        name = "_".join(v for k, v in t.axes.items() if k != "data_seed")
        conditions.setdefault(name, {})[t.seed] = metrics[t.name]["summary"]
        first.setdefault(t.seed, runs[t.name])
    references: dict = {}
    for seed, run in first.items():
        for label, summary in run_references(run, tables).items():
            references.setdefault(label, {})[seed] = summary["summary"]
    return write_report(conditions, references, out)


def gap_table(done, runs: dict, *, metrics: dict | None = None, tables: dict | None = None) -> pd.DataFrame | None:
    """Per finished trial, the fraction of the floor-to-ceiling gap closed (RMSE, PCC, CCC; mean and SD
    over folds, :func:`learners.references.gap_row`), or None where the data has no ceiling (real data).
    ``metrics``: the trials' metrics.json already read; ``tables``: datasets read and references made (see
    :func:`run_references`)."""
    from .references import LABELS, gap_row

    tables = {} if tables is None else tables
    rows = []
    for t in done:
        refs = run_references(runs[t.name], tables)
        ceiling = refs.get(LABELS["ceiling"])
        if ceiling is None:
            return None
        summary = (metrics or {}).get(t.name) or json.loads((runs[t.name] / "metrics.json").read_text())
        rows.append({"trial": t.name, **gap_row(summary, refs[LABELS["floor"]], ceiling=ceiling)})
    return pd.DataFrame(rows)


def run_references(run: Path, tables: dict) -> dict:
    """The floor and ceiling of ``run`` (:func:`learners.references.reference_summaries`), its dataset read
    once per (data, robot) into ``tables``; computed once per dataset, splits, order and regime kind (the
    references depend on nothing else: trials of other methods or models on the same folds share them)."""
    from edd_sim.data.dataset import load_dataset

    from .evaluation import run_order
    from .protocol import load_config
    from .references import reference_summaries

    cfg = load_config(run)
    key = (str(cfg.data), cfg.robot)
    if key not in tables:
        tables[key] = load_dataset(cfg.data, robot=cfg.robot)
    same = ("references", *key, hashlib.sha256((run / "splits.csv").read_bytes()).hexdigest(),
            tuple(run_order(run)), cfg.regime == "joint", cfg.mode)
    if same not in tables:
        tables[same] = reference_summaries(run, names=("floor", "ceiling"), table=tables[key])
    return tables[same]


def headline(run: Path) -> dict:
    """Overall RMSE, PCC, CCC and BWT (means over folds) of a finished run."""
    summary = json.loads((run / "metrics.json").read_text())["summary"]["overall"]
    return {m: summary[m]["mean"] for m in ("rmse", "pcc", "ccc", "bwt")}

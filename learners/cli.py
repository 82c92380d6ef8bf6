"""``edd-sim train | evaluate | table``: thin wrappers over :mod:`learners.protocol`.

Registered in :mod:`edd_sim.cli`; torch is imported inside the commands.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Optional

import typer


def _fail(exc: Exception) -> None:
    typer.secho(f"error: {exc}", fg=typer.colors.RED, err=True)
    raise typer.Exit(2)


def _size(text: str) -> tuple[int, int]:
    from edd_sim.render import parse_size

    try:
        w, h = parse_size(text)
    except ValueError as exc:
        _fail(ValueError(f"--{exc}"))
    return h, w


def _errors() -> tuple:
    """The user errors that train and evaluate report in one line."""
    from learners.protocol import ProtocolError

    from edd_sim.dataset import DatasetError
    from edd_sim.decomposition import DecompositionError
    from edd_sim.guard import GuardError

    return ProtocolError, DatasetError, DecompositionError, GuardError, FileNotFoundError


def train(
    data: Path = typer.Argument(..., help="Dataset root (ROOT/<COLLECTION>/<Robot>/Images|Annotations)."),
    out: Path = typer.Option(..., "--out", help="Run folder (an existing run of the same config and data resumes)."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Start afresh: remove what the run folder --out holds "
                                   "(only a run folder) before training."),
    regime: str = typer.Option("cl", help="cl (replay) | ft (no replay) | joint (all domains at once)."),
    arch: str = typer.Option("dual", help="dual | single."),
    strategy: Optional[str] = typer.Option(None, help="bbox | silhouette | closeup | nodec "
                                           "(default: bbox for dual, nodec for single)."),
    order: str = typer.Option("default", help="A named order of scenes/sequences.yaml."),
    domains: Optional[str] = typer.Option(None, help="Explicit domain order A,B,C (overrides --order)."),
    folds: int = typer.Option(5, help="Cross-validation folds."),
    epochs: int = typer.Option(60, help="Maximum epochs per domain."),
    weights: str = typer.Option("imagenet", help="imagenet (torch hub cache) | none | PATH."),
    detections: Optional[Path] = typer.Option(None, help="Detections file (real data); default: GT masks."),
    robot: Optional[str] = typer.Option(None, help="Keep one robot's images (the paper: Pepper)."),
    batch_size: int = typer.Option(32, help="Batch size."),
    lr: float = typer.Option(0.003, help="Adam learning rate."),
    patience: int = typer.Option(15, help="Early-stopping patience (epochs)."),
    buffer: int = typer.Option(60, help="Replay buffer size (cl)."),
    decoys: int = typer.Option(10, help="Decoy boxes m (bbox)."),
    size: str = typer.Option("256x144", help="Training resolution WIDTHxHEIGHT."),
    seed: int = typer.Option(42, help="Seed."),
    device: str = typer.Option("auto", help="auto | cpu | cuda[:N]."),
    workers: int = typer.Option(2, help="Threads reading images."),
    threads: int = typer.Option(0, help="torch CPU threads (0: torch's default; 1 is fastest on a busy machine)."),
    cache: Optional[Path] = typer.Option(None, help="Cache folder for prepared images and views (default RUN/cache)."),
    mode: str = typer.Option("image", help="PCC/CCC: image (per image across actions) | action."),
    precise_bn: str = typer.Option("auto", help="Recompute BatchNorm statistics before each validation: auto "
                                   "(when encoders start from random weights; not in the paper) | on | off."),
    quiet: bool = typer.Option(False, help="No progress bars."),
    stop_after: Optional[int] = typer.Option(None, hidden=True, help="Stop after N trained steps (tests)."),
) -> None:
    """Train and evaluate a learner with k-fold domain-stratified cross-validation."""
    from learners.protocol import RunConfig, run_experiment

    from edd_sim.guard import interruptible

    cfg = RunConfig(
        data=str(data), regime=regime, arch=arch, strategy=strategy or ("nodec" if arch == "single" else "bbox"),
        order=None if domains else order, domains=tuple(d.strip() for d in domains.split(",") if d.strip())
        if domains else (), folds=folds, epochs=epochs, weights=weights,
        detections=str(detections) if detections else None, robot=robot, batch_size=batch_size, lr=lr,
        patience=patience, buffer=buffer, decoys=decoys, size=_size(size), seed=seed, device=device,
        workers=workers, threads=threads, cache=str(cache) if cache else None, mode=mode,
        precise_bn=precise_bn,
    )
    try:
        with interruptible(f"completed steps are kept in {out}: run the same command again to resume"):
            if run_experiment(cfg, out, progress=not quiet, stop_after=stop_after, overwrite=overwrite) is None:
                return
    except _errors() as exc:
        _fail(exc)
    _print_summary(out)


def evaluate(
    run: Path = typer.Argument(..., help="A finished run folder."),
    data: Optional[Path] = typer.Option(None, help="Predict this dataset with each fold's final model."),
    detections: Optional[Path] = typer.Option(None, help="Detections file for --data (default: GT masks)."),
    mode: Optional[str] = typer.Option(None, help="PCC/CCC mode: image | action (default: the run's)."),
) -> None:
    """Recompute a run's metrics from predictions.csv, or evaluate it on another dataset."""
    from learners.protocol import evaluate_run

    try:
        summary = evaluate_run(run, str(data) if data else None, str(detections) if detections else None, mode)
    except _errors() as exc:
        _fail(exc)
    _print_rows([(run.name, summary)])


def table(
    runs: list[Path] = typer.Argument(..., help="Finished run folders (one table row each)."),
    csv: Optional[Path] = typer.Option(None, help="Also write the table as CSV."),
) -> None:
    """Paper-style table (Tables IV-VII): RMSE/PCC/CCC/BWT, Overall/Home/Office, mean (SD)."""
    rows = []
    for run in runs:
        path = run / "metrics.json"
        if not path.exists():
            _fail(FileNotFoundError(f"{path}: missing (run `edd-sim evaluate {run}` or finish training)"))
        try:
            rows.append((_label(run), json.loads(path.read_text())))
        except (*_errors(), json.JSONDecodeError) as exc:
            _fail(exc if not isinstance(exc, json.JSONDecodeError) else ValueError(f"{path}: not JSON ({exc})"))
    frame = _print_rows(rows)
    if csv:
        frame.to_csv(csv, index=False)
        typer.echo(f"wrote {csv}")


def _label(run: Path) -> str:
    from learners.protocol import load_config

    cfg = load_config(run)
    order = ",".join(cfg.domains) if cfg.domains else cfg.order
    return f"{run.name} [{cfg.arch} {cfg.regime} {cfg.strategy} {order}]"


def _print_rows(rows):
    from rich.console import Console
    from rich.table import Table

    from learners.metrics import paper_table

    frame = paper_table({label: summary["summary"] for label, summary in rows})
    tab = Table(title="mean (SD) over folds; RMSE, BWT lower is better; PCC, CCC higher")
    tab.add_column("run")
    for column in frame.columns[1:]:
        group, metric = column.split(" ")
        tab.add_column(f"{group.title()} {metric.upper()}", justify="right")
    for record in frame.itertuples(index=False):
        tab.add_row(*record)
    Console(width=250).print(tab)
    return frame


def _print_summary(run: Path) -> None:
    path = run / "metrics.json"
    if path.exists():
        _print_rows([(run.name, json.loads(path.read_text()))])

"""``edd-sim train | evaluate | table``: thin wrappers over :mod:`learners.protocol`.

Registered in :mod:`edd_sim.cli`; torch is imported inside the commands.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Optional

import typer

from learners.pretrain import EXTRA_DOMAINS  # numpy only: the CLI stays quick
from edd_sim.errors import USER_ERRORS, EddSimError, damaged


def _fail(exc: Exception) -> None:
    typer.secho(f"error: {exc}", fg=typer.colors.RED, err=True)
    raise typer.Exit(2)


def _size(text: str) -> tuple[int, int]:
    from edd_sim.scene.render import parse_size

    try:
        h, w = parse_size(text)
    except EddSimError as exc:
        _fail(EddSimError(f"--{exc}"))
    return h, w


def _errors() -> tuple:
    """The errors the commands report in one line (:data:`edd_sim.errors.USER_ERRORS`)."""
    return USER_ERRORS


def train(
    data: Path = typer.Argument(..., help="Dataset root (ROOT/<COLLECTION>/<Robot>/Images|Annotations)."),
    *, out: Path = typer.Option(..., "--out", help="Run folder (an existing run of the same config and data resumes)."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Start afresh: remove what the run folder --out holds "
                                   "(only a run folder) before training."),
    regime: Optional[str] = typer.Option(None, help="cl (replay) | ft (no replay) | joint (all domains at once); "
                                         "default cl, or the --method's."),
    method: Optional[str] = typer.Option(None, help="Continual-learning method: er (= cl) | ft | joint | derpp | ewc | "
                                         "lwf | duca | darepp | fedlgr | vlm (README: Continual-learning methods)."),
    opt: list[str] = typer.Option([], "--opt", help="A method option KEY=VALUE (repeatable), e.g. --opt alpha=0.3."),
    arch: str = typer.Option("dual", help="dual | single."),
    strategy: Optional[str] = typer.Option(None, help="bbox | silhouette | closeup | nodec "
                                           "(default: bbox for dual, nodec for single)."),
    order: str = typer.Option("default", help="A named order of scenes/sequences.yaml."),
    domains: Optional[str] = typer.Option(None, help="Explicit domain order A,B,C (overrides --order)."),
    folds: int = typer.Option(5, help="Cross-validation folds."),
    epochs: int = typer.Option(60, help="Maximum epochs per domain."),
    weights: str = typer.Option("imagenet", help="imagenet (torch hub cache) | none | sim (the shipped "
                                "sim-pretrained encoder, see edd-sim pretrain) | PATH."),
    detections: Optional[Path] = typer.Option(None, help="Detections file (real data); default: GT masks."),
    robot: Optional[str] = typer.Option(None, help="Keep one robot's images (the paper: Pepper)."),
    batch_size: int = typer.Option(32, help="Batch size."),
    lr: float = typer.Option(0.003, help="Adam learning rate."),
    patience: int = typer.Option(15, help="Early-stopping patience (epochs)."),
    min_delta: float = typer.Option(0.003, help="Early stopping: the least drop of the validation loss ([0, 1]-"
                                    "scaled MSE) that counts as an improvement (the paper: 0.003)."),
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
    per_domain: int = typer.Option(0, help="Use the first N images of each domain (0: all; learning curves)."),
    freeze_blocks: int = typer.Option(0, help="Keep the first K of MobileNetV2's 19 blocks at their initial "
                                      "weights and train the rest on their cached outputs (0: fine-tune all, the "
                                      "paper; for pretrained encoders)."),
    quiet: bool = typer.Option(False, help="No progress bars."),
    stop_after: Optional[int] = typer.Option(None, hidden=True, help="Stop after N trained steps (tests)."),
) -> None:
    """Train and evaluate a learner with k-fold domain-stratified cross-validation."""
    from learners.protocol import RunConfig
    from learners.runner import run_experiment

    from edd_sim.guard import interruptible

    if method is not None and regime is not None:
        from learners.methods import REGIME_METHOD

        if REGIME_METHOD.get(regime) != method:
            _fail(EddSimError(f"--regime {regime} and --method {method} disagree; pass one of them (--regime "
                             f"{regime} is --method {REGIME_METHOD.get(regime, '?')})"))
    options = {}
    for item in opt:
        key, eq, value = item.partition("=")
        if not eq or not key.strip():
            _fail(EddSimError(f"--opt {item!r}: expected KEY=VALUE"))
        options[key.strip()] = value.strip()
    cfg = RunConfig(
        data=str(data), regime=regime or "cl", method=method, method_options=options, arch=arch, strategy=strategy or ("nodec" if arch == "single" else "bbox"),
        order=None if domains else order, domains=tuple(d.strip() for d in domains.split(",") if d.strip())
        if domains else (), folds=folds, epochs=epochs, weights=weights,
        detections=str(detections) if detections else None, robot=robot, batch_size=batch_size, lr=lr,
        patience=patience, min_delta=min_delta, buffer=buffer, decoys=decoys, size=_size(size), seed=seed, device=device,
        workers=workers, threads=threads, cache=str(cache) if cache else None, mode=mode,
        precise_bn=precise_bn, per_domain=per_domain, freeze_blocks=freeze_blocks,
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
    *, data: Optional[Path] = typer.Option(None, help="Predict this dataset with each fold's final model."),
    detections: Optional[Path] = typer.Option(None, help="Detections file for --data (default: GT masks)."),
    mode: Optional[str] = typer.Option(None, help="PCC/CCC mode: image | action (default: the run's)."),
) -> None:
    """Recompute a run's metrics from predictions.csv, or evaluate it on another dataset."""
    from learners.evaluation import evaluate_run

    try:
        summary = evaluate_run(run, data=str(data) if data else None,
                               detections=str(detections) if detections else None, mode=mode)
    except _errors() as exc:
        _fail(exc)
    _print_rows([(run.name, summary)])


def table(
    runs: list[Path] = typer.Argument(..., help="Finished run folders (one table row each)."),
    *, csv: Optional[Path] = typer.Option(None, help="Also write the table as CSV."),
    versus: list[Path] = typer.Option([], help="Also print each run minus this run (same data, seed and folds), "
                                      "fold by fold: mean (SD) of the paired differences, and each run's 95 % interval "
                                      "and verdict (docs/claims.md). Runs on several rendered datasets: one --versus "
                                      "run per data seed (repeat it); the interval is over the seeds."),
    references: str = typer.Option("floor,ceiling", help="Reference rows on the first run's splits: floor "
                                   "(no image), ceiling (noise-free norm model), oracle (head on the 29 features), "
                                   "geometry (head on GT mask geometry); 'none' for none."),
    layout: str = typer.Option("paper", help="paper (Overall/Home/Office x RMSE/PCC/CCC/BWT) | comparison (the "
                               "paper's method comparison: Overall RMSE, PCC, CCC and BWT, three decimals)."),
) -> None:
    """Paper-style table (Tables IV-VII): RMSE/PCC/CCC/BWT, Overall/Home/Office, mean (SD), with the
    no-image floor and the noise-free ceiling."""
    from learners.references import REFERENCES

    if layout not in ("paper", "comparison"):
        _fail(EddSimError(f"--layout {layout!r}: expected paper or comparison"))
    names = [] if references.strip() == "none" else [r.strip() for r in references.split(",") if r.strip()]
    unknown = [r for r in names if r not in REFERENCES]
    if unknown:
        _fail(EddSimError(f"--references {references}: unknown {', '.join(unknown)}; allowed: "
                         f"{', '.join(REFERENCES)} or none"))
    rows = []
    for run in runs:
        path = run / "metrics.json"
        if not path.exists():
            _fail(FileNotFoundError(f"{path}: missing (run `edd-sim evaluate {run}` or finish training)"))
        try:
            rows.append((_label(run), json.loads(path.read_text())))
        except json.JSONDecodeError as exc:
            _fail(damaged(path, exc, f"run `edd-sim evaluate {run}` to write it again"))
        except _errors() as exc:
            _fail(exc)
    if names:
        from learners.references import reference_summaries

        try:
            rows += list(reference_summaries(runs[0], names=names).items())
        except _errors() as exc:
            _fail(exc)
    intervals = None
    if versus:
        try:
            paired, intervals = _versus(runs, dict(zip(runs, (summary for _, summary in rows))), versus)
        except _errors() as exc:
            _fail(exc)
        rows += paired
    frame = _print_rows(rows, layout)
    if intervals is not None:
        _print_intervals(intervals)
    if csv:
        frame.to_csv(csv, index=False)
        typer.echo(f"wrote {csv}")


def _versus(runs: list[Path], summaries: dict, versus: list[Path]):
    """The paired rows (each run minus the --versus run of its data seed) and, per condition (runs of the
    same settings on several seeds), the interval rows of :mod:`learners.claims` on the overall metrics."""
    import re

    from learners.claims import better_sign, condition_key, data_seed, fold_differences, interval
    from learners.metrics import METRICS, paired_difference

    bases = {}
    for base in versus:
        if not (base / "metrics.json").exists():
            raise FileNotFoundError(f"--versus {base}: no metrics.json (not a finished run)")
        seed = data_seed(base)
        if seed in bases:
            raise EddSimError(f"--versus {base}: {bases[seed][0]} is on the same data seed ({seed}); give one "
                             "--versus run per data seed")
        bases[seed] = (base, json.loads((base / "metrics.json").read_text())["summary"])
    skip = {b.resolve() for b in versus}
    paired, conditions = [], {}
    for run in runs:
        if run.resolve() in skip:
            continue
        seed = data_seed(run)
        if seed not in bases:
            raise EddSimError(f"--versus: no run on the data seed of {run} ({seed}); give one --versus run per seed")
        base, base_summary = bases[seed]
        summary = summaries[run]["summary"]
        paired.append((f"{run.name} - {base.name} (paired)", {"summary": paired_difference(summary, base_summary)}))
        label = re.sub(r"_s\d+$", "", run.name)
        conditions.setdefault(condition_key(run), (label, {}))[1][seed] = summary
    base_label = re.sub(r"_s\d+$", "", versus[0].name)
    rows = []
    for label, by_seed in conditions.values():
        for metric in METRICS:
            diffs = fold_differences(by_seed, {s: b for s, (_, b) in bases.items()}, metric=metric)
            rows.append({"run": f"{label} - {base_label}", "metric": metric.upper(),
                         **interval(diffs, better_sign(metric))})
    return paired, rows


def _print_intervals(rows: list[dict]) -> None:
    from rich.console import Console
    from rich.table import Table

    from learners.claims import interval_text, unit_text

    tab = Table(title="overall, run - versus: mean [95 % t-interval], minimum detectable difference (80 % power); "
                      "verdict on 'the --versus run is better' (docs/claims.md)")
    for column in ("difference", "metric", "mean [95 % CI]", "MDE", "verdict", "unit"):
        tab.add_column(column, justify="right" if column in ("mean [95 % CI]", "MDE") else "left")
    for r in rows:
        tab.add_row(r["run"], r["metric"], interval_text(r), f"{r['mde']:.3f}" if r["mde"] == r["mde"] else "--",
                    r["verdict"], unit_text(r))
    Console(width=250).print(tab)


def _label(run: Path) -> str:
    from learners.protocol import load_config

    cfg = load_config(run)
    order = ",".join(cfg.domains) if cfg.domains else cfg.order
    options = "".join(f" {k}={v}" for k, v in sorted(cfg.method_options.items()))
    return f"{run.name} [{cfg.arch} {cfg.method}{options} {cfg.strategy} {order}]"


def _print_rows(rows, layout: str = "paper"):
    from rich.console import Console
    from rich.table import Table

    from learners.metrics import comparison_table, paper_table

    make = comparison_table if layout == "comparison" else paper_table
    frame = make({label: summary["summary"] for label, summary in rows})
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


def _ints(option: str, text: str) -> list[int]:
    try:
        values = [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise typer.BadParameter(f"{option}: expected comma-separated integers, got {text!r}") from None
    if not values or min(values) < 1:
        raise typer.BadParameter(f"{option}: expected positive integers, got {text!r}")
    return values


def pretrain(
    out: Path = typer.Option(..., "--out", help="Output folder: corpus/, checkpoint.pt, encoder.pt, encoder.json."),
    *, domains: str = typer.Option(",".join(EXTRA_DOMAINS),
                                help="Corpus domains (keep them outside the sequences you evaluate on)."),
    per_domain: int = typer.Option(400, help="Scenes per domain."),
    seed: int = typer.Option(1000, help="Corpus seed (keep it apart from every evaluation set's seed)."),
    size: str = typer.Option("128x72", help="Training resolution WIDTHxHEIGHT (match the train --size)."),
    epochs: int = typer.Option(6, help="Epochs over the corpus (three views per scene)."),
    batch_size: int = typer.Option(32, help="Batch size."),
    lr: float = typer.Option(0.002, help="Peak learning rate (one-cycle schedule)."),
    layout_weight: float = typer.Option(1.0, help="Weight of the scene-layout targets (where the agents are "
                                                  "relative to the robot) on the pooled features; 0: none."),
    style: str = typer.Option("textured", help="The corpus's look: textured | flat (as generate --style)."),
    workers: int = typer.Option(2, help="Rendering processes."),
    threads: int = typer.Option(0, help="torch CPU threads (0: torch's default)."),
    quiet: bool = typer.Option(False, help="No progress bars."),
) -> None:
    """Pretrain the MobileNetV2 encoder on rendered scenes (per-pixel classes and depth), ImageNet's stand-in."""
    from learners.pretrain import PretrainConfig
    from learners.pretrain import pretrain as run

    from edd_sim.scene.spec import SpecError, resolve_domains

    try:
        chosen = tuple(resolve_domains(domains))
    except SpecError as exc:
        _fail(exc)
    cfg = PretrainConfig(domains=chosen, per_domain=per_domain,
                         seed=seed, size=_size(size), epochs=epochs, batch_size=batch_size, lr=lr,
                         layout_weight=layout_weight, style=style, workers=workers,
                         threads=threads)
    from edd_sim.guard import interruptible

    try:
        with interruptible(f"the rendered corpus and finished epochs are kept in {out}: run the same command "
                           "again to resume"):
            run(cfg, out, progress=not quiet)
    except _errors() as exc:
        _fail(exc)


def curve(
    data: Path = typer.Argument(..., help="Dataset root (rendered: with sidecars, for the ceiling and oracle rows)."),
    *, out: Path = typer.Option(..., "--out", help="Output folder: runs/<point>/, curve.csv, curve.png."),
    per_domain: str = typer.Option("60,200,600", help="Images per domain, one point each."),
    sizes: str = typer.Option("128x72", "--size", help="Training sizes WIDTHxHEIGHT, comma-separated."),
    weights: str = typer.Option("none,sim", help="Encoder inits, comma-separated (none | sim | imagenet | PATH)."),
    regime: str = typer.Option("cl", help="cl | ft | joint."),
    arch: str = typer.Option("dual", help="dual | single."),
    order: str = typer.Option("default", help="A named order of scenes/sequences.yaml."),
    folds: int = typer.Option(2, help="Cross-validation folds."),
    epochs: int = typer.Option(12, help="Maximum epochs per domain."),
    patience: int = typer.Option(4, help="Early-stopping patience (epochs)."),
    min_delta: float = typer.Option(0.003, help="Early stopping: the least validation-loss drop that counts "
                                    "(the paper: 0.003)."),
    lr: float = typer.Option(0.003, help="Adam learning rate."),
    buffer: int = typer.Option(60, help="Replay buffer size (cl)."),
    freeze_blocks: int = typer.Option(0, help="MobileNetV2 blocks kept frozen for pretrained inits (random "
                                      "encoders are always trained whole)."),
    seed: int = typer.Option(42, help="Seed."),
    threads: int = typer.Option(0, help="torch CPU threads (0: torch's default)."),
    quiet: bool = typer.Option(False, help="No progress bars."),
) -> None:
    """Learning curves: EDD at several data sizes, training sizes and encoder inits, with the reference rows."""
    from learners.curve import run_curve
    from learners.protocol import RunConfig

    base = RunConfig(data=str(data), regime=regime, arch=arch, strategy="nodec" if arch == "single" else "bbox",
                     order=order, folds=folds, epochs=epochs, patience=patience, min_delta=min_delta, lr=lr,
                     buffer=buffer, seed=seed, threads=threads, freeze_blocks=freeze_blocks)
    try:
        table = run_curve(base, _ints("--per-domain", per_domain),
                          sizes=[_size(s) for s in sizes.split(",") if s.strip()],
                          weights=[w.strip() for w in weights.split(",") if w.strip()], out=out, progress=not quiet)
    except _errors() as exc:
        _fail(exc)
    typer.echo(table.to_string(index=False, float_format=lambda v: f"{v:.3f}"))


def sweep_command(
    spec: str = typer.Argument(..., help="A sweep spec (YAML), or a shipped one by name: demo, paper, claims, "
                               "calibration (scenes/sweeps/)."),
    *, out: Optional[Path] = typer.Option(None, "--out", help="Output folder: runs/<trial>/, trials.csv, results.md "
                                       "(default: out/sweeps/<spec name>)."),
    address: Optional[str] = typer.Option(None, help="Ray cluster: HOST:PORT of its head, ray://HOST:PORT or auto "
                                          "(default: a local Ray on this machine's CPUs)."),
    data: Optional[Path] = typer.Option(None, help="Dataset root replacing the spec's data section."),
    data_seeds: Optional[str] = typer.Option(None, "--data-seeds", help="Comma-separated seeds S1,S2,...: render "
                                             "one dataset per seed (OUT/data-s<S>, replacing the spec's generate "
                                             "seed) and run every trial on each (<trial>_s<S>)."),
    only: Optional[str] = typer.Option(None, "--only", help="Only the trials whose name matches this shell pattern "
                                       "(demo_*, *edd-cl_s61): one part of a large sweep."),
    dry_run: bool = typer.Option(False, "--dry-run", help="List the trials and their settings, run nothing."),
    quiet: bool = typer.Option(False, help="No progress output."),
) -> None:
    """Run a grid of train runs (orders, regimes, architectures, strategies, seeds, ...) as Ray Tune trials."""
    from edd_sim.guard import interruptible

    from .sweep import run_sweep
    from .sweep_spec import SweepError, load_sweep, select

    try:
        sweep = load_sweep(spec, data=str(data) if data else None,
                           data_seeds=_seed_list(data_seeds) if data_seeds is not None else None)
        if only is not None:
            sweep = select(sweep, only)
    except SweepError as exc:
        _fail(exc)
    out = out or Path("out") / "sweeps" / sweep.name
    if dry_run:
        for trial in sweep.trials:
            typer.echo(f"{trial.name:40} {' '.join(f'{k}={v}' for k, v in trial.axes.items())}")
        typer.echo(f"{len(sweep.trials)} trial(s) into {out}/runs/ ({sweep.cpu:g} CPU, {sweep.gpu:g} GPU each)")
        return
    try:
        with interruptible(f"finished trials are kept in {out}: run the same command again to go on"):
            summary = run_sweep(sweep, out, address=address, log=typer.echo, progress=not quiet)
    except _errors() as exc:
        _fail(exc)
    if summary["failed"]:
        raise typer.Exit(1)


def _seed_list(text: str) -> list[int]:
    """``--data-seeds 11,12,13``: distinct integers >= 0 (SweepError otherwise)."""
    from .sweep_spec import SweepError

    try:
        seeds = [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise SweepError(f"--data-seeds: expected comma-separated integers like 11,12,13, got {text!r}") from None
    if not seeds or min(seeds) < 0 or len(set(seeds)) != len(seeds):
        raise SweepError(f"--data-seeds: expected distinct integers >= 0, got {text!r}")
    return seeds

"""The ``edd-sim`` command line. Each command is a thin wrapper over a library function.

Heavy imports (torch, sapien, rerun) happen inside the commands so that
``edd-sim --help`` stays instant.
"""

from __future__ import annotations

import sys
from pathlib import Path

import typer

app = typer.Typer(
    name="edd-sim",
    help="Scene generator and evaluator for EDD: render social scenes in SAPIEN, label them, "
    "train and probe the dual-branch continual learner.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
)


def _fail(message: str) -> None:
    typer.secho(f"error: {message}", fg=typer.colors.RED, err=True)
    raise typer.Exit(2)


@app.command()
def doctor() -> None:
    """Report what works here and what is missing (renderer, torch, weights, viewer, segmenters)."""
    from .doctor import run_checks

    failed = False
    for check in run_checks():
        mark = "ok " if check.ok else ("MISSING" if check.required else "absent ")
        typer.echo(f"[{mark:7}] {check.name}: {check.detail}")
        failed |= check.required and not check.ok
    raise typer.Exit(1 if failed else 0)


@app.command()
def domains() -> None:
    """List the domains and their spec files."""
    from .spec import SpecError, get_spec, spec_files

    try:
        for domain, path in spec_files().items():
            spec = get_spec(domain)
            typer.echo(f"{domain:14} {spec.style:7} {path}\n{'':14} {spec.description}")
    except SpecError as exc:
        _fail(str(exc))


@app.command()
def render(
    domain: str = typer.Option(..., help="Domain id (see `edd-sim domains`)."),
    n: int = typer.Option(4, min=1, help="Number of scenes."),
    seed: int = typer.Option(0, help="Base seed: scene i uses scene_seed(seed, domain, i)."),
    out: Path = typer.Option(Path("out/render"), help="Output folder."),
    size: str = typer.Option("256x144", help="WIDTHxHEIGHT, up to 1920x1080."),
) -> None:
    """Render scenes of one domain for quick looks: RGB, instance map and SceneConfig JSON."""
    from .quicklook import render_scenes
    from .render import parse_size
    from .spec import SpecError, get_spec

    try:
        spec = get_spec(domain)
        width, height = parse_size(size)
        written = render_scenes(spec, n, seed, out, width, height)
    except (SpecError, ValueError) as exc:
        _fail(str(exc))
    typer.echo(f"wrote {len(written)} scenes to {out}/ (rgb/, instances/, scenes/); contact sheet: {out}/contact-sheet.png")


@app.command()
def generate(
    out: Path = typer.Option(..., help="Dataset root; written as OUT/Rendered/<Robot>/..."),
    domains: str = typer.Option("Home,BigOffice-2,BigOffice-3,Hallway,MeetingRoom,SmallOffice", help="Comma-separated domain ids."),
    per_domain: int = typer.Option(20, min=1, help="Images per domain."),
    seed: int = typer.Option(0, help="Dataset seed."),
    size: str = typer.Option("256x144", help="WIDTHxHEIGHT."),
    workers: int = typer.Option(1, min=1, help="Worker processes, each with its own SAPIEN scene."),
    robot: str = typer.Option("Pepper", help="Robot name used in IMAGE_ID and folder names."),
    backend: str = typer.Option("local", help="local (worker processes) | ray (scenes as Ray tasks; the [ray] "
                                "extra): the same dataset byte for byte."),
    address: str = typer.Option(None, help="Ray cluster to use with --backend ray: HOST:PORT of its head, "
                                "ray://HOST:PORT or auto (default: a local Ray of --workers CPUs)."),
) -> None:
    """Render and label a dataset in the real datasets' layout (resumable)."""
    from .generate import generate as run
    from .guard import interruptible
    from .render import parse_size
    from .spec import SpecError

    try:
        width, height = parse_size(size)
        with interruptible(f"finished scenes are kept in {out}: run the same command again to resume"):
            collection = run([d.strip() for d in domains.split(",") if d.strip()], per_domain, seed, out, width,
                             height, workers, robot, backend=backend, address=address)
    except (SpecError, ValueError) as exc:
        _fail(str(exc))
    typer.echo(f"dataset: {collection} (summary: edd-sim info {out}; browse: edd-sim view {out})")


@app.command()
def info(data: Path = typer.Argument(..., help="Dataset root (real or rendered)."),
         robot: str = typer.Option(None, help="Only this robot's images (e.g. Pepper).")) -> None:
    """Summarise a dataset: images per domain, score means and SDs, rater counts, norms vs Home."""
    from .dataset import DatasetError, image_warnings, load_dataset
    from .info import render_text, summarise

    try:
        table = load_dataset(data, robot=robot)
        warnings = image_warnings(table)
    except DatasetError as exc:
        _fail(str(exc))
    for warning in warnings:
        typer.secho(f"warning: {warning}", fg=typer.colors.YELLOW, err=True)
    typer.echo(render_text(summarise(table)))


@app.command()
def realism(
    real_dir: Path = typer.Argument(..., help="Real frames: a MannersDB+/OfficeDB root, or any folder of .png/.jpg "
                                    "(sub-folders = domains)."),
    data: Path = typer.Argument(..., help="Rendered dataset root (edd-sim generate's --out)."),
    out: Path = typer.Option(Path("out/realism"), help="Where realism.csv, realism-images.csv and realism.md go."),
    width: int = typer.Option(256, help="Statistics on images resized to this width (pixels)."),
    detectors: str = typer.Option("hog,mediapipe", help="People detectors to run on both: hog, mediapipe "
                                  "(comma-separated) or none."),
    real_boxes: Path = typer.Option(None, help="CSV of the real frames' agents: image,x1,y1,x2,y2[,kind]; gives "
                                    "their box heights and what the detectors find."),
) -> None:
    """Image statistics of rendered frames beside real ones, per domain: texture, saturation, colours, spectrum,
    agent sizes, detectors (docs/realism.md)."""
    from .realism import RealismError, compare, parse_detectors

    try:
        paths = compare(real_dir, data, out, width, parse_detectors(detectors), real_boxes, log=typer.echo)
    except RealismError as exc:
        _fail(str(exc))
    typer.echo(paths["markdown"].read_text().split("\n\n", 2)[-1])
    typer.echo(f"written: {paths['table']}, {paths['images']}, {paths['markdown']}")


from .demo import DemoConfig as _DemoConfig  # noqa: E402  (plain dataclass; no heavy imports)

_DEMO = _DemoConfig()


@app.command()
def demo(
    out: Path = typer.Option(_DEMO.out, help="Where everything goes."),
    per_domain: int = typer.Option(_DEMO.per_domain, min=6, help="Rendered images per domain."),
    seed: int = typer.Option(_DEMO.seed, help="Seed of the rendered sequence."),
    workers: int = typer.Option(_DEMO.workers, min=1, help="Render workers."),
    data: Path = typer.Option(None, help="Real MannersDB+/OfficeDB root: train on it instead of rendered data."),
    folds: int = typer.Option(_DEMO.folds, min=2, help="Cross-validation folds."),
    epochs: int = typer.Option(_DEMO.epochs, min=1, help="Maximum epochs per domain."),
    weights: str = typer.Option(_DEMO.weights, help="Encoder init: auto (imagenet if its file is here, else the "
                                "shipped sim-pretrained encoder) | imagenet | sim | none | PATH."),
) -> None:
    """The main job on a built-in default: generate, train, evaluate, stress, probe, report."""
    from .demo import run_demo
    from .guard import interruptible

    from learners.cli import _errors

    from .generate import GenerateError

    try:
        with interruptible(f"finished steps are kept in {out}: run the same command again to resume"):
            written = run_demo(_DemoConfig(out=out, per_domain=per_domain, seed=seed, workers=workers, data=data,
                                           folds=folds, epochs=epochs, weights=weights), log=typer.echo)
    except (*_errors(), GenerateError) as exc:
        _fail(str(exc))
    typer.echo("\nwritten:")
    for name, path in written.items():
        typer.echo(f"  {name:14} {path}")
    bin_dir = Path(sys.executable).parent  # the venv's scripts, also when it is not activated
    typer.echo(f"\nread {written['report']}; browse the run in Rerun: {bin_dir / 'rerun'} {written['recording']}  "
               f"(or: {bin_dir / 'edd-sim'} view {written['run edd-cl']} --web)")


# Commands that live beside the code they drive; each imports torch, sapien or rerun inside itself.
from learners import cli as _learners_cli  # noqa: E402
from viz.cli import view as _view  # noqa: E402

from .probe import probe_command as _probe  # noqa: E402
from .segmentation import cli as _segmentation_cli  # noqa: E402
from .sequence import sequence_command as _sequence  # noqa: E402
from .shifts import shifts_command as _shifts  # noqa: E402
from learners.sweep import sweep_command as _sweep  # noqa: E402  (Ray is imported inside the command)

for _name, _command in {
    "train": _learners_cli.train, "evaluate": _learners_cli.evaluate, "table": _learners_cli.table,
    "pretrain": _learners_cli.pretrain, "curve": _learners_cli.curve,
    "segment": _segmentation_cli.segment, "stress": _segmentation_cli.stress,
    "sequence": _sequence, "shifts": _shifts, "probe": _probe, "view": _view, "sweep": _sweep,
}.items():
    app.command(_name)(_command)


def main() -> None:
    app()


if __name__ == "__main__":
    main()

"""The ``edd-sim`` command line. Each command is a thin wrapper over a library function.

Heavy imports (torch, sapien, rerun) happen inside the commands so that
``edd-sim --help`` stays instant.
"""

from __future__ import annotations

import functools
import sys
from pathlib import Path

import typer

from edd_sim.errors import USER_ERRORS, EddSimError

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


@app.callback()
def _options(ctx: typer.Context,
             specs: list[Path] = typer.Option([], "--specs", metavar="DIR",
                                              help="A folder of your own domain specs, searched before the shipped "
                                              "ones (repeatable; EDD_SIM_SCENES does the same).")) -> None:
    # The command runs with its own spec search (edd_sim.scene.spec.using_specs): the --specs folders, then
    # EDD_SIM_SCENES, then the shipped specs, plus the spec files its options name; it ends with the command.
    from edd_sim.scene.spec import SpecError, current_search, using_specs

    try:
        ctx.with_resource(using_specs(current_search().with_dirs(specs)))
    except SpecError as exc:
        _fail(str(exc))


@app.command()
def doctor() -> None:
    """Report what works here and what is missing (renderer, torch, weights, viewer, segmenters)."""
    from edd_sim.doctor import run_checks

    failed = False
    for check in run_checks():
        mark = "ok " if check.ok else ("MISSING" if check.required else "absent ")
        typer.echo(f"[{mark:7}] {check.name}: {check.detail}")
        failed |= check.required and not check.ok
    raise typer.Exit(1 if failed else 0)


@app.command()
def domains() -> None:
    """List the domains and the spec file each comes from (shipped, --specs / EDD_SIM_SCENES)."""
    from edd_sim.resources import scenes_dir
    from edd_sim.scene.spec import SpecError, get_spec, spec_files

    try:
        for domain, path in spec_files().items():
            spec = get_spec(domain)
            origin = "shipped" if path.parent.resolve() == scenes_dir().resolve() else "user"
            typer.echo(f"{domain:14} {spec.style:7} {origin:7} {path}\n{'':14} {spec.description}")
    except SpecError as exc:
        _fail(str(exc))


@app.command()
def render(
    domain: str = typer.Option(..., help="Domain id (see `edd-sim domains`) or a spec file."),
    *, n: int = typer.Option(4, min=1, help="Number of scenes."),
    seed: int = typer.Option(0, help="Base seed: scene i uses scene_seed(seed, domain, i)."),
    out: Path = typer.Option(Path("out/render"), help="Output folder."),
    size: str = typer.Option("256x144", help="WIDTHxHEIGHT, up to 1920x1080."),
    style: str = typer.Option("textured", help="textured | flat (see docs/look.md)."),
    exposure: float = typer.Option(0.0, help="Stops brighter (> 0) or darker (< 0) than the look's own, -4 to 4 "
                                   "(docs/look.md)."),
) -> None:
    """Render scenes of one domain for quick looks: RGB, instance map and SceneConfig JSON."""
    from edd_sim.quicklook import render_scenes
    from edd_sim.scene.render import Renderer, parse_size
    from edd_sim.scene.spec import get_spec, resolve_domain
    from edd_sim.scene.surfaces import check_exposure, check_style

    try:
        spec = get_spec(resolve_domain(domain, "--domain"))
        height, width = parse_size(size)
        renderer = Renderer(width, height, style=check_style(style), exposure=check_exposure(exposure))
        written = render_scenes(spec, n, seed=seed, out=out, width=width, height=height, renderer=renderer)
    except USER_ERRORS as exc:
        _fail(str(exc))
    typer.echo(f"wrote {len(written)} scenes to {out}/ (rgb/, instances/, scenes/); contact sheet: {out}/contact-sheet.png")


@app.command()
def generate(
    out: Path = typer.Option(..., help="Dataset root; written as OUT/Rendered/<Robot>/..."),
    *, domains: str = typer.Option("Home,BigOffice-2,BigOffice-3,Hallway,MeetingRoom,SmallOffice",
                                help="Comma-separated domain ids or spec files (my/crowded.yaml)."),
    per_domain: int = typer.Option(20, min=1, help="Images per domain."),
    seed: int = typer.Option(0, help="Dataset seed."),
    size: str = typer.Option("256x144", help="WIDTHxHEIGHT."),
    workers: int = typer.Option(1, min=1, help="Worker processes, each with its own SAPIEN scene."),
    robot: str = typer.Option("Pepper", help="Robot name used in IMAGE_ID and folder names."),
    raters: int = typer.Option(3, min=1, help="Simulated raters per image (the real datasets average about 3)."),
    backend: str = typer.Option("local", help="local (worker processes) | ray (scenes as Ray tasks; the [ray] "
                                "extra): the same dataset byte for byte."),
    address: str = typer.Option(None, help="Ray cluster to use with --backend ray: HOST:PORT of its head, "
                                "ray://HOST:PORT or auto (default: a local Ray of --workers CPUs)."),
    style: str = typer.Option("textured", help="textured (procedural materials, shadows, lamps) | flat (one "
                              "colour per part: the frames of earlier versions). Labels are the same."),
    exposure: float = typer.Option(0.0, help="Stops brighter (> 0) or darker (< 0) than the look's own, -4 to 4; "
                                   "recorded in the manifest (docs/look.md). Labels are the same."),
) -> None:
    """Render and label a dataset in the real datasets' layout (resumable)."""
    from edd_sim.data.generate import generate as run
    from edd_sim.guard import interruptible
    from edd_sim.scene.render import parse_size
    from edd_sim.scene.spec import resolve_domains

    try:
        height, width = parse_size(size)
        chosen = resolve_domains(domains)
        with interruptible(f"finished scenes are kept in {out}: run the same command again to resume"):
            collection = run(chosen, per_domain, seed=seed, out=out, width=width, height=height, workers=workers,
                             robot=robot, backend=backend, address=address, n_raters=raters, style=style,
                             exposure=exposure)
    except USER_ERRORS as exc:
        _fail(str(exc))
    typer.echo(f"dataset: {collection} (summary: edd-sim info {out}; browse: edd-sim view {out})")


@app.command()
def info(data: Path = typer.Argument(..., help="Dataset root (real or rendered)."),
         robot: str = typer.Option(None, help="Only this robot's images (e.g. Pepper).")) -> None:
    """Summarise a dataset: images per domain, score means and SDs, rater counts, norms vs Home."""
    from edd_sim.data.dataset import DatasetError, image_warnings, load_dataset
    from edd_sim.data.info import render_text, summarise

    try:
        table = load_dataset(data, robot=robot)
        warnings = image_warnings(table)
    except DatasetError as exc:
        _fail(str(exc))
    for warning in warnings:
        typer.secho(f"warning: {warning}", fg=typer.colors.YELLOW, err=True)
    typer.echo(render_text(summarise(table)))


@app.command()
def export(data: Path = typer.Argument(..., help="Dataset root (real or rendered)."),
           *, out: Path = typer.Argument(..., help="An empty or new folder for the shards and the card README.md."),
           format: str = typer.Option(..., "--format", help="hf (Parquet shards for Hugging Face datasets) or "
                                      "webdataset (tar shards)."),
           shard_mb: float = typer.Option(256.0, help="Close a shard once it would pass this many megabytes."),
           robot: str = typer.Option(None, help="Only this robot's images (e.g. Pepper)."),
           license: str = typer.Option(None, help="The card's licence id (default: mit for rendered data, the "
                                       "licence of edd-sim that made it; other for real data)."),
           overwrite: bool = typer.Option(False, help="Empty OUT first when it is not empty.")) -> None:
    """Export a dataset as Hugging Face Parquet or WebDataset shards with a dataset card (docs/interop.md)."""
    from edd_sim.data.export import export as export_data

    try:
        shards = export_data(data, out, fmt=format, shard_mb=shard_mb, robot=robot, license=license,
                             overwrite=overwrite)
    except USER_ERRORS as exc:
        _fail(str(exc))
    typer.echo(f"written: {len(shards)} shard(s) and the card {out / 'README.md'}")


@app.command()
def realism(
    real_dir: Path = typer.Argument(..., metavar="[REAL_DIR] DATA",
                                    help="Real frames (a MannersDB+/OfficeDB root, or any folder of .png/.jpg; "
                                    "sub-folders = domains), then the rendered dataset root; DATA alone: the "
                                    "rendered frames against --target only."),
    *, data: Path = typer.Argument(None, hidden=True),
    out: Path = typer.Option(Path("out/realism"), help="Where realism.csv, realism-channels.csv, realism-images.csv "
                             "and realism.md go."),
    width: int = typer.Option(256, help="Statistics on images resized to this width (pixels)."),
    detectors: str = typer.Option("hog,mediapipe", help="People detectors to run on both: hog, mediapipe "
                                  "(comma-separated) or none."),
    real_boxes: Path = typer.Option(None, help="CSV of the real frames' agents: image,x1,y1,x2,y2[,kind]; gives "
                                    "their box heights and what the detectors find."),
    target: str = typer.Option("custom-norm", help="Pixel mean and SD per channel to compare with: custom-norm (the "
                               "real datasets' own, from the paper's code) or mR,mG,mB,sR,sG,sB (0-1)."),
) -> None:
    """Image statistics of rendered frames beside real ones, per domain: texture, saturation, colours, spectrum,
    agent sizes, detectors, and each channel's mean and SD against a target (docs/realism.md)."""
    from edd_sim.probe.realism import RealismError, compare, parse_detectors

    if data is None:  # one folder: the rendered dataset, no real frames
        real_dir, data = None, real_dir
    try:
        paths = compare(real_dir, data, out=out, width=width, detectors=parse_detectors(detectors),
                        real_boxes=real_boxes, log=typer.echo,
                        target=target)
    except RealismError as exc:
        _fail(str(exc))
    typer.echo(paths["markdown"].read_text().split("\n\n", 2)[-1])
    typer.echo(f"written: {paths['table']}, {paths['channels']}, {paths['images']}, {paths['markdown']}")


from edd_sim.demo import DemoConfig as _DemoConfig  # noqa: E402  (plain dataclass; no heavy imports)

_DEMO = _DemoConfig()


@app.command()
def demo(
    out: Path = typer.Option(_DEMO.out, help="Where everything goes."),
    *, per_domain: int = typer.Option(_DEMO.per_domain, min=6, help="Rendered images per domain."),
    seed: int = typer.Option(_DEMO.seed, help="Seed of the rendered sequence."),
    workers: int = typer.Option(_DEMO.workers, min=1, help="Render workers."),
    data: Path = typer.Option(None, help="Real MannersDB+/OfficeDB root: train on it instead of rendered data."),
    folds: int = typer.Option(_DEMO.folds, min=2, help="Cross-validation folds."),
    epochs: int = typer.Option(_DEMO.epochs, min=1, help="Maximum epochs per domain."),
    weights: str = typer.Option(_DEMO.weights, help="Encoder init: auto (imagenet if its file is here, else the "
                                "shipped sim-pretrained encoder) | imagenet | sim | none | PATH."),
    train_workers: int = typer.Option(_DEMO.train_workers, min=1, help="Runs trained at once, one process and one "
                                      "torch thread each (1: one after another with torch's threads)."),
) -> None:
    """The main job on a built-in default: generate, train, evaluate, stress, probe, report."""
    from edd_sim.demo import run_demo
    from edd_sim.guard import interruptible

    try:
        with interruptible(f"finished steps are kept in {out}: run the same command again to resume"):
            written = run_demo(_DemoConfig(out=out, per_domain=per_domain, seed=seed, workers=workers, data=data,
                                           folds=folds, epochs=epochs, weights=weights,
                                           train_workers=train_workers), log=typer.echo)
    except USER_ERRORS as exc:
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

from edd_sim.probe.run import probe_command as _probe  # noqa: E402
from edd_sim.segmentation import cli as _segmentation_cli  # noqa: E402
from edd_sim.data.sequence import sequence_command as _sequence  # noqa: E402
from edd_sim.probe.shifts import shifts_command as _shifts  # noqa: E402


for _name, _command in {
    "train": _learners_cli.train, "evaluate": _learners_cli.evaluate, "table": _learners_cli.table,
    "pretrain": _learners_cli.pretrain, "curve": _learners_cli.curve,
    "segment": _segmentation_cli.segment, "stress": _segmentation_cli.stress,
    "sequence": _sequence, "shifts": _shifts, "probe": _probe, "view": _view, "sweep": _learners_cli.sweep_command,
}.items():
    app.command(_name)(_command)


def _one_line_os_errors(command):
    """A user error (:class:`edd_sim.errors.EddSimError`), a full disk, a quota, a read-only filesystem or a
    refused permission ends any command in one line (exit 2), the output folder named when the OS does not
    name the file."""
    @functools.wraps(command)
    def run(*args, **kwargs):
        from edd_sim.guard import os_error_message

        try:
            return command(*args, **kwargs)
        except EddSimError as exc:
            _close_bars()
            _fail(str(exc))
        except OSError as exc:
            message = os_error_message(exc, kwargs.get("out"))
            if message is None:
                raise
            _close_bars()
            _fail(message)

    return run


def _close_bars() -> None:
    from tqdm import tqdm

    for bar in list(getattr(tqdm, "_instances", ())):  # a progress bar ends its line first
        bar.close()


for _info in app.registered_commands:
    _info.callback = _one_line_os_errors(_info.callback)


def main() -> None:
    app()


if __name__ == "__main__":
    main()

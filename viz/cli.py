"""``edd-sim view DATA|RUN``: open a dataset or a run folder in the Rerun viewer.

Registered in :mod:`edd_sim.cli` as ``app.command("view")(view)``; rerun is imported
inside the command so ``edd-sim --help`` stays instant.
"""

from __future__ import annotations

import os
import shutil
import sys
import time
from pathlib import Path
from typing import List, Optional
from urllib.parse import quote

import typer


def _fail(message: str, code: int = 2) -> None:
    typer.secho(f"error: {message}", fg=typer.colors.RED, err=True)
    raise typer.Exit(code)


def has_display() -> bool:
    """Whether a native window can open here (Linux needs DISPLAY or WAYLAND_DISPLAY)."""
    if sys.platform.startswith("linux"):
        return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    return True


def viewer_executable() -> str | None:
    """The ``rerun`` viewer binary: beside this Python (the venv's bin) or on PATH."""
    local = Path(sys.executable).parent / ("rerun.exe" if os.name == "nt" else "rerun")
    return str(local) if local.is_file() else shutil.which("rerun")


def view(
    target: Path = typer.Argument(..., help="A dataset root (real or rendered) or a run folder (config.yaml, ...)."),
    save: Optional[Path] = typer.Option(None, "--save", help="Write a recording (.rrd) instead of opening a viewer."),
    web: bool = typer.Option(False, "--web", help="Serve the web viewer on localhost and print its address."),
    strategy: Optional[str] = typer.Option(None, help="Decomposition strategy of the views: bbox | silhouette | "
                                           "closeup | nodec (default bbox; a run uses its own)."),
    detections: Optional[List[Path]] = typer.Option(None, "--detections", help="A Detections file (.npz) to show "
                                                    "beside the ground truth; repeatable (datasets)."),
    robot: Optional[str] = typer.Option(None, help="Only this robot's images (datasets)."),
    limit: Optional[int] = typer.Option(None, min=1, help="Log only the first N images."),
    port: int = typer.Option(9090, help="Web viewer port (--web)."),
    grpc_port: int = typer.Option(9876, help="gRPC port the web viewer reads from (--web)."),
    serve_seconds: float = typer.Option(0, hidden=True, help="--web: stop after this many seconds (0 = Ctrl-C)."),
) -> None:
    """Browse a dataset or a run in Rerun: frames, masks, views, scores; training curves and R."""
    if save is None and not web and not has_display():
        _fail("no display here (DISPLAY / WAYLAND_DISPLAY unset), so the native viewer cannot open.\n"
              f"  write a recording:  edd-sim view {target} --save out.rrd   (open it elsewhere: rerun out.rrd)\n"
              f"  or serve the web viewer:  edd-sim view {target} --web   (then open the printed address)")
    import rerun as rr
    from tqdm import tqdm

    from edd_sim.dataset import DatasetError, load_dataset
    from edd_sim.detections_io import load_detections

    from . import rerun_log as R

    if not target.exists():
        _fail(f"{target}: no such dataset or run folder")
    dets = {}
    for path in detections or []:
        try:
            mapping = load_detections(path)
        except (OSError, ValueError) as exc:
            _fail(f"--detections {path}: {exc}")
        dets[str(mapping.meta.get("source") or path.stem)] = mapping
    run = None
    if R.is_run(target):
        try:
            run = R.read_run(target)
        except (OSError, ValueError) as exc:
            _fail(f"{target}: {exc}")
        if strategy and strategy != run.config.get("strategy"):
            typer.echo(f"note: --strategy {strategy} ignored: a run's views use its own strategy "
                       f"({run.config.get('strategy')}), pools and decoy seed")
        if dets:
            typer.echo("note: --detections ignored for a run (it shows the detections it was trained with, if any)")
        data = run.config.get("data")
        images = bool(data) and Path(data).exists() and run.predictions is not None
        sources = ["run"] if images and run.config.get("detections") else []
        blueprint = R.run_blueprint(run, images=images, sources=sources)
        what = f"run {target}"
    else:
        try:
            table = load_dataset(target, robot=robot)
        except DatasetError as exc:
            _fail(str(exc))
        if limit is not None:
            table = table.head(limit)
        strategy = strategy or "bbox"
        from edd_sim.decomposition import STRATEGIES

        if strategy not in STRATEGIES:
            _fail(f"unknown strategy {strategy!r}; allowed: {', '.join(STRATEGIES)}")
        blueprint = R.dataset_blueprint(strategy, sources=list(dets))
        what = f"dataset {target} ({len(table)} images, strategy {strategy})"

    rec = R.new_recording()
    if save is not None:
        save.parent.mkdir(parents=True, exist_ok=True)
        rec.save(save, default_blueprint=blueprint)
    elif web:
        try:
            uri = rec.serve_grpc(grpc_port=grpc_port, default_blueprint=blueprint)
            rr.serve_web_viewer(web_port=port, open_browser=False, connect_to=uri)
        except Exception as exc:  # port in use, no web viewer in this build
            _fail(f"cannot serve the web viewer: {exc}")
        typer.echo(f"web viewer: http://localhost:{port}/?url={quote(uri, safe='')}\n"
                   f"  (gRPC: {uri}; a native viewer can connect with `rerun --connect {uri}`)")
    else:
        exe = viewer_executable()
        if exe is None:
            _fail("the rerun viewer binary was not found (beside this Python or on PATH); use --save or --web")
        rec.spawn(executable_path=exe, default_blueprint=blueprint)

    start = time.perf_counter()
    if run is not None:
        n = len(run.predictions["image_id"].unique()) if run.predictions is not None else 0
        bar = tqdm(total=min(n, limit or n), desc="logging run images", unit="img", leave=False)
        counts = R.log_run(run, rec, limit=limit, progress=bar.update, log=typer.echo)
        bar.close()
        counts.pop("run", None)
    else:
        bar = tqdm(total=len(table), desc="logging images", unit="img", leave=False)
        counts = R.log_dataset(table, rec, strategy, detections=dets, progress=bar.update)
        bar.close()
    rec.flush()
    elapsed = time.perf_counter() - start
    summary = ", ".join(f"{v} {k}" for k, v in counts.items())
    typer.echo(f"logged {what}: {summary} in {elapsed:.1f} s")
    if save is not None:
        rec.disconnect()
        typer.echo(f"wrote {save} (open it with: rerun {save})")
    elif web:
        typer.echo("serving; press Ctrl-C to stop")
        try:
            deadline = time.monotonic() + serve_seconds if serve_seconds > 0 else None
            while deadline is None or time.monotonic() < deadline:
                time.sleep(0.2)
        except KeyboardInterrupt:
            pass

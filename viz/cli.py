"""``edd-sim view DATA|RUN``: open a dataset or a run folder in the Rerun viewer.

Registered in :mod:`edd_sim.cli` as ``app.command("view")(view)``; rerun is imported
inside the command so ``edd-sim --help`` stays instant.
"""

from __future__ import annotations

import ipaddress
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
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


def server_executable() -> str | None:
    """The rerun binary itself (the venv's ``rerun`` is a Python wrapper that would outlive a kill of its child)."""
    try:
        import rerun_cli
    except ImportError:
        return viewer_executable()
    exe = Path(rerun_cli.__file__).parent / ("rerun.exe" if os.name == "nt" else "rerun")
    return str(exe) if exe.is_file() else viewer_executable()


LOOPBACK = "127.0.0.1"


def _is_loopback(address: str) -> bool:
    try:
        return address == "localhost" or ipaddress.ip_address(address).is_loopback
    except ValueError:
        return False


def _check_bind(address: str) -> str:
    try:
        ipaddress.ip_address(address)
    except ValueError:
        if address != "localhost":
            _fail(f"--bind {address!r}: expected an IP address such as 127.0.0.1 (this machine only), "
                  "0.0.0.0 (every IPv4 interface) or :: (every interface)")
    return LOOPBACK if address == "localhost" else address


def serve_web(exe: str, bind: str, *, port: int, grpc_port: int, origins=(), timeout: float = 20.0
              ) -> tuple[subprocess.Popen, str]:
    """Start the rerun binary as web viewer + gRPC server bound to ``bind``; returns (process, gRPC URL to log to).

    ``origins``: web pages besides localhost's that may read the gRPC server (CORS).

    The Python SDK's ``serve_grpc`` / ``serve_web_viewer`` (rerun-sdk 0.41) take no bind
    address and listen on every interface, so the server is the CLI's, which has
    ``--bind``. It dies with this process (also on ``kill -9``).
    """
    from edd_sim.guard import die_with_parent

    parent = os.getpid()
    command = [exe, "--serve-web", "--bind", bind, "--port", str(grpc_port), "--web-viewer-port", str(port)]
    for origin in origins:
        command += ["--cors-allow-origin", origin]
    log = tempfile.TemporaryFile()  # a file, not a pipe: a long-running server must never block on its log
    proc = subprocess.Popen(command, stdin=subprocess.DEVNULL, stdout=log, stderr=log,
                            preexec_fn=lambda: die_with_parent(parent))
    local = bind if bind not in ("0.0.0.0", "::") else LOOPBACK  # where this process reaches the server
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            log.seek(0)
            err = log.read().decode("utf-8", "replace").strip().splitlines()
            raise RuntimeError(f"the rerun server exited ({err[-1] if err else 'no message'})")
        try:
            with socket.create_connection((local, grpc_port), timeout=0.5), \
                    socket.create_connection((local, port), timeout=0.5):
                break
        except OSError:
            time.sleep(0.1)
    else:
        proc.kill()
        raise RuntimeError(f"the rerun server did not listen on ports {port} and {grpc_port} within {timeout:.0f} s")
    host = f"[{local}]" if ":" in local else local
    return proc, f"rerun+http://{host}:{grpc_port}/proxy"


def view(
    target: Path = typer.Argument(..., help="A dataset root (real or rendered) or a run folder (config.yaml, ...)."),
    *, save: Optional[Path] = typer.Option(None, "--save",
                                           help="Write a recording (.rrd) instead of opening a viewer."),
    web: bool = typer.Option(False, "--web", help="Serve the web viewer on localhost and print its address."),
    bind: str = typer.Option(LOOPBACK, "--bind", help="--web: the address to listen on (default 127.0.0.1: this "
                             "machine only; 0.0.0.0 serves the data to the network)."),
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
    if web:
        bind = _check_bind(bind)
    if save is None and not web and not has_display():
        _fail("no display here (DISPLAY / WAYLAND_DISPLAY unset), so the native viewer cannot open.\n"
              f"  write a recording:  edd-sim view {target} --save out.rrd   (open it elsewhere: rerun out.rrd)\n"
              f"  or serve the web viewer:  edd-sim view {target} --web   (then open the printed address)")
    from .rerun_blueprint import new_recording

    if not target.exists():
        _fail(f"{target}: no such dataset or run folder")
    shown = _read_target(target, strategy, _read_detections(detections or []), robot, limit)
    rec = new_recording()
    if save is not None:
        _save_recording(rec, save, shown, limit)
        return
    server = _connect_web(rec, shown.blueprint, bind, port, grpc_port) if web else _spawn_viewer(rec, shown.blueprint)
    try:
        _log_target(rec, shown.what, shown.run, shown.table, shown.strategy, shown.dets, limit)
    except BaseException:
        if server is not None:
            server.terminate()
        raise
    if web:
        _serve(rec, server, serve_seconds)


@dataclass(frozen=True)
class _Shown:
    """What ``view`` shows: a run or a dataset table (the other None), its blueprint and the views' strategy."""

    what: str  # the one line that names it in the log
    run: object  # viz.rerun_run.RunData
    table: object  # the dataset's rows (pandas.DataFrame)
    strategy: str | None  # the dataset's views' strategy (a run's views use the run's own)
    dets: dict  # source name -> Detections mapping shown beside the ground truth (datasets)
    blueprint: object


def _read_detections(paths: list[Path]) -> dict:
    """source name (the file's ``source`` meta, else its stem) -> the Detections mapping of each ``--detections``."""
    from edd_sim.data.detections_io import load_detections
    from edd_sim.errors import USER_ERRORS

    dets = {}
    for path in paths:
        try:
            mapping = load_detections(path)
        except USER_ERRORS as exc:
            _fail(f"--detections {path}: {exc}")
        dets[str(mapping.meta.get("source") or path.stem)] = mapping
    return dets


def _read_target(target: Path, strategy: str | None, dets: dict, robot: str | None, limit: int | None) -> _Shown:
    """The run folder or dataset at ``target`` read, with its blueprint; a run notes the options it ignores."""
    from .rerun_run import is_run

    if is_run(target):
        return _read_run_target(target, strategy, dets)
    return _read_dataset_target(target, strategy, dets, robot, limit)


def _read_run_target(target: Path, strategy: str | None, dets: dict) -> _Shown:
    """A run: its images are shown when its dataset is still there and it has predictions."""
    from edd_sim.errors import USER_ERRORS

    from .rerun_blueprint import run_blueprint
    from .rerun_run import read_run

    try:
        run = read_run(target)
    except USER_ERRORS as exc:
        _fail(f"{target}: {exc}")
    if strategy and strategy != run.config.get("strategy"):
        typer.echo(f"note: --strategy {strategy} ignored: a run's views use its own strategy "
                   f"({run.config.get('strategy')}), pools and decoy seed")
    if dets:
        typer.echo("note: --detections ignored for a run (it shows the detections it was trained with, if any)")
    data = run.config.get("data")
    images = bool(data) and Path(data).exists() and run.predictions is not None
    sources = ["run"] if images and run.config.get("detections") else []
    return _Shown(f"run {target}", run, None, strategy, dets, run_blueprint(run, images=images, sources=sources))


def _read_dataset_target(target: Path, strategy: str | None, dets: dict, robot: str | None,
                         limit: int | None) -> _Shown:
    """A dataset's rows (of ``robot`` only, the first ``limit``) and the views of ``strategy`` (default bbox)."""
    from edd_sim.data.dataset import DatasetError, load_dataset
    from edd_sim.views.decomposition import STRATEGIES

    from .rerun_blueprint import dataset_blueprint

    try:
        table = load_dataset(target, robot=robot)
    except DatasetError as exc:
        _fail(str(exc))
    if limit is not None:
        table = table.head(limit)
    strategy = strategy or "bbox"
    if strategy not in STRATEGIES:
        _fail(f"unknown strategy {strategy!r}; allowed: {', '.join(STRATEGIES)}")
    what = f"dataset {target} ({len(table)} images, strategy {strategy})"
    return _Shown(what, None, table, strategy, dets, dataset_blueprint(strategy, sources=list(dets)))


def _save_recording(rec, save: Path, shown: _Shown, limit: int | None) -> None:
    """Log everything into the recording file ``save``; a failed or interrupted run leaves no half-written file."""
    from edd_sim.io import atomic_path

    save.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(save) as partial:
        rec.save(partial, default_blueprint=shown.blueprint)
        _log_target(rec, shown.what, shown.run, shown.table, shown.strategy, shown.dets, limit)
        rec.disconnect()
    typer.echo(f"wrote {save} (open it with: rerun {save})")


def _spawn_viewer(rec, blueprint) -> None:
    """Open the native viewer and stream ``rec`` to it; no server to stop afterwards (None)."""
    exe = viewer_executable()
    if exe is None:
        _fail("the rerun viewer binary was not found (beside this Python or on PATH); use --save or --web")
    rec.spawn(executable_path=exe, default_blueprint=blueprint)
    return None


def _connect_web(rec, blueprint, bind: str, port: int, grpc_port: int) -> subprocess.Popen:
    """Start the web viewer's server on ``bind``, connect ``rec`` to it and print the page's address (a warning
    first when the address is not this machine only); returns the server process."""
    exe = server_executable()
    if exe is None:
        _fail("the rerun binary was not found (rerun_cli, beside this Python or on PATH); use --save")
    if not _is_loopback(bind):
        typer.secho(f"warning: --bind {bind}: the viewer and its data are served to every machine that can "
                    f"reach this one on ports {port} and {grpc_port}", fg=typer.colors.YELLOW, err=True)
    host = "localhost" if _is_loopback(bind) else (socket.gethostname() if bind in ("0.0.0.0", "::") else bind)
    host = f"[{host}]" if ":" in host else host
    page = f"http://{host}:{port}"
    try:
        server, uri = serve_web(exe, bind, port=port, grpc_port=grpc_port,
                                origins=() if _is_loopback(bind) else (page,))
    except RuntimeError as exc:  # port in use, no web viewer in this build
        _fail(f"cannot serve the web viewer: {exc}")
    rec.connect_grpc(uri, default_blueprint=blueprint)
    shown = f"rerun+http://{host}:{grpc_port}/proxy"  # as a browser reaches it
    typer.echo(f"web viewer: {page}/?url={quote(shown, safe='')}\n"
               f"  (gRPC: {shown}; a native viewer can connect with `rerun --connect {shown}`)")
    return server


def _serve(rec, server: subprocess.Popen, serve_seconds: float) -> None:
    """Keep serving until Ctrl-C, the server's exit or ``serve_seconds`` (0: no limit), then stop the server."""
    typer.echo("serving; press Ctrl-C to stop")
    try:
        deadline = time.monotonic() + serve_seconds if serve_seconds > 0 else None
        while (deadline is None or time.monotonic() < deadline) and server.poll() is None:
            time.sleep(0.2)
    except KeyboardInterrupt:
        pass
    finally:
        rec.disconnect()
        server.terminate()
        server.wait(10)


def _log_target(rec, what: str, run, table, strategy: str, dets: dict, limit: int | None) -> None:
    """Log the run (when given) or the dataset table into ``rec`` and flush it; an unreadable file met on
    the way ends the command with one line."""
    from tqdm import tqdm

    from edd_sim.data.dataset import DatasetError

    from .rerun_log import log_dataset
    from .rerun_run import log_run

    start = time.perf_counter()
    if run is not None:
        n = len(run.predictions["image_id"].unique()) if run.predictions is not None else 0
        bar = tqdm(total=min(n, limit or n), desc="logging run images", unit="img", leave=False)
    else:
        bar = tqdm(total=len(table), desc="logging images", unit="img", leave=False)
    try:
        if run is not None:
            counts = log_run(run, rec, limit=limit, progress=bar.update, log=typer.echo)
            counts.pop("run", None)
        else:
            counts = log_dataset(table, rec, strategy=strategy, detections=dets, progress=bar.update)
    except (DatasetError, OSError) as exc:  # a corrupt or vanished image, mask or sidecar
        bar.close()
        rec.disconnect()
        _fail(str(exc))
    bar.close()
    rec.flush()
    summary = ", ".join(f"{v} {k}" for k, v in counts.items())
    typer.echo(f"logged {what}: {summary} in {time.perf_counter() - start:.1f} s")

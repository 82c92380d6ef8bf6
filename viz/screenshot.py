"""Headless screenshots of the Rerun viewer (for the README and reports).

Starts the viewer binary with ``--headless`` (an offscreen window; no X server is
needed, only a Vulkan driver: Mesa's lavapipe works), opens a recording through
``rerun.experimental.ViewerClient``, moves the time cursor, waits for the views to
paint and saves a PNG shrunk to a palette image to keep it small::

    python -m viz.screenshot out.rrd docs/viewer.png --timeline image --sequence 3

``rerun FILE.rrd --screenshot-to PNG`` also exists, but it takes the picture after
a fixed number of frames, often before the recording has loaded (empty views).
"""

from __future__ import annotations

import io
import socket
import subprocess
import sys
import time
from pathlib import Path
from edd_sim.errors import EddSimError


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def shrink_png(png: bytes, max_bytes: int = 300_000, colors: int = 192) -> bytes:
    """Re-encode a PNG as an adaptive-palette PNG, fewer colours until it fits ``max_bytes``."""
    from PIL import Image

    image = Image.open(io.BytesIO(png)).convert("RGB")
    out = png
    for n in (colors, 128, 96, 64, 48, 32):
        buf = io.BytesIO()
        image.quantize(colors=n, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE).save(
            buf, format="PNG", optimize=True)
        out = buf.getvalue()
        if len(out) <= max_bytes:
            break
    return out


def screenshot(rrd: str | Path, out: str | Path, *, size: tuple[int, int] = (1600, 900), timeline: str | None = None,
               sequence: int | None = None, settle: float = 3.0, max_bytes: int = 300_000,
               executable: str | None = None, startup_timeout: float = 30.0) -> Path:
    """Open ``rrd`` in a headless viewer, set the time cursor, and write a small PNG to ``out``.

    ``sequence`` None with a ``timeline`` puts the cursor at that timeline's end.
    """
    from rerun.experimental import ViewerClient

    from .cli import viewer_executable

    exe = executable or viewer_executable()
    if exe is None:
        raise FileNotFoundError("the rerun viewer binary was not found (beside this Python or on PATH)")
    port = _free_port()
    proc = subprocess.Popen([exe, "--headless", "--port", str(port), "--window-size", f"{size[0]}x{size[1]}",
                             "--hide-welcome-screen"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        url = f"rerun+http://127.0.0.1:{port}/proxy"
        deadline = time.monotonic() + startup_timeout
        while True:
            try:
                client = ViewerClient.connect(url)
                client.get_state()
                break
            except Exception:
                if proc.poll() is not None or time.monotonic() > deadline:
                    raise RuntimeError(f"the headless viewer did not start (exit code {proc.poll()}); "
                                       "it needs a Vulkan driver (e.g. Mesa lavapipe)") from None
                time.sleep(0.2)
        client.open(str(Path(rrd).resolve()))
        state = client.get_state()
        if timeline is not None:
            if sequence is None:
                lines = {t.name: t for r in state.recordings for t in r.timelines}
                if timeline not in lines:
                    raise EddSimError(f"{rrd}: no timeline {timeline!r}; has {sorted(lines)}")
                sequence = int(lines[timeline].end)
            client.set_time(timeline, sequence=int(sequence), play_state="paused")
        time.sleep(settle)
        client.take_screenshot(max_size=max(size))  # the first paint after loading may be partial
        time.sleep(settle / 3)
        png = client.take_screenshot(max_size=max(size))
    finally:
        proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    from edd_sim.io import atomic_write

    atomic_write(out, shrink_png(png, max_bytes))
    return out


def main(argv: list[str] | None = None) -> None:
    import argparse

    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("rrd")
    p.add_argument("out")
    p.add_argument("--timeline")
    p.add_argument("--sequence", type=int)
    p.add_argument("--size", default="1600x900")
    p.add_argument("--settle", type=float, default=3.0)
    a = p.parse_args(argv)
    w, h = (int(v) for v in a.size.split("x"))
    path = screenshot(a.rrd, a.out, size=(w, h), timeline=a.timeline, sequence=a.sequence, settle=a.settle)
    print(f"wrote {path} ({path.stat().st_size // 1024} KB)")


if __name__ == "__main__":
    sys.exit(main())

"""Operating-system errors end a command in one line (exit 2, no traceback), naming the path, what happened
and how to go on, with nothing half-written: a real full disk and a read-only filesystem (tmpfs mounts, where
this process may mount: root on Linux), and an ENOSPC / EACCES injected at the writer everywhere."""

from __future__ import annotations

import errno
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from edd_sim.cli import app

sys.path.insert(0, str(Path(__file__).parent))
from fixtures import cli_error  # noqa: E402

runner = CliRunner()
GENERATE = ["generate", "--domains", "Home", "--size", "64x36"]


def _error(args) -> str:
    return cli_error(runner, app, args)


def _files(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*"))
            if p.is_file() and p.name not in ("manifest.json", ".edd-sim.lock")}


def _mount(path: Path, options: str) -> bool:
    path.mkdir(parents=True, exist_ok=True)
    if os.geteuid() != 0 or shutil.which("mount") is None:
        return False
    return subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(path)], capture_output=True).returncode == 0


@pytest.fixture
def tmpfs(tmp_path):
    """A 1 MiB tmpfs, or a skip where this process may not mount one (the injected tests below still run)."""
    mounted = []

    def make(name: str, options: str = "size=1m") -> Path:
        path = tmp_path / name
        if not _mount(path, options):
            pytest.skip("cannot mount a tmpfs here (needs root on Linux)")
        mounted.append(path)
        return path

    yield make
    for path in mounted:
        subprocess.run(["umount", "-l", str(path)], capture_output=True)


def test_a_real_full_disk_is_one_line_and_the_same_command_resumes_to_the_same_dataset(tmp_path, tmpfs):
    disk = tmpfs("disk")
    filler = disk / "filler"
    free = shutil.disk_usage(disk).free
    filler.write_bytes(bytes(free - 48 * 1024))  # ~48 KiB left: a few scenes fit, then the disk is full
    out = disk / "data"
    line = _error([*GENERATE, "--out", out, "--per-domain", "24"])
    assert "no space left on the device" in line and "run the same command again to resume" in line, line
    assert not list(out.rglob(".tmp")) and not [p for p in out.rglob("*") if p.name.startswith(".") and
                                                p.name != ".edd-sim.lock"], "a temporary was left"
    filler.unlink()
    res = runner.invoke(app, [str(a) for a in [*GENERATE, "--out", out, "--per-domain", "24"]])
    assert res.exit_code == 0, res.output
    whole = tmp_path / "whole"
    assert runner.invoke(app, [str(a) for a in [*GENERATE, "--out", whole, "--per-domain", "24"]]).exit_code == 0
    assert _files(out) == _files(whole)


def test_a_read_only_filesystem_is_one_line(tmpfs):
    disk = tmpfs("ro", "ro,size=64k")
    line = _error([*GENERATE, "--out", disk / "data", "--per-domain", "1"])
    assert str(disk / "data") in line and "read-only" in line and "--out" in line, line


@pytest.mark.parametrize("code, words", [(errno.ENOSPC, "no space left on the device"),
                                         (errno.EDQUOT, "disk quota exceeded"),
                                         (errno.EACCES, "permission denied")])
def test_an_os_error_at_the_writer_is_one_line_naming_the_file(tmp_path, monkeypatch, code, words):
    """Injected where every write starts (the temporary of edd_sim.io.atomic_path)."""
    import edd_sim.io as io

    real = io.tempfile.mkstemp
    calls = []

    def mkstemp(*args, **kwargs):
        calls.append(kwargs.get("dir"))
        if len(calls) > 3:  # a few files are written first
            raise OSError(code, os.strerror(code), str(Path(kwargs["dir"]).parent / kwargs["prefix"]))
        return real(*args, **kwargs)

    monkeypatch.setattr(io.tempfile, "mkstemp", mkstemp)
    line = _error([*GENERATE, "--out", tmp_path / "data", "--per-domain", "3"])
    assert words in line and str(tmp_path / "data") in line, line
    assert not list((tmp_path / "data").rglob(".tmp"))


def test_other_os_errors_are_not_hidden(tmp_path, monkeypatch):
    """An OSError a user cannot act on (here EIO) is not turned into a friendly line: it stays visible."""
    import edd_sim.io as io

    def mkstemp(*args, **kwargs):
        raise OSError(errno.EIO, os.strerror(errno.EIO))

    monkeypatch.setattr(io.tempfile, "mkstemp", mkstemp)
    res = runner.invoke(app, [str(a) for a in [*GENERATE, "--out", tmp_path / "data", "--per-domain", "1"]])
    assert res.exit_code != 0 and isinstance(res.exception, OSError) and res.exception.errno == errno.EIO

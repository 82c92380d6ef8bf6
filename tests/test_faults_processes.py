"""Issue 13, processes: one writer per output, workers that die with their parent, Ctrl-C, the
viewer's address. Real processes: a lock holder, two concurrent ``generate`` runs, a
``kill -9`` of a two-worker ``generate`` (64x36 renders, a few scenes each).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from typer.testing import CliRunner

from edd_sim.cli import app
from edd_sim.data.dataset import load_dataset
from edd_sim.guard import LOCK_NAME, GuardError, output_lock
from edd_sim.scene.sampling import scene_seed

sys.path.insert(0, str(Path(__file__).parent))
from fixtures import write_fixture_dataset  # noqa: E402
from test_faults import TRAIN, fails  # noqa: E402

runner = CliRunner()
EDD_SIM = [sys.executable, "-m", "edd_sim.cli"]


def generate_args(out: Path, seed: int, per_domain: int, workers: int = 1) -> list[str]:
    return [*EDD_SIM, "generate", "--out", str(out), "--domains", "Home", "--per-domain", str(per_domain),
            "--seed", str(seed), "--size", "64x36", "--workers", str(workers)]


def wait_for(condition, timeout: float = 120, what: str = "it") -> None:
    deadline = time.time() + timeout
    while not condition():
        assert time.time() < deadline, f"timed out waiting for {what}"
        time.sleep(0.05)


def alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().split(")")[-1].split()[0] != "Z"
    except OSError:
        return False


def children(pid: int) -> list[int]:
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().split(")")[-1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            out.append(int(stat.parent.name))
    return out


def check_not_mixed(out: Path, seed: int, per_domain: int) -> None:
    """Every scene of the dataset is the one ``seed`` makes, and the loader reads all of them."""
    scenes = out / "Rendered" / "Pepper" / "Scenes"
    for i in range(per_domain):
        assert json.loads((scenes / f"Home_{i}.json").read_text())["seed"] == scene_seed(seed, "Home", i)
    assert len(load_dataset(out)) == per_domain
    assert json.loads((out / "Rendered" / "manifest.json").read_text())["seed"] == seed
    assert not list(out.rglob(".tmp")), "temporaries left behind"


# ---------------------------------------------------------------- the lock
def test_a_second_writer_is_refused_with_the_holders_pid(tmp_path):
    data = write_fixture_dataset(tmp_path / "data", ("Home", "BigOffice-2"), 6, size=(36, 64), seed=4)
    out = tmp_path / "out"
    holder = subprocess.Popen([sys.executable, "-c", "import sys, time\nfrom edd_sim.guard import output_lock\n"
                               "with output_lock(sys.argv[1], 'edd-sim generate'), "
                               "output_lock(sys.argv[2], 'edd-sim segment', file=True):\n"
                               "    print('locked', flush=True); time.sleep(120)",
                               str(out), str(tmp_path / "dets" / "d.npz")], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "locked"
        held = f"is being written by another process (PID {holder.pid}, edd-sim generate)"
        fails(["generate", "--out", out, "--domains", "Home", "--per-domain", "1"], held)
        fails(["train", data, *TRAIN, "--out", out], held)
        fails(["sequence", "--out", out, "--domains", "Home", "--per-domain", "1"], held)
        fails(["segment", data, "--source", "gt", "--out", tmp_path / "dets" / "d.npz"],
              f"(PID {holder.pid}, edd-sim segment)")
        with pytest.raises(GuardError, match=f"PID {holder.pid}"):
            with output_lock(out, "test"):
                pass
        assert sorted(p.name for p in out.iterdir()) == [LOCK_NAME]  # nothing was written
    finally:
        holder.kill()  # a kill -9: the OS releases the lock
        holder.wait()
    with output_lock(out, "test"):
        assert (out / LOCK_NAME).read_text() == f"{os.getpid()} test\n"
    assert (out / LOCK_NAME).read_text() == ""


def test_two_concurrent_generates_do_not_mix(tmp_path):
    out = tmp_path / "data"
    first = subprocess.Popen(generate_args(out, 1, 6), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        wait_for(lambda: (out / LOCK_NAME).exists() and (out / LOCK_NAME).read_text().startswith(str(first.pid)),
                 what="the first generate to take its lock")
        second = subprocess.run(generate_args(out, 2, 6), capture_output=True, text=True, timeout=120)
        assert first.wait(timeout=300) == 0, first.stderr.read()[-2000:]
    finally:
        first.kill()
    assert second.returncode == 2 and "Traceback" not in second.stderr
    assert f"error: {out} is being written by another process (PID {first.pid}, edd-sim generate)" in second.stderr
    check_not_mixed(out, seed=1, per_domain=6)


# ---------------------------------------------------------------- kill -9, Ctrl-C
@pytest.mark.slow
def test_kill_9_takes_the_workers_with_it_and_the_run_resumes(tmp_path):
    out = tmp_path / "data"
    proc = subprocess.Popen(generate_args(out, 7, 24, workers=2), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        scenes = out / "Rendered" / "Pepper" / "Scenes"
        wait_for(lambda: scenes.is_dir() and any(scenes.glob("*.json")), what="the first scene")
        workers = children(proc.pid)
        assert len(workers) >= 2, workers  # two render workers (and multiprocessing's resource tracker)
        proc.kill()  # kill -9 of the parent only: its workers are not told
        proc.wait()
    finally:
        proc.kill()
    wait_for(lambda: not any(alive(w) for w in workers), timeout=10, what="the orphaned workers to die")
    assert len(list(scenes.glob("*.json"))) < 24, "the kill came too late to test resuming"
    manifest = json.loads((out / "Rendered" / "manifest.json").read_text())
    assert manifest["unfinished"] == {"domains": ["Home"], "per_domain": 24} and manifest["seed"] == 7

    other = subprocess.run(generate_args(out, 8, 24), capture_output=True, text=True, timeout=120)
    assert other.returncode == 2 and "this dataset was made with seed=7, not 8" in other.stderr
    done = subprocess.run(generate_args(out, 7, 24), capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    check_not_mixed(out, seed=7, per_domain=24)
    assert "unfinished" not in json.loads((out / "Rendered" / "manifest.json").read_text())


def test_ctrl_c_says_how_to_resume(tmp_path, monkeypatch):
    """KeyboardInterrupt where the work is (the real SIGINT of a two-worker run is checked by hand: workers
    ignore SIGINT and are killed by the parent, which prints the same line)."""
    import learners.runner as P  # the run loop (learners.protocol re-exports run_experiment)

    data = write_fixture_dataset(tmp_path / "data", ("Home", "BigOffice-2"), 6, size=(36, 64), seed=4)

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(P, "_run", interrupted)
    res = runner.invoke(app, [str(a) for a in ["train", data, *TRAIN, "--out", tmp_path / "run"]])
    assert res.exit_code == 130 and "Traceback" not in res.output
    assert res.output.strip().splitlines()[-1] == (f"interrupted; completed steps are kept in {tmp_path / 'run'}: "
                                                   "run the same command again to resume")


# ---------------------------------------------------------------- the viewer
def _listening(port: int) -> set[str]:
    """Local addresses (hex, as /proc/net/tcp* writes them) with a listening socket on ``port``."""
    found = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        for line in Path(table).read_text().splitlines()[1:]:
            local, state = line.split()[1], line.split()[3]
            address, _, hex_port = local.rpartition(":")
            if state == "0A" and int(hex_port, 16) == port:
                found.add(address)
    return found


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.parametrize("bind, expected", [(None, {"0100007F"}), ("0.0.0.0", {"00000000"})])
def test_the_web_viewer_listens_on_localhost_unless_told(tmp_path, bind, expected):
    data = write_fixture_dataset(tmp_path / "data", ("Home",), 1, size=(36, 64))
    port, grpc = _free_port(), _free_port()
    seen = {}

    def watch():
        wait_for(lambda: _listening(port) and _listening(grpc), timeout=30, what="the viewer")
        seen["web"], seen["grpc"] = _listening(port), _listening(grpc)

    thread = threading.Thread(target=watch, daemon=True)
    thread.start()
    res = runner.invoke(app, ["view", str(data), "--web", "--port", str(port), "--grpc-port", str(grpc),
                              "--serve-seconds", "2", *(["--bind", bind] if bind else [])])
    thread.join(5)
    assert res.exit_code == 0, res.output + repr(res.exception)
    assert seen == {"web": expected, "grpc": expected}
    warned = f"warning: --bind {bind}: the viewer and its data are served to every machine" in res.output
    assert warned == (bind is not None)
    wait_for(lambda: not _listening(port) and not _listening(grpc), timeout=10, what="the server to stop")
    fails(["view", data, "--web", "--bind", "everywhere"], "--bind 'everywhere': expected an IP address")


def test_a_worker_leaves_ctrl_c_to_its_parent_and_dies_with_it(tmp_path):
    """What generate's pool initializer does to each worker, on a stand-in worker process."""
    report = tmp_path / "sigint.txt"
    code = ("import os, signal, sys, time\nfrom edd_sim.data.scene_jobs import init_worker\n"
            "init_worker(1, os.getppid())\n"
            "open(sys.argv[1], 'w').write(str(signal.getsignal(signal.SIGINT) == signal.SIG_IGN))\ntime.sleep(60)")
    parent = subprocess.Popen([sys.executable, "-c", "import subprocess, sys, time\n"
                               f"p = subprocess.Popen([sys.executable, '-c', {code!r}, sys.argv[1]])\n"
                               "print(p.pid, flush=True); time.sleep(60)", str(report)],
                              stdout=subprocess.PIPE, text=True)
    try:
        child = int(parent.stdout.readline())
        wait_for(lambda: report.exists() and report.read_text(), timeout=30, what="the worker to start")
        assert report.read_text() == "True"
        os.kill(parent.pid, signal.SIGKILL)
        parent.wait()
        wait_for(lambda: not alive(child), timeout=10, what="the worker to die with its parent")
    finally:
        parent.kill()


def _hammer(args):
    from edd_sim.io import atomic_write

    folder, k = args
    for i in range(1500):
        atomic_write(Path(folder) / f"{k}-{i}.txt", b"x")
    return k


def test_atomic_writes_from_two_processes_into_one_folder(tmp_path):
    """Two workers writing into one folder race on its .tmp/ (one removes it when empty while the other
    makes it): every write lands and no .tmp/ is left (make demo once died of FileExistsError here)."""
    import multiprocessing

    with multiprocessing.get_context("spawn").Pool(2) as pool:
        assert pool.map(_hammer, [(str(tmp_path), 0), (str(tmp_path), 1)]) == [0, 1]
    assert len(list(tmp_path.glob("*.txt"))) == 3000 and not (tmp_path / ".tmp").exists()

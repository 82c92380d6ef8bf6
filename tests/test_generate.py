"""``edd-sim generate``: rendered, labelled datasets that the one loader reads."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from edd_sim.cli import app
from edd_sim.constants import ACTIONS
from edd_sim.data.dataset import gt_detections, load_dataset
from edd_sim.data.generate import generate

DOMAINS = ["Home", "MeetingRoom"]


def _files(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*"))
            if p.is_file() and p.name != "manifest.json"}


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("generated")
    generate(DOMAINS, 3, seed=5, out=root, progress=False)
    return root


def test_writer_loader_round_trip(dataset: Path):
    table = load_dataset(dataset)
    assert len(table) == 6 and sorted(table["domain"].unique()) == sorted(DOMAINS)
    assert (table["robot"] == "Pepper").all() and (table["n_raters"] == 3).all()
    for _, row in table.iterrows():
        sidecar = json.loads(Path(row["scene_path"]).read_text())
        ratings = np.array([[r[a] for a in ACTIONS] for r in sidecar["ratings"]])
        assert np.allclose(row[list(ACTIONS)].to_numpy(float), ratings.mean(axis=0))
        assert set(ratings.ravel()) <= {1, 2, 3, 4, 5}
        assert sidecar["image_id"] == row["image_id"] == f"Pepper_{row['domain']}_{row['ref']}"
        dets = gt_detections(row)
        visible = {int(k) for k, v in sidecar["instances"].items() if v["pixels"] > 0}
        assert len(dets) == len(visible) and "robot" in dets.classes
    manifest = json.loads((dataset / "Rendered" / "manifest.json").read_text())
    assert manifest["domains"] == {d: 3 for d in DOMAINS} and manifest["seed"] == 5


def test_written_files_are_readable_like_any_new_file(dataset: Path):
    """Atomic writes go through mkstemp (mode 0600); the renamed file gets open()'s usual mode."""
    umask = os.umask(0)
    os.umask(umask)
    modes = {p.stat().st_mode & 0o777 for p in dataset.rglob("*") if p.is_file()}
    assert modes == {0o666 & ~umask}


def test_same_seed_same_dataset_byte_for_byte(dataset: Path, tmp_path: Path):
    generate(DOMAINS, 3, seed=5, out=tmp_path, progress=False)
    assert _files(tmp_path) == _files(dataset)


def test_generate_calls_in_a_shared_pool_start_its_workers_once(dataset: Path, tmp_path: Path):
    """Two generate calls in one shared_pool block render in the same two processes, and the dataset is the one a
    single-process call makes."""
    from edd_sim.data import scene_jobs

    with scene_jobs.shared_pool(2):
        assert scene_jobs.pool_size(1, 2) == 2 and scene_jobs.pool_size(1, 3) == 1  # the open pool's size
        generate(DOMAINS[:1], 3, seed=5, out=tmp_path, workers=2, progress=False)
        workers = set(scene_jobs._SHARED[2]._processes)
        generate(DOMAINS[1:], 3, seed=5, out=tmp_path, workers=2, progress=False)
        assert set(scene_jobs._SHARED[2]._processes) == workers and len(workers) == 2
    assert scene_jobs.pool_size(1, 2) == 1 and scene_jobs.pool_size(16, 2) == 2
    assert _files(tmp_path) == _files(dataset)


def _fail_in_worker(x: int) -> int:
    raise RuntimeError(f"task {x} failed")


def test_a_failed_task_in_a_shared_pool_ends_its_workers(tmp_path: Path):
    """A task that fails in a shared pool's worker reaches the caller, and the block's end kills the pool's
    processes at once, the busy one too (before, they lived on: a demo whose probe failed hung at exit)."""
    import time

    from edd_sim.data import scene_jobs

    with pytest.raises(RuntimeError, match="task 1 failed"):
        with scene_jobs.shared_pool(2):
            with scene_jobs.worker_pool(2) as pool:
                busy = pool.submit(time.sleep, 120)
                failed = pool.submit(_fail_in_worker, 1)
                processes = list(pool._processes.values())
                failed.result()
    assert len(processes) == 2 and not busy.done()  # still sleeping when the block ended
    assert all(_ends_within(process.pid, 10) for process in processes)
    assert 2 not in scene_jobs._SHARED


def _ends_within(pid: int, seconds: float) -> bool:
    """The process is gone or a zombie within ``seconds`` (the pool's own thread may reap it first, so
    ``Process.is_alive`` cannot tell)."""
    import time

    import psutil

    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        try:
            if psutil.Process(pid).status() == psutil.STATUS_ZOMBIE:
                return True
        except psutil.NoSuchProcess:
            return True
        time.sleep(0.1)
    return False


def test_domains_differ_only_where_their_norms_say(dataset: Path):
    """The same scene judged with MeetingRoom's norms instead of Home's."""
    from edd_sim.data.info import norm_shift

    table = load_dataset(dataset)
    from edd_sim.labels.norm_model import expected_scores
    from edd_sim.scene.scene_config import SceneConfig
    from edd_sim.scene.spec import get_spec

    shift = norm_shift(table).loc["MeetingRoom"]
    norms = get_spec("MeetingRoom").norms
    with_terms = {t.action for t in norms.terms}
    for action in ACTIONS:
        offset = norms.offsets.get(action, 0.0)
        if action not in with_terms:  # the offset, less what clipping to 1-5 takes off
            assert min(offset, 0.0) - 1e-9 <= shift[action] <= max(offset, 0.0) + 1e-9, action
    assert shift["Vaccum Cleaning"] < 0 and shift["Starting a conversation"] <= 0
    # all scenes at once (the home model on a table) = scene by scene (expected_scores), in the same test

    rows = table[table["domain"] == "MeetingRoom"]
    configs = [SceneConfig.from_dict(json.loads(Path(p).read_text())["config"]) for p in rows["scene_path"]]
    one_by_one = np.mean([expected_scores(c, get_spec("MeetingRoom")) - expected_scores(c, get_spec("Home"))
                          for c in configs], axis=0)
    np.testing.assert_allclose(shift.to_numpy(float), one_by_one, rtol=0, atol=1e-9)


def test_info_summarises_the_dataset(dataset: Path):
    result = CliRunner().invoke(app, ["info", str(dataset)])
    assert result.exit_code == 0, result.output
    assert "Images and raters per domain" in result.output and "MeetingRoom" in result.output
    assert "Norm shift from Home" in result.output


def test_bad_generate_input(tmp_path: Path):
    runner = CliRunner()
    result = runner.invoke(app, ["generate", "--out", str(tmp_path), "--domains", "Home,Attic", "--per-domain", "1"])
    assert result.exit_code == 2 and "unknown domain 'Attic'" in result.output
    generate(["Hallway"], 1, seed=1, out=tmp_path, progress=False)
    result = runner.invoke(app, ["generate", "--out", str(tmp_path), "--domains", "Hallway", "--per-domain", "1", "--seed", "2"])
    assert result.exit_code == 2 and "seed=1" in result.output
    assert (tmp_path / "Rendered" / "Pepper" / "Images" / "Hallway_0.png").exists()  # nothing lost


@pytest.mark.slow
def test_a_killed_generation_resumes_to_the_identical_dataset(tmp_path: Path):
    reference, killed = tmp_path / "reference", tmp_path / "killed"
    generate(["Home", "Hallway"], 5, seed=9, out=reference, progress=False)
    command = [sys.executable, "-m", "edd_sim.cli", "generate", "--out", str(killed), "--domains", "Home,Hallway",
               "--per-domain", "5", "--seed", "9"]
    proc = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    scenes = killed / "Rendered" / "Pepper" / "Scenes"
    deadline = time.time() + 120
    while time.time() < deadline and len(list(scenes.glob("*.json"))) < 3:
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)  # a real kill, mid-run
    proc.wait()
    done = len(list(scenes.glob("*.json")))
    assert 3 <= done < 10, f"the kill came too late to test resuming ({done} scenes written)"
    result = subprocess.run(command, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-2000:]
    assert _files(killed) == _files(reference)

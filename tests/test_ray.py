"""Ray: ``generate --backend ray`` (the local backend's dataset byte for byte, retries, a killed driver)
and ``edd-sim sweep`` (spec reading, trials as run folders, failures, skipping finished trials, a worker
process reused by the next trial).

Most tests run on a local Ray; one runs on a two-node cluster on this machine (``ray.cluster_utils.Cluster``:
a head and a worker node, each its own raylet, object store and workers), loses its worker node mid-run and
finishes. A cluster of several machines (or KubeRay) is not tested here.
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import dataclasses
import functools
import importlib.util
import ipaddress
import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
import yaml

from learners.sweep_spec import SweepError, load_sweep

from .fixtures import write_fixture_dataset

needs_ray = pytest.mark.skipif(importlib.util.find_spec("ray") is None,
                               reason='Ray is not installed (pip install -e ".[ray]")')
ROOT = Path(__file__).resolve().parents[1]
EDD_SIM = [sys.executable, "-m", "edd_sim.cli"]
DOMAINS = ["Home", "Hallway"]
SIZE = (64, 36)


def _files(root: Path) -> dict[str, bytes]:
    """Every dataset file by relative path; the manifest without its timestamps."""
    out = {}
    for p in sorted(root.rglob("*")):
        if p.is_file() and ".edd-sim.lock" not in p.name:
            data = p.read_bytes()
            if p.name == "manifest.json":
                manifest = json.loads(data)
                manifest.pop("created"), manifest.pop("updated")
                data = json.dumps(manifest, sort_keys=True).encode()
            out[str(p.relative_to(root))] = data
    return out


def _cli(*args, timeout=600, **kwargs) -> subprocess.CompletedProcess:
    return subprocess.run([*EDD_SIM, *map(str, args)], capture_output=True, text=True, timeout=timeout, cwd=ROOT,
                          **kwargs)


@pytest.fixture(scope="module")
def local_dataset(tmp_path_factory) -> Path:
    """3 scenes of 2 domains from the local backend, made in a process that must never import Ray."""
    root = tmp_path_factory.mktemp("local")
    code = textwrap.dedent(f"""
        import sys
        import edd_sim.cli, learners.sweep_spec  # the CLI, with the sweep command registered
        from edd_sim.data.generate import generate
        generate({DOMAINS!r}, 3, seed=4, out={str(root)!r}, width={SIZE[0]}, height={SIZE[1]}, workers=2,
                 progress=False)
        assert "ray" not in sys.modules, "the local path imported ray"
    """)
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT, timeout=600)
    return root


# ---------------------------------------------------------------- generate on Ray
def _kill_once(marker: str, domain: str, index: int, seed: int):
    """Sample as generate does, but the first time scene Home_1 is rendered its worker process dies."""
    from edd_sim.scene.sampling import sample_scene
    from edd_sim.scene.spec import get_spec

    if (domain, index) == ("Home", 1) and not os.path.exists(marker):
        Path(marker).write_text(str(os.getpid()))
        os._exit(1)
    spec = get_spec(domain)
    return sample_scene(spec, seed), spec


def _listening(pids: set[int]) -> list[str]:
    import psutil

    return [f"{c.laddr.ip}:{c.laddr.port}" for c in psutil.net_connections("inet")
            if c.status == psutil.CONN_LISTEN and c.pid in pids]


@pytest.mark.slow
@needs_ray
def test_ray_generate_is_the_local_dataset_and_retries_a_lost_worker(local_dataset, tmp_path):
    import cloudpickle
    import psutil

    from edd_sim.data.cluster import session
    from edd_sim.data.generate import generate

    cloudpickle.register_pickle_by_value(sys.modules[__name__])  # the workers need not import tests/
    with session(num_cpus=2) as ray:
        tree = {os.getpid(), *(p.pid for p in psutil.Process().children(recursive=True))}
        listening = _listening(tree)
        assert listening and all(ipaddress.ip_address(a.rsplit(":", 1)[0].strip("[]").removeprefix("::ffff:"))
                                 .is_loopback for a in listening), listening
        assert ray.util.get_node_ip_address() == "127.0.0.1"

        generate(DOMAINS, 3, seed=4, out=tmp_path / "ray", width=SIZE[0], height=SIZE[1], progress=False,
                 backend="ray")
        assert _files(tmp_path / "ray") == _files(local_dataset)

        marker = tmp_path / "killed"
        generate(DOMAINS, 3, seed=4, out=tmp_path / "retried", width=SIZE[0], height=SIZE[1], progress=False,
                 backend="ray", scene_fn=functools.partial(_kill_once, str(marker)))
        assert marker.exists() and int(marker.read_text()) != os.getpid()  # a worker died, and Ray ran it again
        assert _files(tmp_path / "retried") == _files(local_dataset)
        assert not list((tmp_path / "retried").rglob(".tmp"))


@pytest.mark.slow
@needs_ray
def test_killed_ray_driver_leaves_whole_scenes_and_resumes(local_dataset, tmp_path):
    import psutil

    out = tmp_path / "ds"
    args = ["generate", "--out", out, "--domains", ",".join(DOMAINS), "--per-domain", 3, "--seed", 4,
            "--size", "x".join(map(str, SIZE)), "--backend", "ray", "--workers", 2]
    driver = subprocess.Popen([*EDD_SIM, *map(str, args)], cwd=ROOT, stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL)
    scenes = out / "Rendered" / "Pepper" / "Scenes"
    deadline = time.monotonic() + 300
    while len(list(scenes.glob("*.json"))) < 2 and driver.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    started = [p for p in psutil.Process(driver.pid).children(recursive=True)]
    driver.send_signal(signal.SIGKILL)
    driver.wait()
    # Ray's dashboard and runtime-env agents fate-share with the raylet too, but first try to report its
    # death to the (dead) GCS for a minute or two; everything that runs scenes goes at once.
    agents = [p for p in started if p.name() in ("ray::DashboardAgent", "ray::RuntimeEnvAgent")]
    gone, alive = psutil.wait_procs([p for p in started if p not in agents], timeout=30)
    for agent in agents:  # ours to end: started by this test's driver
        with contextlib.suppress(psutil.NoSuchProcess):
            agent.kill()
    assert not alive, f"Ray processes outlived their driver: {[(p.pid, p.name()) for p in alive]}"
    for kind, ext in (("Images", "png"), ("Masks", "png")):  # no half-written scene files
        assert all((out / "Rendered" / "Pepper" / kind / f"{p.stem}.{ext}").exists() for p in scenes.glob("*.json"))
    done = _cli(*args)
    assert done.returncode == 0, done.stderr
    assert _files(out) == _files(local_dataset)


@needs_ray
def test_ray_generate_bad_input_is_one_line_and_writes_nothing(tmp_path):
    out = tmp_path / "never"
    for extra, expected in ((["--backend", "ray", "--address", "127.0.0.1:1"], "--address 127.0.0.1:1: cannot connect"),
                            (["--backend", "ray", "--address", "nowhere"], "expected HOST:PORT"),
                            (["--backend", "spark"], "--backend 'spark': expected local or ray"),
                            (["--address", "127.0.0.1:6379"], "--address needs --backend ray")):
        started = time.monotonic()
        result = _cli("generate", "--out", out, "--domains", "Home", "--per-domain", 1, *extra, timeout=60)
        assert result.returncode == 2 and expected in result.stderr, result.stderr
        assert len(result.stderr.strip().splitlines()) == 1 and "Traceback" not in result.stderr
        assert time.monotonic() - started < 30 and not out.exists()


# ---------------------------------------------------------------- sweep specs
def _spec(tmp_path: Path, body: str) -> Path:
    path = tmp_path / "spec.yaml"
    path.write_text(textwrap.dedent(body))
    return path


def test_shipped_specs_expand_to_their_grids():
    paper = load_sweep("paper")
    assert len(paper.trials) == 44 and len({t.name for t in paper.trials}) == 44
    regimes = [t.config.regime for t in paper.trials]
    assert regimes.count("joint") == 4 and regimes.count("cl") == regimes.count("ft") == 20
    assert {(t.config.arch, t.config.strategy) for t in paper.trials} == {
        ("dual", "bbox"), ("dual", "silhouette"), ("dual", "closeup"), ("single", "nodec")}
    first = paper.trials[0].config
    assert (first.folds, first.epochs, first.size, first.weights, first.threads) == (5, 60, (144, 256), "imagenet", 4)
    assert (paper.cpu, paper.gpu, paper.generate["per_domain"], paper.generate["size"]) == (4, 0.25, 334, (1920, 1080))
    demo = load_sweep("demo")
    assert len(demo.trials) >= 4 and all(t.config.threads == 1 for t in demo.trials)
    recipe = {t.name: t.config for t in load_sweep("recipe").trials}  # bundles named by their label
    assert list(recipe)[:2] == ["cl-paper-stop", "cl-min-delta-0"]
    assert (recipe["cl-paper-stop"].min_delta, recipe["cl-min-delta-0"].min_delta) == (0.003, 0.0)
    assert (recipe["joint-min-delta-0"].regime, recipe["cl-buffer300-lr3e-4"].buffer,
            recipe["cl-buffer300-lr3e-4"].lr) == ("joint", 300, 0.0003)
    recipes = {t.name: t.config for t in load_sweep("recipes").trials}  # issue 27: the paper's text vs its code
    assert list(recipes) == ["text", "code", "refill-full", "mix-domain", "min-delta-0.001", "demo"]
    assert (recipes["text"].method, recipes["text"].method_options, recipes["text"].min_delta) == ("er", {}, 0.003)
    assert (recipes["code"].method_options, recipes["code"].min_delta) == ({"refill": "full", "mix": "domain"}, 0.001)


def test_a_relative_cache_of_a_spec_is_the_drivers(tmp_path, monkeypatch):
    """Tune runs a trial in a working directory of its own: ``prepare`` makes a spec's cache absolute."""
    from learners.sweep import prepare

    data = write_fixture_dataset(tmp_path / "data", DOMAINS, 6, size=SIZE[::-1])
    spec = _spec(tmp_path, f"""
        data: {data}
        fixed: {{domains: "Home,Hallway", folds: 2, weights: none, cache: shared/cache}}
        grid: {{regime: [cl, ft]}}
    """)
    monkeypatch.chdir(tmp_path)
    trials = prepare(load_sweep(spec), tmp_path / "out", ray=None, progress=False)
    assert {t.config.cache for t in trials} == {str(tmp_path / "shared" / "cache")}


def test_spec_errors_name_the_file_and_the_key(tmp_path):
    cases = {
        "data: d\ngrid: {regime: [cl]}\nepochs: 3\n": "unknown key epochs",
        "data: d\ngrid: {regime: [cl], learning_rate: [0.1]}\n": "unknown key grid.learning_rate",
        "data: d\ngrid: {epochs: [two]}\n": "grid.epochs: expected an integer, got 'two'",
        "data: d\ngrid: {regime: []}\n": "grid.regime: expected a non-empty list",
        "data: d\nfixed: {size: 10x10000}\ngrid: {regime: [cl]}\n": "fixed.size",
        "data: d\nfixed: {data: e}\ngrid: {regime: [cl]}\n": "set it in the spec's data section",
        "data: d\ngrid: {model: [{arch: dual, colour: red}]}\n": "unknown key grid.model[0].colour",
        "data: d\ngrid: [{regime: [cl]}, {regime: [cl]}]\n": "two trials would share the run folder 'cl'",
        "data: d\ngrid: {regime: [cl]}\nresources: {cpu: 0}\n": "resources.cpu must be a positive number",
        "data: d\ngrid: {regime: [cl]}\nresources: {gpus: 1}\n": "unknown key resources.gpus",
        "data: {generate: {per_domain: 3, colour: red}}\ngrid: {regime: [cl]}\n": "data.generate.colour",
        "grid: {regime: [cl]}\n": "'data' is missing",
    }
    for body, expected in cases.items():
        with pytest.raises(SweepError, match=None) as err:
            load_sweep(_spec(tmp_path, body))
        assert expected in str(err.value) and str(tmp_path / "spec.yaml") in str(err.value), (body, str(err.value))
    with pytest.raises(SweepError, match="no such spec file"):
        load_sweep(tmp_path / "missing.yaml")


def test_spec_keys_follow_the_run_config_dataclass(tmp_path):
    """A field added to RunConfig (as issue 11 added ``method``) is a sweep key without touching the sweep code."""
    from learners.protocol import RunConfig

    extended = dataclasses.make_dataclass("Extended", [("mixing", str, dataclasses.field(default="even"))],
                                          bases=(RunConfig,), frozen=True)
    spec = _spec(tmp_path, """
        data: d
        fixed: {domains: "Home,Hallway", size: 128x72, lr: 1}
        grid:
          mixing: [even, recent]
          model: [{arch: single}, {arch: dual, strategy: silhouette}]
        resources: {cpu: 2}
    """)
    sweep = load_sweep(spec, config_cls=extended)
    assert [t.name for t in sweep.trials] == ["even_single", "even_dual-silhouette", "recent_single",
                                              "recent_dual-silhouette"]
    cfg = sweep.trials[0].config
    assert (cfg.mixing, cfg.strategy, cfg.domains, cfg.size, cfg.lr, cfg.threads) == \
        ("even", "nodec", ("Home", "Hallway"), (72, 128), 1.0, 2)
    with pytest.raises(SweepError, match="unknown key grid.mixing"):
        load_sweep(spec)  # the plain RunConfig has no such field


# ---------------------------------------------------------------- sweep on Ray
@pytest.mark.slow
@needs_ray
def test_sweep_trials_are_train_runs_failures_are_listed_and_finished_ones_skipped(tmp_path):
    from learners.protocol import RunConfig
    from learners.runner import run_experiment

    data = write_fixture_dataset(tmp_path / "data", per_domain=8, size=(36, 64))
    spec = _spec(tmp_path, f"""
        name: t
        data: {data}
        fixed: {{domains: [Home, BigOffice-2], folds: 2, epochs: 1, size: 64x36, weights: none,
                precise_bn: "off", workers: 1}}
        grid:
          regime: [cl, ft]
        resources: {{cpu: 1}}
        max_failures: 0
    """)
    out = tmp_path / "sweep"
    (out / "runs" / "ft").mkdir(parents=True)  # another run's folder: that trial must fail, alone
    (out / "runs" / "ft" / "config.yaml").write_text(yaml.safe_dump(
        {"config": {"data": "elsewhere"}, "resolved": {}, "fingerprint": {}}))
    first = _cli("sweep", spec, "--out", out)
    assert first.returncode == 1, first.stdout + first.stderr
    trials = {r["trial"]: r for r in _read_csv(out / "trials.csv")}
    assert (trials["cl"]["state"], trials["ft"]["state"]) == ("done", "failed")
    assert trials["ft"]["error"] and "failed: ft:" in first.stdout
    assert "| cl |" in (out / "results.md").read_text() and "train mean" in (out / "results.md").read_text()
    assert "Traceback" not in first.stdout

    # a trial is the run `edd-sim train` makes: the same predictions byte for byte (same torch threads)
    recorded = yaml.safe_load((out / "runs" / "cl" / "config.yaml").read_text())
    assert recorded["config"]["threads"] == 1  # one torch thread per 1-CPU trial
    run_experiment(RunConfig.from_dict(recorded["config"]), tmp_path / "train-cl", progress=False, log=lambda *_: 0)
    assert (tmp_path / "train-cl" / "predictions.csv").read_bytes() == \
        (out / "runs" / "cl" / "predictions.csv").read_bytes()
    table = _cli("table", out / "runs" / "cl", timeout=120)
    assert table.returncode == 0, table.stderr

    before = (out / "runs" / "cl" / "metrics.json").stat().st_mtime_ns
    again = _cli("sweep", spec, "--out", out)
    assert again.returncode == 1 and "1 finished before, 1 to run" in again.stdout, again.stdout
    assert (out / "runs" / "cl" / "metrics.json").stat().st_mtime_ns == before


@pytest.mark.slow
@needs_ray
def test_sweep_bad_trial_value_is_one_line_before_any_trial(tmp_path):
    data = write_fixture_dataset(tmp_path / "data", per_domain=4, size=(36, 64))
    spec = _spec(tmp_path, f"data: {data}\nfixed: {{domains: [Home, BigOffice-2], folds: 2}}\ngrid: {{regime: [cl, sideways]}}\n")
    result = _cli("sweep", spec, "--out", tmp_path / "sweep", timeout=120)
    assert result.returncode == 2, result.stdout + result.stderr
    assert "trial sideways: unknown regime 'sideways'" in result.stderr and "Traceback" not in result.stderr
    assert not (tmp_path / "sweep" / "runs").exists()


def _read_csv(path: Path) -> list[dict]:
    import csv

    with open(path) as f:
        return list(csv.DictReader(f))


# ---------------------------------------------------------------- several nodes, reused workers
def _tiny_sweep(tmp_path: Path, data: Path, regimes, epochs: int = 1, max_failures: int = 0) -> Path:
    return _spec(tmp_path, f"""
        name: t
        data: {data}
        fixed: {{domains: [Home, BigOffice-2], folds: 2, epochs: {epochs}, patience: {epochs}, size: 64x36,
                weights: none, precise_bn: "off", workers: 1}}
        grid:
          regime: {list(regimes)}
        resources: {{cpu: 1}}
        max_failures: {max_failures}
    """)


def _trial_results(out: Path) -> dict[str, dict]:
    """Each trial's last Tune result (``OUT/.tune/<sweep>/<trial>/result.json``)."""
    return {p.parent.name: json.loads(p.read_text().splitlines()[-1]) for p in out.glob(".tune/*/*/result.json")}


def _same_as_train(run: Path, tmp_path: Path) -> bool:
    from learners.protocol import RunConfig
    from learners.runner import run_experiment

    recorded = yaml.safe_load((run / "config.yaml").read_text())
    again = tmp_path / f"train-{run.name}"
    run_experiment(RunConfig.from_dict(recorded["config"]), again, progress=False, log=lambda *_: 0)
    return (again / "predictions.csv").read_bytes() == (run / "predictions.csv").read_bytes()


def _record_node(nodes: str, hold: tuple[str, str] | None, domain: str, index: int, seed: int):
    """Sample as generate does, recording the node that rendered each scene (``nodes/<scene>.<node id>``).
    With ``hold`` = (marker, node id to spare): the first scene that starts on another node writes the marker
    and waits there (for the test to remove that node)."""
    import ray

    from edd_sim.scene.sampling import sample_scene
    from edd_sim.scene.spec import get_spec

    node = ray.get_runtime_context().get_node_id()
    Path(nodes, f"{domain}_{index}.{node}").touch()
    if hold is not None and node != hold[1]:
        with contextlib.suppress(FileExistsError):
            with open(hold[0], "x") as f:
                f.write(f"{domain}_{index}")
            time.sleep(120)
    spec = get_spec(domain)
    return sample_scene(spec, seed), spec


@pytest.mark.slow
@needs_ray
def test_two_node_cluster_generates_the_local_dataset_sweeps_and_survives_lost_nodes(local_dataset, tmp_path):
    """One driver connection to the cluster (:func:`session` with its address) for every step, as a notebook
    or a script would hold it: ``generate`` and ``run_sweep`` use that session, and the render workers it
    started stay up from one ``generate`` to the next (Ray keeps a job's idle workers)."""
    import cloudpickle
    import psutil

    from edd_sim.data.cluster import import_ray, session
    from edd_sim.data.generate import generate
    from learners.sweep import run_sweep

    ray = import_ray()  # loopback only, as a local Ray: this driver's node address is then 127.0.0.1 too
    from ray.cluster_utils import Cluster

    cloudpickle.register_pickle_by_value(sys.modules[__name__])  # the workers need not import tests/
    loopback = {"node_ip_address": "127.0.0.1", "num_cpus": 1}
    cluster = Cluster(initialize_head=True, head_node_args={**loopback, "include_dashboard": False},
                      enable_token_auth=False)
    try:
        worker = cluster.add_node(**loopback)
        cluster.wait_for_nodes()
        head_id, worker_id = cluster.head_node.node_id, worker.node_id
        listening = _listening({os.getpid(), *(p.pid for p in psutil.Process().children(recursive=True))})
        assert listening and all(ipaddress.ip_address(a.rsplit(":", 1)[0].strip("[]").removeprefix("::ffff:"))
                                 .is_loopback for a in listening), listening

        def scenes(nodes: Path) -> dict[str, set[str]]:
            found: dict[str, set[str]] = {}
            for p in nodes.iterdir():
                scene, node = p.name.split(".")
                found.setdefault(scene, set()).add(node)
            return found

        with session(cluster.address) as connected:
            assert connected.is_initialized() and len(connected.nodes()) == 2
            # generate: the scenes' tasks on both nodes, the local backend's dataset byte for byte
            nodes = tmp_path / "nodes"
            nodes.mkdir()
            generate(DOMAINS, 3, seed=4, out=tmp_path / "two-nodes", width=SIZE[0], height=SIZE[1], progress=False,
                     backend="ray", address=cluster.address,
                     scene_fn=functools.partial(_record_node, str(nodes), None))
            assert set().union(*scenes(nodes).values()) == {head_id, worker_id}
            assert _files(tmp_path / "two-nodes") == _files(local_dataset)
            assert connected.is_initialized()  # generate used the open session and left it open

            # a sweep of one-CPU trials: the first two at once, one on each node; the third in the process of
            # whichever ended first (Tune's reuse_actors), and still the run `train` makes
            data = write_fixture_dataset(tmp_path / "data", per_domain=8, size=(36, 64))
            out = tmp_path / "sweep"
            summary = run_sweep(load_sweep(_tiny_sweep(tmp_path, data, ("cl", "ft", "joint"))), out,
                                address=cluster.address, log=lambda *_: 0, progress=False)
            assert not summary["failed"], summary["failed"]
            results = _trial_results(out)
            assert {results["cl"]["node"], results["ft"]["node"]} == {head_id, worker_id}
            assert results["joint"]["pid"] in {results["cl"]["pid"], results["ft"]["pid"]}
            assert _same_as_train(out / "runs" / "joint", tmp_path)

            # the worker node is lost while it renders a scene: Ray runs that task again on the head
            nodes = tmp_path / "nodes-lost"
            nodes.mkdir()
            marker = tmp_path / "held"
            job = functools.partial(generate, DOMAINS, 3, seed=4, out=tmp_path / "lost", width=SIZE[0],
                                    height=SIZE[1], progress=False, backend="ray", address=cluster.address,
                                    scene_fn=functools.partial(_record_node, str(nodes), (str(marker), head_id)))
            with concurrent.futures.ThreadPoolExecutor(1) as pool:
                done = pool.submit(job)
                deadline = time.monotonic() + 120
                while not marker.exists() and not done.done() and time.monotonic() < deadline:
                    time.sleep(0.1)
                assert marker.exists(), "no scene started on the worker node"
                cluster.remove_node(worker)
                done.result(timeout=300)
            # started on the worker, redone on the head
            assert scenes(nodes)[marker.read_text()] == {head_id, worker_id}
            assert _files(tmp_path / "lost") == _files(local_dataset)
            assert not list((tmp_path / "lost").rglob(".tmp"))

            # a new worker node is lost while it trains a trial: Tune runs the trial again on the head, where it
            # resumes from the run folder's last finished domain, and the sweep ends as `train` would have
            cluster.add_node(**loopback)
            cluster.wait_for_nodes()
            worker = next(n for n in cluster.worker_nodes)
            out = tmp_path / "sweep-lost"
            spec = load_sweep(_tiny_sweep(tmp_path, data, ("cl", "ft"), epochs=4, max_failures=1))
            with concurrent.futures.ThreadPoolExecutor(1) as pool:
                done = pool.submit(run_sweep, spec, out, address=cluster.address, log=lambda *_: 0, progress=False)
                started = [out / "runs" / name / "config.yaml" for name in ("cl", "ft")]
                deadline = time.monotonic() + 180
                while not all(p.exists() for p in started) and not done.done() and time.monotonic() < deadline:
                    time.sleep(0.05)
                assert all(p.exists() for p in started), "the two trials did not start together (one on each node)"
                cluster.remove_node(worker)
                summary = done.result(timeout=600)
            assert not summary["failed"], summary["failed"]
            results = _trial_results(out)
            assert {results["cl"]["node"], results["ft"]["node"]} == {head_id}  # both finished on the head
            assert _same_as_train(out / "runs" / "cl", tmp_path) and _same_as_train(out / "runs" / "ft", tmp_path)
        assert not connected.is_initialized()  # the session that opened the connection closed it
    finally:
        ray.shutdown()
        cluster.shutdown()

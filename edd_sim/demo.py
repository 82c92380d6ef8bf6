"""``make demo`` / ``edd-sim demo``: the whole loop on a built-in default.

With no data supplied, on the CPU:

1. generate a six-domain rendered sequence (the paper's domains, 600 images each) in the
   real datasets' layout, with its summary and a contact sheet;
2. train EDD (dual-branch, bbox decomposition) with replay in the Default order, beside
   EDD with the silhouette decomposition, a single-branch baseline (full image) with
   replay, EDD without replay (FT), EDD trained jointly on all domains and EDD with
   replay in the Complexity-up order;
3. evaluate them and write the paper-style results table with the reference rows (the
   no-image floor, the noise-free ceiling, the perception oracle, mask geometry), the
   fraction of the floor-to-ceiling gap each closes, and the paper's claims as paired
   comparisons with EDD;
4. stress-test bbox and silhouette EDD with two mask-corruption kinds at three severities
   (on the first 50 test images of each domain in each fold);
5. probe EDD on two rendered shifts and on counterfactual pairs;
6. write the report (``report.md``) and Rerun recordings.

With ``data`` (the real MannersDB+ / OfficeDB root) it trains on the real images
instead — decomposed from a cached Detections file of the best segmentation source
available here — and probes on rendered shifts.

Encoders start from ImageNet weights where their file is here (the paper), otherwise from
the shipped sim-pretrained encoder (``edd-sim pretrain``) with all 19 blocks frozen, so only the
LayerNorms and the head train (``learners.frozen``; the learning curve's best setting),
otherwise from random weights. The default is small (2 folds, 128x72) and its training
recipe is not the paper's: a 300-sample replay buffer, lr 0.0003, up to 30 epochs per
domain with patience 10 and no minimum improvement (``scenes/sweeps/recipe.yaml`` measured
why, on other seeds). It shows every stage working and where the learner stands against
its references, not the paper's numbers.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path

from edd_sim.constants import PAPER_DOMAINS
from learners.claims import CLAIMS

RUNS = {  # name: (arch, regime, strategy, order)
    "edd-cl": ("dual", "cl", "bbox", "default"),
    "edd-sil-cl": ("dual", "cl", "silhouette", "default"),
    "single-cl": ("single", "cl", "nodec", "default"),
    "edd-ft": ("dual", "ft", "bbox", "default"),
    "edd-joint": ("dual", "joint", "bbox", "default"),
    "edd-cl-cup": ("dual", "cl", "bbox", "complexity-up"),
}
# The paper's claims, each a paired comparison with edd-cl on the same folds: learners.claims.CLAIMS (run,
# what it tests, metric, expected sign); `edd-sim sweep claims` tests them on 3 datasets x 5 folds.


@dataclass(frozen=True)
class DemoConfig:
    out: Path = Path("out/demo")
    per_domain: int = 600
    seed: int = 0
    workers: int = 2
    data: Path | None = None  # real datasets: train on them instead of the rendered sequence
    folds: int = 2
    # The training recipe of scenes/sweeps/recipe.yaml's best trial (measured on seeds 1 and 2, not on the
    # demo's seed 0): with the paper's min delta (0.003, a tenth of the loss) later domains keep their
    # first epoch; without it, a 60-sample buffer forgets (README: "The training recipe").
    epochs: int = 30
    patience: int = 10
    lr: float = 0.0003
    min_delta: float = 0.0
    buffer: int = 300
    stress_per_domain: int = 50  # test images per domain and fold in the stress test
    freeze_blocks: int = 19  # MobileNetV2 blocks kept frozen with the sim-pretrained encoder (learners.frozen)
    train_size: tuple[int, int] = (72, 128)  # H, W
    threads: int = 0  # torch threads per run; 0 = torch's default (one run at a time) or 1 (runs in parallel)
    train_workers: int = 2  # runs trained at once, each in its own process
    weights: str = "auto"  # auto: imagenet if present, else the shipped sim-pretrained encoder, else none
    corruptions: tuple[str, ...] = ("missed", "dilate")
    severities: tuple[int, ...] = (1, 3, 5)
    shifts: tuple[str, ...] = ("dim:3", "nao")
    per_shift: int = 4
    pairs: int = 6


def run_demo(cfg: DemoConfig, log=print, command: str | None = None) -> dict[str, Path]:
    """Run the demo into ``cfg.out``; ``command`` is what the results file names as its producer."""
    from edd_sim import demo_results, results
    from edd_sim.data.scene_jobs import shared_pool

    out = Path(cfg.out)
    recorder = results.start("demo", code=demo_results.CODE, command=command,
                             refresh=f"make demo && python scripts/figures.py record demo {out}/results.json")
    reused = [name for name in ("data", "runs") if (out / name).exists()]
    written: dict[str, Path] = {}
    timings: dict[str, float] = {}

    def step(name: str, fn):
        t0, c0 = time.perf_counter(), _cpu_seconds()
        result = fn()
        wall, (user, system) = time.perf_counter() - t0, (b - a for a, b in zip(c0, _cpu_seconds()))
        timings[name] = {"wall": wall, "user": user, "sys": system}
        log(f"    ({wall:.0f} s; {(user + system) / max(wall, 1e-9):.2f} cores busy, {system:.0f} s of it in the kernel)")
        return result

    if cfg.weights != "auto":  # a bad --weights fails before any rendering
        from learners.weights import check_file

        check_file(cfg.weights)
    with shared_pool(cfg.workers):  # one set of worker processes for the rendering, the runs and the probe
        _steps(cfg, out, written, step, log)
    written["report"] = _report(cfg, out, written, timings)
    setting = _setting(cfg) + (f"; reused from an earlier run in OUT: {', '.join(reused)}" if reused else "")
    written["results.json"] = demo_results.write(recorder, out, timings=timings, setting=setting)
    return written


def _steps(cfg: DemoConfig, out: Path, written: dict, step, log) -> None:
    log(f"[1/6] data -> {out / 'data'}")
    data = step("data", lambda: _data(cfg, out, written, log))
    log("[2/6] training " + ", ".join(RUNS))
    runs = step("train", lambda: _train(cfg, data, out, log))
    written.update({f"run {name}": path for name, path in runs.items()})
    log("[3/6] results table")
    written["results"] = step("results", lambda: _results(runs, out, cfg.workers))
    log(f"[4/6] stress test of edd-cl vs edd-sil-cl: {', '.join(cfg.corruptions)} at severities {cfg.severities} "
        f"({cfg.stress_per_domain} test images per domain and fold)")
    written["stress"] = step("stress", lambda: _stress(cfg, [runs["edd-cl"], runs["edd-sil-cl"]], data, out))
    log(f"[5/6] probe of edd-cl: {', '.join(cfg.shifts)} and counterfactual pairs")
    written["probe"] = step("probe", lambda: _probe(cfg, runs["edd-cl"], out))
    log("[6/6] report and Rerun recording")
    written["recording"] = step("recording", lambda: _recording(runs["edd-cl"], out / "edd-cl.rrd", log))


def _cpu_seconds() -> tuple[float, float]:
    """User and system CPU seconds of this process, of its finished children and of the live ones (the shared
    render pool's processes live through every step)."""
    import resource

    import psutil

    own, children = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    user, system = own.ru_utime + children.ru_utime, own.ru_stime + children.ru_stime
    for child in psutil.Process().children(recursive=True):
        try:
            times = child.cpu_times()
        except psutil.Error:  # ended meanwhile: counted in RUSAGE_CHILDREN once reaped
            continue
        user, system = user + times.user, system + times.system
    return user, system


# ---------------------------------------------------------------- steps
def _data(cfg: DemoConfig, out: Path, written: dict, log) -> Path:
    from edd_sim.data.dataset import load_dataset
    from edd_sim.data.generate import generate
    from edd_sim.data.info import render_text, summarise
    from edd_sim.io import atomic_write

    if cfg.data is not None:
        table = load_dataset(cfg.data, robot="Pepper")
        written["data"] = Path(cfg.data)
        written["summary"] = atomic_write(out / "data-summary.txt", render_text(summarise(table)).encode())
        return Path(cfg.data)
    generate(list(PAPER_DOMAINS), cfg.per_domain, seed=cfg.seed, out=out / "data", workers=cfg.workers)
    table = load_dataset(out / "data")
    written["data"] = out / "data"
    written["summary"] = atomic_write(out / "data-summary.txt", render_text(summarise(table)).encode())
    written["contact sheet"] = _contact_sheet(table, out / "contact-sheet.png")
    return out / "data"


def _contact_sheet(table, path: Path) -> Path:
    """Two scenes per domain with their mask overlays."""
    from viz.plots import scene_sheet

    scene_sheet(table, path=path, n=2 * table["domain"].nunique(), columns=4, tile_width=256)
    return path


def _weights(cfg: DemoConfig) -> str:
    """``auto``: ImageNet where its file is here (the paper's path), else the shipped sim-pretrained
    encoder, else random weights."""
    from learners.networks import find_imagenet_weights
    from learners.weights import shipped_path

    if cfg.weights != "auto":
        return cfg.weights
    if find_imagenet_weights():
        return "imagenet"
    return "sim" if shipped_path("sim").is_file() else "none"


INIT_NAMES = {"imagenet": "ImageNet", "sim": "sim-pretrained (edd-sim pretrain)", "none": "random"}


def _run_configs(cfg: DemoConfig, data: Path, detections: Path | None) -> dict:
    from learners.protocol import RunConfig

    weights = _weights(cfg)
    # Parallel runs take one torch thread each (two threads per run would fight over the cores); the thread
    # count is part of a run's fingerprint, so --train-workers 1 --threads 1 reproduces them byte for byte.
    threads = cfg.threads or (1 if cfg.train_workers > 1 else 0)
    return {name: RunConfig(data=str(data), regime=regime, arch=arch, strategy=strategy, order=order,
                            folds=cfg.folds, epochs=cfg.epochs, patience=cfg.patience, lr=cfg.lr,
                            min_delta=cfg.min_delta, buffer=cfg.buffer, weights=weights,
                            cache=str(cfg.out / "cache"),  # one folder: images, views and trunk outputs shared
                            freeze_blocks=cfg.freeze_blocks if weights == "sim" else 0, size=cfg.train_size,
                            threads=threads, detections=str(detections) if detections else None,
                            robot="Pepper" if cfg.data is not None else None)
            for name, (arch, regime, strategy, order) in RUNS.items()}


def _train_one(run_cfg, folder: str) -> tuple[str, float]:
    """One run in a worker process (no progress bars: several runs share the terminal)."""
    from learners.runner import run_experiment

    t0 = time.perf_counter()
    return str(run_experiment(run_cfg, Path(folder), progress=False, log=lambda *_: None)), time.perf_counter() - t0


def _train(cfg: DemoConfig, data: Path, out: Path, log) -> dict[str, Path]:
    """The six runs, one after another or ``train_workers`` at a time, sharing one cache folder. The
    images are read once, here; runs that share views and trunk outputs (``learners.runner.shared_builds``:
    every order, regime and method of one strategy and architecture) wait for the first of them, which builds
    them, so nothing is computed twice."""
    from learners.protocol import load_inputs
    from learners.runner import read_images_once, run_experiment, shared_builds

    detections = _real_detections(data, out, log) if cfg.data is not None else None
    configs = _run_configs(cfg, data, detections)
    for name, (arch, regime, strategy, order) in RUNS.items():
        log(f"    {name}: {arch}-branch, {regime}, {strategy}, order {order}")
    first = next(iter(configs.values()))  # the six runs read the same data, detections and size
    df, _, dets = load_inputs(first)
    read_images_once([(first, df, dets)])
    if cfg.train_workers <= 1:
        return {name: run_experiment(c, out / "runs" / name, progress=True, log=log) for name, c in configs.items()}

    from concurrent.futures import FIRST_COMPLETED, wait

    from edd_sim.data.scene_jobs import worker_pool

    builders: dict[tuple, str] = {}  # shared views and trunks -> the first run using them
    waiting: dict[str, list[str]] = {}  # builder -> runs that wait for its views and trunk outputs
    for name, c in configs.items():
        shared = shared_builds(c)
        builders.setdefault(shared, name)
        if builders[shared] != name:
            waiting.setdefault(builders[shared], []).append(name)
    runs: dict[str, Path] = {}
    with worker_pool(cfg.train_workers) as pool:
        pending = {pool.submit(_train_one, configs[n], str(out / "runs" / n)): n for n in configs if n in builders.values()}
        while pending:
            done, _ = wait(pending, return_when=FIRST_COMPLETED)
            for future in done:
                name = pending.pop(future)
                path, seconds = future.result()
                runs[name] = Path(path)
                log(f"    {name}: done ({seconds:.0f} s) -> {path}")
                for follower in waiting.get(name, []):
                    pending[pool.submit(_train_one, configs[follower], str(out / "runs" / follower))] = follower
    return {name: runs[name] for name in RUNS}


def _segmenter() -> str:
    """The best segmentation source that runs here, for real images (they have no ground-truth masks)."""
    from edd_sim.segmentation.grounded_sam import missing_packages, missing_weights

    return "grounded-sam" if not missing_packages() and not missing_weights() else "mediapipe"


def _real_detections(data: Path, out: Path, log) -> Path:
    from edd_sim.segmentation.segment import segment_dataset

    source = _segmenter()
    log(f"    segmenting the real images with {source}")
    return segment_dataset(data, source, out=out / f"detections-{source}.npz", robot="Pepper")


def _results(runs: dict[str, Path], out: Path, workers: int = 1) -> Path:
    """The paper-style table (one row per run, then the reference rows: no-image floor, noise-free
    ceiling, perception oracle, mask geometry) and the fraction of the floor-to-ceiling gap each run
    closes, as markdown and CSV."""
    import pandas as pd

    from learners import metrics as M
    from learners.protocol import write_csv
    from learners.references import LABELS, gap_row, gap_text, reference_summaries

    from edd_sim.io import atomic_write
    from edd_sim.io import markdown_table

    summaries = {name: json.loads((run / "metrics.json").read_text()) for name, run in runs.items()}
    first = next(iter(runs.values()))  # every run shares the data, seed and folds, hence the splits
    refs = reference_summaries(first, names=tuple(LABELS), workers=workers)  # the two learned ones side by side
    frame = M.paper_table({label: s["summary"] for label, s in {**summaries, **refs}.items()})
    write_csv(out / "results.csv", frame)
    text = markdown_table(frame.columns, frame.to_numpy()) + "\n"
    floor, ceiling = refs[LABELS["floor"]], refs.get(LABELS["ceiling"])
    if ceiling is not None:
        gaps = {label: gap_row(s, floor, ceiling=ceiling) for label, s in {**summaries, **refs}.items()}
        cols = ["run", "RMSE gap closed", "PCC gap closed", "CCC gap closed", "PCC - floor", "CCC - floor"]
        fpcc, fccc = gaps[LABELS["floor"]]["pcc"], gaps[LABELS["floor"]]["ccc"]
        rows = [[label, *(gap_text(g, m) for m in ("rmse", "pcc", "ccc")),
                 f"{g['pcc'] - fpcc:+.3f}", f"{g['ccc'] - fccc:+.3f}"] for label, g in gaps.items()]
        write_csv(out / "gap.csv", pd.DataFrame(rows, columns=cols))
        text += ("\nFraction of the floor-to-ceiling gap closed (0 = the no-image floor, 1 = the noise-free "
                 "ceiling; per fold, mean (SD)):\n\n" + markdown_table(cols, rows) + "\n")
    claims = claims_table(summaries)
    write_csv(out / "claims.csv", claims)
    text += ("\nThe paper's claims, each a paired comparison with edd-cl on the same folds (difference = run - "
             "edd-cl, mean and 95 % t-interval over the folds; *detectable*: the difference this design finds "
             "with 80 % power; the folds share one dataset, so this is not a replication: `edd-sim sweep "
             "claims` tests the claims on 3 rendered datasets x 5 folds, docs/claims.md):\n\n"
             + markdown_table(claims.columns, claims.to_numpy()) + "\n")
    return atomic_write(out / "results.md", text.encode())


def claims_table(summaries: dict[str, dict]):
    """One row per entry of CLAIMS present in ``summaries`` (run name -> metrics.json content): the
    paired difference with edd-cl, its 95 % t-interval and verdict (:mod:`learners.claims`). The demo has
    one dataset, so the unit is the fold (flagged: folds share images; ``edd-sim sweep claims`` replicates
    over datasets)."""
    import pandas as pd

    from learners.claims import against_paper, fold_differences, interval, interval_text, unit_text

    rows = []
    for c in CLAIMS:
        if c.run not in summaries or c.base not in summaries:
            continue
        run, base = summaries[c.run]["summary"], summaries[c.base]["summary"]
        row = interval(fold_differences({0: run}, {0: base}, metric=c.metric), c.expected)
        rows.append([c.text, c.run, c.metric.upper(), f"{run['overall'][c.metric]['mean']:.3f}",
                     f"{base['overall'][c.metric]['mean']:.3f}", interval_text(row), f"{row['mde']:.3f}",
                     unit_text(row), row["verdict"], "--" if c.paper is None else f"{c.paper:+.2f}",
                     against_paper(row, c.paper)])
    return pd.DataFrame(rows, columns=["claim", "run", "metric", "run value", "edd-cl value",
                                       "difference [95 % interval]", "detectable", "unit", "verdict",
                                       "paper (real data)", "against the paper"])


def _stress(cfg: DemoConfig, runs: list[Path], data: Path, out: Path) -> Path:
    """Both runs side by side under the same corruptions; each run also gets its own RUN/stress."""
    from edd_sim.segmentation.stress import stress

    base = "gt" if cfg.data is None else _segmenter()  # real images: corrupt the segmenter's masks
    written = stress(runs, data=data, sources=[base], corruptions=list(cfg.corruptions),
                     severities=list(cfg.severities),
                     base=base, seed=cfg.seed, out=out / "stress", threads=cfg.threads,  # 0: torch's (both cores)
                     per_domain=cfg.stress_per_domain)
    return written["compare"] / "summary.md"


def _probe(cfg: DemoConfig, run: Path, out: Path) -> Path:
    from edd_sim.probe.run import probe_run

    return probe_run(run, shifts=list(cfg.shifts), per_shift=cfg.per_shift, seed=cfg.seed + 1, out=out / "probe",
                     pairs=cfg.pairs, workers=cfg.workers, threads=cfg.threads)["summary"]


def _recording(run: Path, path: Path, log) -> Path:
    from viz.rerun_blueprint import new_recording, run_blueprint
    from viz.rerun_run import log_run, read_run

    files = read_run(run)
    rec = new_recording()
    path.parent.mkdir(parents=True, exist_ok=True)
    rec.save(path, default_blueprint=run_blueprint(files, images=True))
    log_run(files, rec, limit=60, log=log)
    rec.flush()
    rec.disconnect()
    return path


def _setting(cfg: DemoConfig) -> str:
    weights = _weights(cfg)
    data = f"real datasets at {cfg.data}" if cfg.data else f"{cfg.per_domain} rendered images per paper domain (seed {cfg.seed})"
    return (f"{data}; {cfg.folds} folds, up to {cfg.epochs} epochs per domain (patience {cfg.patience}, min delta "
            f"{cfg.min_delta}), lr {cfg.lr}, replay buffer {cfg.buffer}, training at {cfg.train_size[1]}x"
            f"{cfg.train_size[0]}, {cfg.freeze_blocks} blocks frozen, encoders from "
            f"{INIT_NAMES.get(weights, weights)} weights")


def _report(cfg: DemoConfig, out: Path, written: dict[str, Path], timings: dict[str, float]) -> Path:
    from edd_sim.io import atomic_write

    def rel(path: Path) -> str:
        return str(Path(path).resolve().relative_to(out.resolve())) if str(Path(path).resolve()).startswith(
            str(out.resolve())) else str(path)

    lines = [
        "# edd-sim demo report", "", f"Data: {_setting(cfg)}.", "",
        "## Results (mean (SD) over folds; RMSE and BWT lower is better)", "",
        Path(written["results"]).read_text(), "",
        f"- stress test: [{rel(written['stress'])}]({rel(written['stress'])})",
        f"- probe: [{rel(written['probe'])}]({rel(written['probe'])})",
        f"- Rerun recording: `rerun {written['recording']}` (or `edd-sim view {written['run edd-cl']} --web`)",
        "", "## Time per step (this invocation: data and runs already complete in OUT are reused)", "",
        "| step | wall (s) | user (s) | sys (s) | cores busy |", "|---|---|---|---|---|",
        *[f"| {name} | {t['wall']:.0f} | {t['user']:.0f} | {t['sys']:.0f} | {(t['user'] + t['sys']) / max(t['wall'], 1e-9):.2f} |"
          for name, t in timings.items()],
        f"| all | {sum(t['wall'] for t in timings.values()):.0f} | {sum(t['user'] for t in timings.values()):.0f} | "
        f"{sum(t['sys'] for t in timings.values()):.0f} | "
        f"{sum(t['user'] + t['sys'] for t in timings.values()) / max(sum(t['wall'] for t in timings.values()), 1e-9):.2f} |",
    ]
    return atomic_write(out / "report.md", "\n".join(lines).encode())

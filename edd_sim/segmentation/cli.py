"""``edd-sim segment`` and ``edd-sim stress``: thin wrappers over :mod:`.segment` and :mod:`.stress`.

Registered in :mod:`edd_sim.cli`; torch and the segmenters are imported inside the commands.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import List, Optional

import typer

from edd_sim.errors import USER_ERRORS, EddSimError


def _fail(exc: Exception) -> None:
    typer.secho(f"error: {exc}", fg=typer.colors.RED, err=True)
    raise typer.Exit(2)


def _settings(items: list[str]) -> dict:
    out = {}
    for item in items or []:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise typer.BadParameter(f"--setting {item!r}: expected KEY=VALUE, e.g. threshold=0.4")
        try:
            out[key.strip()] = json.loads(value)
        except json.JSONDecodeError:
            out[key.strip()] = value
    return out


def segment(
    data: Path = typer.Argument(..., help="Dataset root (rendered or real)."),
    *, results: Optional[Path] = typer.Argument(None, help="With --source coco: the segmenter's COCO results (or "
                                             "COCO dataset) JSON file."),
    source: str = typer.Option(..., "--source", help="Segmentation source: gt | hog | mediapipe | grounded-sam | "
                               "coco (a COCO file: --source coco RESULTS.json)."),
    categories: Optional[str] = typer.Option(None, help="--source coco: category ids or names to human|robot|dog|"
                                             "cat, e.g. 1=human,18=dog | person=human | coco (COCO 2017's ids) | "
                                             "a YAML file (default: the file's category names)."),
    coco_images: Optional[Path] = typer.Option(None, help="--source coco: a COCO file listing the images (id, "
                                               "file_name) when the results name images by number, e.g. the "
                                               ".gt.json --export-coco writes."),
    export_coco: Optional[Path] = typer.Option(None, help="Also write the Detections as COCO results (OUT.json) "
                                               "and a COCO ground-truth file (OUT.gt.json; annotations for "
                                               "rendered data), scored with pycocotools' COCOeval."),
    corrupt: Optional[List[str]] = typer.Option(None, "--corrupt", help="KIND:SEVERITY (repeat to compose, in "
                                                "order), e.g. --corrupt missed:3 --corrupt dilate:2."),
    seed: int = typer.Option(0, help="Corruption seed (per image: seed, image id, corruption)."),
    out: Path = typer.Option(..., "--out", help="Detections file to write (.npz); re-running resumes."),
    setting: Optional[List[str]] = typer.Option(None, "--setting", help="Source setting KEY=VALUE (repeatable), "
                                                "e.g. --setting threshold=0.4."),
    robot: Optional[str] = typer.Option(None, help="Only this robot's images."),
    domains: Optional[str] = typer.Option(None, help="Only these domains (A,B,C)."),
    chunk: int = typer.Option(32, min=1, help="Images per resumable chunk."),
    overwrite: bool = typer.Option(False, help="Replace an existing OUT (or unfinished run) of other settings."),
    quiet: bool = typer.Option(False, help="No progress bar."),
    stop_after: Optional[int] = typer.Option(None, hidden=True, help="Stop after N images (tests of resuming)."),
) -> None:
    """Run a segmentation source (optionally corrupted) over a dataset and cache its Detections in one file."""
    from edd_sim.guard import interruptible
    from edd_sim.segmentation.segment import segment_dataset

    settings = _settings(setting)
    if source == "coco":
        if results is None:
            _fail(EddSimError("--source coco: give the COCO results file: edd-sim segment DATA --source coco "
                             "RESULTS.json --out DETS.npz"))
        settings.update(path=str(results), categories=categories, images=str(coco_images) if coco_images else None)
    elif results is not None or categories is not None or coco_images is not None:
        given = "a second argument" if results is not None else "--categories" if categories else "--coco-images"
        _fail(EddSimError(f"{given} is only for --source coco (a COCO results file), not --source {source}"))
    try:
        with interruptible(f"finished chunks are kept beside {out}: run the same command again to resume"):
            segment_dataset(data, source, corruptions=corrupt or [], seed=seed, out=out, robot=robot,
                            domains=[d.strip() for d in domains.split(",") if d.strip()] if domains else None,
                            settings=settings, chunk=chunk, overwrite=overwrite, progress=not quiet,
                            stop_after=stop_after, export_coco=export_coco, log=typer.echo)
    except USER_ERRORS as exc:
        _fail(exc)


def stress(
    runs: List[Path] = typer.Argument(..., help="Trained run folder(s); several (e.g. a bbox and a silhouette "
                                      "run) are compared side by side."),
    *, data: Optional[Path] = typer.Option(None, help="Dataset the runs were trained on (default: the first run's)."),
    sources: Optional[str] = typer.Option(None, help="Sources evaluated as they are: names or Detections files "
                                          "(DETS.npz, e.g. imported COCO results) (default gt,hog,mediapipe; "
                                          "unavailable defaults are skipped)."),
    corruptions: str = typer.Option("all", help="Corruption kinds wrapping --base: all | none | missed,dilate,..."),
    severities: str = typer.Option("1-5", help="Severities: 1-5 | 1,3,5 (the clean source, 0, is always run)."),
    base: str = typer.Option("gt", help="Source the corruptions wrap."),
    seed: int = typer.Option(0, help="Corruption seed."),
    out: Optional[Path] = typer.Option(None, help="Output folder (default RUN/stress; with several runs the "
                                       "comparison folder, default stress-RUN1-vs-RUN2 beside RUN1)."),
    threads: Optional[int] = typer.Option(None, help="torch CPU threads (default: the run's)."),
    per_domain: Optional[int] = typer.Option(None, help="Only the first N test images of each domain in each "
                                             "fold (default: all)."),
    quiet: bool = typer.Option(False, help="No progress bars."),
) -> None:
    """Evaluate trained runs with their test images decomposed from each source and corruption level."""
    from edd_sim.segmentation.stress import stress as run

    from edd_sim.guard import interruptible

    try:
        with interruptible("stress writes its results at the end, so nothing was written: run it again"):
            written = run(runs, data=data, sources=sources, corruptions=corruptions, severities=severities, base=base,
                          seed=seed, out=out, threads=threads,
                          progress=not quiet, log=typer.echo, per_domain=per_domain)
    except USER_ERRORS as exc:
        _fail(exc)
    for label, folder in written.items():
        typer.echo(f"  {label}: {folder / 'summary.md'}")

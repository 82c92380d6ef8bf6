"""Rerun blueprints of datasets and runs, a new recording stream, and reading a recording back.

:func:`dataset_blueprint` / :func:`run_blueprint` lay out what :func:`viz.rerun_log.log_dataset` and
:func:`viz.rerun_run.log_run` log; :func:`read_recording` summarises an .rrd file.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from .rerun_log import APP_ID, rerun_sdk, entity_part, view_names
from .rerun_run import RunFiles, log_run, read_run
from edd_sim.errors import EddSimError


# ---------------------------------------------------------------- blueprints
def panels(timeline: str):
    """The side panels of every edd-sim blueprint: collapsed, the time panel paused on ``timeline``."""
    import rerun.blueprint as rrb

    return [rrb.BlueprintPanel(state="collapsed"), rrb.SelectionPanel(state="collapsed"),
            rrb.TimePanel(state="collapsed", timeline=timeline, play_state="paused")]


def dataset_layout(strategy: str = "bbox", *, sources=(), predicted: bool = False, name: str = "Images"):
    """The per-image layout: frame + masks + boxes, views, scores, scene text (a container)."""
    import rerun.blueprint as rrb

    names = view_names(strategy, 2)
    view_panes = []
    for n in names:
        contents = [f"+ /views/{n}"] + (["+ /views/decoys"] if n == "env" and strategy == "bbox" else [])
        view_panes.append(rrb.Spatial2DView(origin="/views", contents=contents, name=f"{n} view ({strategy})"))
    left = [rrb.Spatial2DView(origin="/images", name="RGB · instances · boxes"), rrb.Horizontal(*view_panes)]
    if sources:
        tabs = []
        for s in sources:
            p = f"/compare/{entity_part(s)}"
            tabs.append(rrb.Spatial2DView(origin=p, contents=[f"+ {p}/diff", f"+ {p}/boxes"],
                                          name=f"{s} vs GT (green both, red missed, blue extra)"))
            tabs.append(rrb.Spatial2DView(origin=p, contents=["+ /images/rgb", f"+ {p}/masks", f"+ {p}/boxes"],
                                          name=f"{s} masks"))
        left.append(rrb.Tabs(*tabs))
    bars = ["+ /scores/true", "+ /scores/expected"] + (["+ /scores/pred"] if predicted else []) + ["+ /scores/scale"]
    series = "blue true · grey expected" + (" · orange pred" if predicted else "")
    no_legend = rrb.PlotLegend(visible=False)  # the title names the series: the legend would cover the bars
    right = [rrb.BarChartView(origin="/scores", contents=bars, plot_legend=no_legend, name=f"scores 1-5: {series}"),
             rrb.TextDocumentView(origin="/scores/actions", name="actions at bars 0-8")]
    if predicted:
        right.append(rrb.BarChartView(origin="/scores", contents=["+ /scores/error"], plot_legend=no_legend,
                                      name="error: pred − true per action (bars 0-8 as above)"))
    right.append(rrb.Tabs(rrb.TextDocumentView(origin="/scene/features", name="scene"),
                          rrb.TextDocumentView(origin="/scores/table", name="score table")))
    shares = [5, 1] + ([3] if predicted else []) + [4]
    return rrb.Horizontal(rrb.Vertical(*left, row_shares=[3, 2] + ([2] if sources else [])),
                          rrb.Vertical(*right, row_shares=shares), column_shares=[3, 2], name=name)


def dataset_blueprint(strategy: str = "bbox", sources=(), predicted: bool = False):
    import rerun.blueprint as rrb

    return rrb.Blueprint(dataset_layout(strategy, sources=sources, predicted=predicted), *panels("image"),
                         collapse_panels=False)


def training_layout(run: RunFiles):
    """Loss and validation curves, RMSE per domain after each domain, R, metrics."""
    import rerun.blueprint as rrb

    folds = run.folds
    names = list(dict.fromkeys(run.history["trained_through"])) if run.history is not None else run.order
    loss = [f"+ /train/fold{k}/{entity_part(n)}/loss" for k in folds for n in names]
    val = [f"+ /train/fold{k}/{entity_part(n)}/val" for k in folds for n in names]
    curves = rrb.Vertical(
        rrb.TimeSeriesView(origin="/train", contents=loss, name="training loss (per domain, step = epoch)"),
        rrb.TimeSeriesView(origin="/train", contents=val, name="validation loss"),
        rrb.TimeSeriesView(origin="/eval", contents=[f"+ /eval/fold{k}/rmse/**" for k in folds],
                           name="RMSE per domain after each trained domain"),
    )
    what = "rows: trained through, columns: evaluated on, RMSE"
    r_views = [rrb.Spatial2DView(origin="/eval/R/mean", name=f"R mean over folds ({what})")]
    r_views += [rrb.Spatial2DView(origin=f"/eval/R/fold{k}", name=f"R fold {k}, fills in ({what})") for k in folds]
    right = rrb.Vertical(rrb.TextDocumentView(origin="/eval/metrics", name="metrics"), rrb.Tabs(*r_views),
                         row_shares=[3, 2])
    return rrb.Horizontal(curves, right, column_shares=[3, 2], name="Training")


def run_blueprint(run: RunFiles, images: bool = True, sources=()):
    """Tabs: Training (active; timeline ``step``) and the run's test Images (timeline ``image``)."""
    import rerun.blueprint as rrb

    tabs = [training_layout(run)]
    if images:
        tabs.append(dataset_layout(run.config.get("strategy", "bbox"), sources=sources, predicted=True,
                                   name="Images (switch the timeline to 'image')"))
    if run.stress is not None:
        tabs.append(rrb.TimeSeriesView(origin="/stress", name="robustness (timeline 'severity')"))
    return rrb.Blueprint(rrb.Tabs(*tabs, active_tab=0) if len(tabs) > 1 else tabs[0], *panels("step"),
                         collapse_panels=False)


# ---------------------------------------------------------------- one call
def new_recording(recording_id: str | None = None):
    """A recording stream of the ``edd-sim`` application (not the global one)."""
    return rerun_sdk().RecordingStream(APP_ID, recording_id=recording_id)


def record_run(run: str | Path, rrd: str | Path, *, images: bool = True, limit: int | None = None,
               log: Callable[[str], None] = print) -> Path:
    """Write a run folder as a Rerun recording with its blueprint (what ``edd-sim view RUN --save`` does).

    Args:
        run: A run folder written by ``edd-sim train`` or :func:`edd_sim.run_experiment`.
        rrd: The recording to write (``.rrd``); it appears only once complete.
        images: Also log the run's test images with true and predicted scores, where the run's
            dataset can be read.
        limit: Log only the first N test images (None: all).
        log: Called with a line for each note (images that cannot be shown).

    Returns:
        The path of the recording (open it with ``rerun PATH``).
    """
    from edd_sim.io import atomic_path

    files = read_run(run)
    data = files.config.get("data")
    images = images and bool(data) and Path(data).exists() and files.predictions is not None
    sources = ["run"] if images and files.config.get("detections") else []
    rrd = Path(rrd)
    rrd.parent.mkdir(parents=True, exist_ok=True)
    rec = new_recording()
    with atomic_path(rrd) as partial:
        rec.save(partial, default_blueprint=run_blueprint(files, images=images, sources=sources))
        log_run(files, rec, images=images, limit=limit, log=log)
        rec.disconnect()
    return rrd


# ---------------------------------------------------------------- reading a recording back
@dataclass
class RecordingSummary:
    """What an .rrd holds: rows per entity (temporal and static), timelines, blueprint views."""

    application_id: str
    rows: dict[str, int]  # entity path -> temporal rows
    static: set[str]  # entity paths with static data
    timelines: dict[str, set[str]]  # entity path -> timelines it is logged on
    views: list[tuple[str, str, str]]  # blueprint views: (class, name, origin)

    def entities(self, prefix: str = "/") -> list[str]:
        return sorted(p for p in set(self.rows) | self.static if p.startswith(prefix))


def read_recording(path: str | Path) -> RecordingSummary:
    """Summarise a recording written by :func:`viz.rerun_log.log_dataset` / :func:`viz.rerun_run.log_run`
    (``rerun.chunk.RrdReader``)."""
    from rerun.chunk import RrdReader

    reader = RrdReader(str(path))
    recordings = reader.recordings()
    if not recordings:
        raise EddSimError(f"{path}: no recording in the file")
    rows: dict[str, int] = {}
    static: set[str] = set()
    timelines: dict[str, set[str]] = {}
    for chunk in reader.stream(store=recordings[0]).to_chunks():
        p = chunk.entity_path
        if chunk.is_static:
            static.add(p)
        else:
            rows[p] = rows.get(p, 0) + chunk.num_rows
            timelines.setdefault(p, set()).update(t for t in chunk.timeline_names if t != "log_time")
    views = []
    for bp in reader.blueprints():
        for chunk in reader.stream(store=bp).to_chunks():
            if chunk.entity_path.startswith("/view/") and chunk.entity_path.count("/") == 2:
                d = chunk.to_record_batch().to_pydict()
                for cls, name, origin in zip(d.get("ViewBlueprint:class_identifier", []),
                                             d.get("ViewBlueprint:display_name", [None] * chunk.num_rows),
                                             d.get("ViewBlueprint:space_origin", [None] * chunk.num_rows)):
                    views.append(((cls or [""])[0], (name or [""])[0], (origin or [""])[0]))
    return RecordingSummary(recordings[0].application_id, rows, static, timelines, views)

"""Sweep specs: a declarative grid of ``train`` runs (``edd-sim sweep SPEC.yaml``), read without Ray.

A spec is YAML::

    data: data/rendered                  # a dataset root, or: {generate: {domains: [...], per_domain: N,
                                         #   seed: S, size: WxH, robot: R}} rendered into OUT/data first,
                                         #   or with seeds: [S1, S2, ...] instead of seed: one dataset per
                                         #   seed (OUT/data-s<S>), every trial run on each
    fixed: {folds: 5, epochs: 60, size: 256x144, weights: imagenet}   # RunConfig fields every trial shares
    grid:                                # one trial per combination of the axes' values
      order: [default, complexity-up]    # an axis named after a RunConfig field: its values
      regime: [cl, ft]
      model:                             # an axis of any other name: each value sets several fields
        - {arch: dual, strategy: bbox}
        - {arch: single, strategy: nodec}
    resources: {cpu: 1, gpu: 0}          # per trial (Ray Tune); gpu may be a fraction
    max_failures: 1                      # Tune re-runs of a failed trial (a lost worker, a crash)

A bundle value may carry a ``label``: the trial's name for it instead of its values joined
(``{label: er-buffer300, regime: cl, buffer: 300}``). ``grid`` may also be a list of such mappings: the union of their products (the paper runs
``joint`` once per model, not once per order). The keys of ``fixed``, of field axes and of
bundle values are :class:`learners.protocol.RunConfig`'s dataclass fields, read from the
dataclass itself, so a field added there (``method``, ...) works in specs at once; values
are converted to the field's type (``size`` as WIDTHxHEIGHT, ``domains`` as a list or
A,B,C). ``threads`` defaults to the trial's CPUs. Each trial is named after its axis values
(``default_cl_dual-bbox``) and is the run folder ``OUT/runs/<name>``. Every error is a
:class:`SweepError` naming the file and the key.

**Data seeds** (``generate: {seeds: [11, 12, 13]}``, or ``edd-sim sweep --data-seeds 11,12,13``, which
replaces the spec's seed or seeds): every trial runs once per independently rendered dataset. Seed S's
data is ``OUT/data-s<S>``, its cache ``OUT/cache-s<S>`` (shared by that seed's trials, replacing a
``cache`` of ``fixed``: a cache holds one dataset's views), its trials ``<name>_s<S>``
(``edd-cl_s11``) with the axis ``data_seed``. ``OUT/results.md`` then pools the seeds
(:mod:`learners.claims_report`).
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import re
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path

import yaml
from edd_sim.errors import EddSimError

TOP_KEYS = ("name", "data", "fixed", "grid", "resources", "max_failures")
GENERATE_KEYS = ("domains", "per_domain", "seed", "seeds", "size", "robot")
NOT_IN_GRID = ("data",)  # comes from the spec's data section
NAME_OK = re.compile(r"[^A-Za-z0-9.+-]+")


class SweepError(EddSimError):
    """A bad sweep spec or a trial that cannot run; raised before any trial starts."""


@dataclass(frozen=True)
class Trial:
    name: str
    config: object  # a RunConfig
    axes: dict = field(default_factory=dict)  # the values that name it
    seed: int | None = None  # the data seed (sweeps over several rendered datasets)


@dataclass(frozen=True)
class Sweep:
    path: Path
    name: str
    data: str | None  # a dataset root; None: generated into OUT/data
    generate: dict | None  # generate() arguments
    trials: list[Trial]
    cpu: float = 1.0
    gpu: float = 0.0
    max_failures: int = 1
    seeds: tuple[int, ...] = ()  # data seeds: one generated dataset each (empty: one dataset)
    # where the domain ids of ``generate`` (and of the trials' data) are looked up: an edd_sim.scene.spec.SpecSearch
    # with the spec files ``generate.domains`` names; None: the current search (edd_sim.scene.spec.current_search)
    specs: object = None


def find_spec(text: str | Path) -> Path:
    """A spec file, or the name of a shipped one (``demo``, ``paper``: scenes/sweeps/NAME.yaml)."""
    from edd_sim.resources import scenes_dir

    path = Path(text)
    if path.is_file():
        return path
    shipped = scenes_dir() / "sweeps" / f"{text}.yaml"
    if shipped.is_file():
        return shipped
    names = sorted(p.stem for p in (scenes_dir() / "sweeps").glob("*.yaml"))
    raise SweepError(f"{text}: no such spec file (shipped specs: {', '.join(names) or 'none'})")


def load_sweep(path: str | Path, *, config_cls=None, data: str | None = None,
               data_seeds: list[int] | None = None) -> Sweep:
    """Read and expand a spec; ``data`` (a dataset root) replaces the spec's data section, ``data_seeds``
    the seed(s) of its ``generate`` (each trial once per seed)."""
    if config_cls is None:
        from .protocol import RunConfig as config_cls
    path = find_spec(path)
    try:
        raw = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise SweepError(f"{path}: not YAML ({str(exc).splitlines()[0]})") from None
    if not isinstance(raw, dict):
        raise SweepError(f"{path}: expected a mapping with {', '.join(TOP_KEYS)}")
    _unknown(path, "", raw, TOP_KEYS)
    for key in ("data", "grid"):
        if key not in raw and not (key == "data" and data):
            raise SweepError(f"{path}: '{key}' is missing")
    root, gen, specs = (data, None, None) if data else _data(path, raw["data"])
    resources = raw.get("resources") or {}
    if not isinstance(resources, dict):
        raise SweepError(f"{path}: resources: expected a mapping like {{cpu: 1, gpu: 0.5}}")
    _unknown(path, "resources.", resources, ("cpu", "gpu"))
    cpu = _number(path, "resources.cpu", resources.get("cpu", 1), lambda v: v > 0, "a positive number")
    gpu = _number(path, "resources.gpu", resources.get("gpu", 0), lambda v: v >= 0, "a number >= 0")
    failures = raw.get("max_failures", 1)
    if isinstance(failures, bool) or not isinstance(failures, int) or failures < 0:
        raise SweepError(f"{path}: max_failures must be an integer >= 0, got {failures!r}")
    fields = _fields(config_cls)
    fixed = _assignments(path, "fixed.", raw.get("fixed") or {}, fields)
    blocks = raw["grid"] if isinstance(raw["grid"], list) else [raw["grid"]]
    trials, seen = [], {}
    for b, block in enumerate(blocks):
        where = f"grid[{b}]." if isinstance(raw["grid"], list) else "grid."
        for axes, values in _combinations(path, where, block, fields):
            trial = _trial(config_cls, root or "", fixed, axes, values, cpu)
            if trial.name in seen:
                raise SweepError(f"{path}: {where}: two trials would share the run folder {trial.name!r} "
                                 f"({seen[trial.name]} and {trial.axes}); give the axes distinct values")
            seen[trial.name] = trial.axes
            trials.append(trial)
    seeds = _seeds(path, gen, data, data_seeds)
    if seeds:
        trials = [dataclasses.replace(t, name=f"{t.name}_s{s}", axes={**t.axes, "data_seed": str(s)}, seed=s)
                  for s in seeds for t in trials]
    return Sweep(path, str(raw.get("name") or path.stem), root, gen, trials, cpu, gpu, failures, seeds, specs)


def select(sweep: Sweep, pattern: str) -> Sweep:
    """The sweep with only the trials whose name matches the shell pattern (``demo_*``); SweepError when none does."""
    import fnmatch

    trials = [t for t in sweep.trials if fnmatch.fnmatchcase(t.name, pattern)]
    if not trials:
        names = ", ".join(t.name for t in sweep.trials[:4]) + (", ..." if len(sweep.trials) > 4 else "")
        raise SweepError(f"--only: {pattern!r} matches none of the {len(sweep.trials)} trials of {sweep.path} "
                         f"({names})")
    return dataclasses.replace(sweep, trials=trials)


def _seeds(path: Path, gen: dict | None, data: str | None, data_seeds) -> tuple[int, ...]:
    """The data seeds: ``--data-seeds``, else the spec's ``generate.seeds``; () for one dataset."""
    if data_seeds:
        if data or gen is None:
            raise SweepError(f"--data-seeds: {'--data' if data else path} gives a dataset path; data seeds need "
                             "a spec whose data section is generate: {...}")
        if "seed" in gen:
            gen.pop("seed")
        gen["seeds"] = list(data_seeds)
    if gen is None or "seeds" not in gen:
        return ()
    seeds = gen["seeds"]
    if "seed" in gen:
        raise SweepError(f"{path}: data.generate: give seed or seeds, not both")
    if (not isinstance(seeds, list) or not seeds or len(set(map(str, seeds))) != len(seeds)
            or not all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in seeds)):
        raise SweepError(f"{path}: data.generate.seeds: expected a list of distinct integers >= 0, got {seeds!r}")
    return tuple(seeds)


# ---------------------------------------------------------------- parts of a spec
def _unknown(path: Path, where: str, mapping: dict, allowed) -> None:
    for key in mapping:
        if key not in allowed:
            raise SweepError(f"{path}: unknown key {where}{key}; allowed: {', '.join(allowed)}")


def _number(path, where, value, ok, allowed) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or not ok(value):
        raise SweepError(f"{path}: {where} must be {allowed}, got {value!r}")
    return float(value)


def _data(path: Path, data) -> tuple[str | None, dict | None, object]:
    """(dataset root, generate arguments, the spec search its domains were resolved in) of the data section."""
    if isinstance(data, str) and data:
        return data, None, None
    if isinstance(data, dict) and set(data) == {"path"} and isinstance(data["path"], str):
        return data["path"], None, None
    if isinstance(data, dict) and set(data) == {"generate"} and isinstance(data["generate"], dict):
        gen, specs = dict(data["generate"]), None
        _unknown(path, "data.generate.", gen, GENERATE_KEYS)
        if isinstance(gen.get("domains"), str):
            gen["domains"] = [d.strip() for d in gen["domains"].split(",") if d.strip()]
        if isinstance(gen.get("domains"), list):  # spec files named relative to the sweep file
            from edd_sim.scene.spec import SpecError, current_search, is_spec_path

            tokens = [str(path.parent / d) if is_spec_path(str(d)) and not Path(str(d)).is_absolute() else str(d)
                      for d in gen["domains"]]
            try:
                specs, gen["domains"] = current_search().resolve(tokens, "data.generate.domains")
            except SpecError as exc:
                raise SweepError(f"{path}: {exc}") from None
        if "size" in gen:
            gen["size"] = _size(path, "data.generate.size", gen["size"])[::-1]  # (W, H) for generate
        return None, gen, specs
    raise SweepError(f"{path}: data: expected a dataset path, {{path: PATH}} or {{generate: {{domains, per_domain, "
                     "seed, size, robot}}}}")


def _fields(config_cls) -> dict:
    hints = typing.get_type_hints(config_cls)
    return {f.name: hints[f.name] for f in dataclasses.fields(config_cls) if f.name not in NOT_IN_GRID}


def _assignments(path: Path, where: str, mapping, fields: dict) -> dict:
    if not isinstance(mapping, dict):
        raise SweepError(f"{path}: {where.rstrip('.')}: expected a mapping of run settings")
    out = {}
    for key, value in mapping.items():
        if key not in fields:
            hint = " (set it in the spec's data section)" if key in NOT_IN_GRID else ""
            raise SweepError(f"{path}: unknown key {where}{key}{hint}; run settings are: {', '.join(fields)}")
        out[key] = _coerce(path, f"{where}{key}", value, fields[key], key)
    return out


def _combinations(path: Path, where: str, block, fields: dict):
    """(axes: name -> value label, values: field -> value) for every combination of a grid block."""
    if not isinstance(block, dict) or not block:
        raise SweepError(f"{path}: {where.rstrip('.')}: expected a mapping of axes to lists of values")
    axes = []
    for axis, options in block.items():
        if not isinstance(options, list) or not options:
            raise SweepError(f"{path}: {where}{axis}: expected a non-empty list of values")
        if axis in fields:
            axes.append([(axis, _label(v), {axis: _coerce(path, f"{where}{axis}", v, fields[axis], axis)})
                         for v in options])
        elif axis in NOT_IN_GRID:
            raise SweepError(f"{path}: {where}{axis}: set the data in the spec's data section")
        elif all(isinstance(v, dict) and v for v in options):
            axes.append([(axis, _label(v["label"]) if "label" in v else "-".join(_label(x) for x in v.values()),
                          _assignments(path, f"{where}{axis}[{i}].", {k: x for k, x in v.items() if k != "label"},
                                       fields)) for i, v in enumerate(options)])
        else:
            raise SweepError(f"{path}: unknown key {where}{axis}: not a run setting ({', '.join(fields)}), and "
                             "not a bundle axis (a list of mappings of run settings)")
    for combo in itertools.product(*axes):
        values = {}
        for _, _, assigned in combo:
            values.update(assigned)
        yield {axis: label for axis, label, _ in combo}, values


def _label(value) -> str:
    if isinstance(value, (list, tuple)):
        return "+".join(_label(v) for v in value)
    text = Path(value).stem if isinstance(value, str) and "/" in value else str(value)
    return NAME_OK.sub("-", text).strip("-") or "x"


def _trial(config_cls, data: str, fixed: dict, axes: dict, values: dict, cpu: float) -> Trial:
    settings = {**fixed, **values}
    if "strategy" not in settings and settings.get("arch") == "single":
        settings["strategy"] = "nodec"  # as `edd-sim train` defaults it
    settings.setdefault("threads", max(1, int(cpu)))  # a trial's torch threads: its CPUs
    name = "_".join(axes.values()) if axes else "run"
    # built in one go: fields derived from others in __post_init__ (``method`` from ``regime``) stay consistent
    return Trial(name, config_cls(data=data, **settings), dict(axes))


# ---------------------------------------------------------------- values
def _size(path, where, value) -> tuple[int, int]:
    """WIDTHxHEIGHT -> (H, W), RunConfig's order."""
    from edd_sim.scene.render import parse_size

    try:
        h, w = parse_size(str(value))
    except ValueError as exc:
        raise SweepError(f"{path}: {where}: {exc}") from None
    return h, w


def _coerce(path: Path, where: str, value, hint, name: str):
    """``value`` as the type ``hint`` of RunConfig field ``name``, or one SweepError."""
    if name == "size":
        return _size(path, where, value)
    args = typing.get_args(hint)
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        for option in (a for a in args if a is not type(None)):
            try:
                return _coerce(path, where, value, option, name)
            except SweepError:
                pass
        raise SweepError(f"{path}: {where}: expected {_describe(hint)}, got {value!r}")
    if typing.get_origin(hint) is tuple:
        if isinstance(value, str):
            value = [v.strip() for v in value.split(",") if v.strip()]
        if not isinstance(value, (list, tuple)):
            raise SweepError(f"{path}: {where}: expected a list, got {value!r}")
        inner = args[0] if args else str
        return tuple(_coerce(path, where, v, inner, "") for v in value)
    ok = {bool: lambda v: isinstance(v, bool),
          int: lambda v: isinstance(v, int) and not isinstance(v, bool),
          float: lambda v: isinstance(v, (int, float)) and not isinstance(v, bool),
          str: lambda v: isinstance(v, (str, int, float)) and not isinstance(v, bool)}.get(hint)
    if ok is None:
        return value  # a type the spec cannot say more about: RunConfig's checks judge it
    if not ok(value):
        raise SweepError(f"{path}: {where}: expected {_describe(hint)}, got {value!r}")
    return float(value) if hint is float else str(value) if hint is str else value


def _describe(hint) -> str:
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        return " or ".join(_describe(a) for a in typing.get_args(hint))
    return {type(None): "null", bool: "true/false", int: "an integer", float: "a number", str: "a string"}.get(
        hint, getattr(hint, "__name__", str(hint)))

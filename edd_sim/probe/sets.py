"""The sets the probe evaluates (:mod:`edd_sim.probe.run`): the ``--shifts`` argument, the
:class:`ProbeSet` record, the counterfactual pairs' records and side sets, rendering the
baseline and shifted sets and finding sets rendered elsewhere (``--data-dir``). No torch;
pandas is imported where it is used."""

from __future__ import annotations

import json
import re
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Sequence

import numpy as np

from edd_sim.constants import ACTIONS
from edd_sim.probe.metrics import BASELINE, PRED, TRUE
from edd_sim.errors import EddSimError

if TYPE_CHECKING:
    import pandas as pd


class ProbeError(EddSimError):
    """Bad probe input (unknown shift, bad severity, missing run files), raised before rendering."""


# ---------------------------------------------------------------- the --shifts argument
def parse_shift_list(spec: str | Sequence[str] | None) -> list[tuple[str, int]]:
    """``"dim:3,camera-low:1,3,nao"`` -> ``[("dim", 3), ("camera-low", 1), ("camera-low", 3), ("nao", 1)]``.

    A shift name may carry severities after ``:`` (comma-separated; a bare number continues the
    previous shift's list); without them the shift's declared ``severities`` are used. Severity 0
    (the baseline, always included) is dropped. A list of such strings is read item by item.
    """
    from edd_sim.probe.shifts import get_shift

    if spec is None:
        return []
    tokens = [t.strip() for part in ([spec] if isinstance(spec, str) else spec) for t in str(part).split(",")]
    out: list[tuple[str, int]] = []
    current = None
    for token in (t for t in tokens if t):
        if re.fullmatch(r"\d+", token):
            if current is None:
                raise ProbeError(f"--shifts: severity {token} before any shift name (use name:severity)")
            levels = [int(token)]
        else:
            name, _, rest = token.partition(":")
            try:
                current = get_shift(name.strip())
            except Exception as exc:  # ShiftError names the file and the known shifts
                raise ProbeError(str(exc)) from None
            levels = [int(v) for v in re.findall(r"\d+", rest)] if rest.strip() else list(current.severities)
            if rest.strip() and not re.fullmatch(r"\s*\d+\s*", rest):
                raise ProbeError(f"--shifts: bad severity {rest!r} for {name!r} (use name:3 or name:1,3)")
        for level in levels:
            try:
                level = current.check_severity(level)
            except Exception as exc:
                raise ProbeError(str(exc)) from None
            if level > 0 and (current.name, level) not in out:
                out.append((current.name, level))
    return out


def set_label(shift: str, severity: int) -> str:
    return BASELINE if shift == BASELINE else f"{shift}:{severity}"


# ---------------------------------------------------------------- a set
@dataclass
class ProbeSet:
    """One rendered dataset the probe evaluates."""

    name: str  # baseline | <shift>:<severity> | <kind>/<side> for pair sides
    shift: str  # baseline, a shift name, or "pairs"
    kind: str  # the shift's kind, "none" for the baseline, the pair kind for pair sides
    severity: int
    root: Path
    table: pd.DataFrame | None = None



# ---------------------------------------------------------------- counterfactual pairs
def read_pairs(pairs_dir: str | Path) -> list[dict]:
    """The records of ``pairs.json`` (kind, index, image_a/b, root_a/b, domain_a/b, true_change)."""
    path = Path(pairs_dir) / "pairs.json"
    if not path.is_file():
        raise ProbeError(f"{path}: missing (render pairs with edd_sim.probe.counterfactual.render_pairs)")
    return json.loads(path.read_text())["pairs"]


def pair_sets(pairs_dir: str | Path, records: list[dict] | None = None) -> list[ProbeSet]:
    """One :class:`ProbeSet` per pair side dataset (``<kind>/a``, ``<kind>/b``), tables loaded."""
    from edd_sim.data.dataset import load_dataset

    records = records if records is not None else read_pairs(pairs_dir)
    roots = sorted({r[f"root_{s}"] for r in records for s in ("a", "b")})
    out = []
    for root in roots:
        kind, side = root.split("/")
        ps = ProbeSet(root, "pairs", kind, 0, Path(pairs_dir) / root)
        ps.table = load_dataset(ps.root)
        out.append(ps)
    return out


def norm_model_predictions(sets: Sequence[ProbeSet]) -> pd.DataFrame:
    """Predictions of the norm model itself (each scene's ``expected`` scores from its sidecar), fold 0,
    in :func:`edd_sim.probe.run.predict_set`'s format: a reference "model" (its consistency is 1)."""
    import pandas as pd

    frames = []
    for ps in sets:
        expected = []
        for path in ps.table["scene_path"]:
            scene = json.loads(Path(path).read_text())
            expected.append([scene["expected"][a] for a in ACTIONS])
        frame = pd.DataFrame({"set": ps.name, "shift": ps.shift, "kind": ps.kind, "severity": ps.severity, "fold": 0,
                              "step": 0, "image_id": ps.table["image_id"].to_numpy(),
                              "domain": ps.table["domain"].to_numpy()})
        frames.append(pd.concat([frame, pd.DataFrame(np.asarray(expected, float), columns=PRED),
                                 pd.DataFrame(ps.table[list(ACTIONS)].to_numpy(float), columns=TRUE)], axis=1))
    return pd.concat(frames, ignore_index=True)


# ---------------------------------------------------------------- rendering / finding sets
def render_key(seed: int, width: int, *, height: int, robot: str, domains: Sequence[str]) -> str:
    """The folder name under ``OUT/render`` of the sets rendered with these settings."""
    joined = "+".join(domains)
    if len(joined) > 48:
        joined = f"{len(domains)}domains-{zlib.crc32(joined.encode()):08x}"
    return f"seed{seed}-{width}x{height}-{robot}-{joined}"


def _shift_kind(name: str) -> str:
    from edd_sim.probe.shifts import get_shift

    return get_shift(name).kind


def render_sets(domains: Sequence[str], shifts: Sequence[tuple[str, int]], *, per_shift: int, seed: int, folder: Path,
                width: int, height: int, workers: int, robot: str, progress: bool, log) -> list[ProbeSet]:
    """Render (or resume) the baseline and each (shift, severity) set under ``folder``."""
    from edd_sim.data.generate import generate
    from edd_sim.probe.shifts import render_shifted

    sets = [ProbeSet(BASELINE, BASELINE, "none", 0, folder / BASELINE)]
    log(f"  rendering the unshifted baseline: {per_shift} per domain of {', '.join(domains)} -> {sets[0].root}")
    generate(list(domains), per_shift, seed=seed, out=sets[0].root, width=width, height=height, workers=workers,
             robot=robot, progress=progress)
    for name, severity in shifts:
        root = folder / f"{name}-s{severity}"
        log(f"  rendering shift {name} at severity {severity} -> {root}")
        render_shifted(list(domains), name, severity=severity, n=per_shift, seed=seed, out=root, width=width,
                       height=height, workers=workers, robot=robot, progress=progress)
        sets.append(ProbeSet(set_label(name, severity), name, _shift_kind(name), severity, root))
    return sets


def find_sets(data_dir: str | Path, shifts: Sequence[tuple[str, int]] = ()) -> dict:
    """Rendered sets below ``data_dir``: ``{"shifted": [ProbeSet], "baseline": Path | None,
    "pairs": Path | None, "seed", "size", "robot", "domains"}`` (see :mod:`edd_sim.probe.run`)."""
    data_dir = Path(data_dir)
    if not data_dir.is_dir():
        raise ProbeError(f"--data-dir {data_dir}: no such folder")
    pairs_dirs = sorted(p.parent for p in data_dir.rglob("pairs.json"))
    shifted, seeds, sizes, robots, domains = [], set(), set(), set(), []
    wanted = set(shifts)
    for marker in sorted(data_dir.rglob("shift.json")):
        record = json.loads(marker.read_text())
        if wanted and (record["shift"], int(record["severity"])) not in wanted:
            continue
        if int(record["severity"]) == 0:
            continue
        manifest = json.loads((marker.parent / "manifest.json").read_text())
        seeds.add(int(manifest["seed"])), sizes.add(tuple(manifest["size"])), robots.add(manifest["robot"])
        domains += [d for d in record["domains"] if d not in domains]
        shifted.append(ProbeSet(set_label(record["shift"], int(record["severity"])), record["shift"], record["kind"],
                                int(record["severity"]), marker.parent.parent))
    if not shifted:
        what = f" for {', '.join(f'{n}:{s}' for n, s in shifts)}" if shifts else ""
        raise ProbeError(f"--data-dir {data_dir}: no shifted sets (<root>/Rendered/shift.json){what}")
    if len(seeds) > 1 or len(sizes) > 1 or len(robots) > 1:
        raise ProbeError(f"--data-dir {data_dir}: shifted sets of several seeds/sizes/robots {sorted(seeds)} "
                         f"{sorted(sizes)} {sorted(robots)}; probe one at a time")
    seed, size, robot = seeds.pop(), sizes.pop(), robots.pop()
    baseline = None
    for manifest in sorted(data_dir.rglob("manifest.json")):
        collection = manifest.parent
        if (collection / "shift.json").exists() or any(p in collection.parents for p in pairs_dirs):
            continue
        m = json.loads(manifest.read_text())
        if int(m.get("seed", -1)) == seed and tuple(m.get("size", ())) == size and set(domains) <= set(m.get("domains", {})):
            baseline = collection.parent
            break
    return {"shifted": shifted, "baseline": baseline, "pairs": pairs_dirs[0] if pairs_dirs else None, "seed": seed,
            "size": size, "robot": robot, "domains": domains}


def load_set_table(ps: ProbeSet, domains: Sequence[str] | None, per_domain: int | None) -> ProbeSet:
    """``ps`` with its dataset table read: the baseline only in ``domains``, only refs below ``per_domain``
    (where given)."""
    import pandas as pd

    from edd_sim.data.dataset import load_dataset

    table = load_dataset(ps.root)
    if domains is not None and ps.shift in (BASELINE,):
        table = table[table["domain"].isin(list(domains))]
    if per_domain is not None:
        table = table[table["ref"].astype(str).str.fullmatch(r"\d+") & (pd.to_numeric(table["ref"], errors="coerce")
                                                                       < per_domain)]
    ps.table = table.reset_index(drop=True)
    if ps.table.empty:
        raise ProbeError(f"{ps.root}: no images for the probe")
    return ps

"""The norm model: MannersDB scene features -> expected appropriateness (1-5) per action.

The home model is the per-scene-type ridge regression fitted to MannersDB's human
ratings, shipped as ``assets/norms/home-ridge-reencoded.json`` (see
``shared/norms/README.md``). Raw features (metres, degrees, counts; sentinels 50
and 1000 for absent agents, see :mod:`edd_sim.labels.features`) are re-encoded:

* each distance and ``Group radius``: ``|present`` = raw < 50, ``|m/7`` =
  clip(raw, 0, 7) / 7 when present, else 1.0;
* each direction: ``|present`` = raw < 1000, ``|sin`` / ``|cos`` of the angle when
  present, else 0;
* every other feature: MannersDB min-max normalisation, ``(raw - min) / (max - min)``
  with min/max from ``home-ridge-normalised.json``'s ``features``. By default the
  result is clipped to [0, 1], the range the model was fitted on, so counts beyond
  MannersDB's (more than 9 people, 2 sofa occupants, 1 animal, ...) do not
  extrapolate the linear model; crowd effects beyond that are for a domain's norm
  terms (``people per 10 m2``, ``seated people``). ``extrapolate=True`` turns the
  clipping off.

Prediction = intercept + sum(coef x encoded), clipped to [1, 5]. A rendered scene
carries all nine actions, so the ``circle`` models score the first eight actions
(the scene's own ``Robot work radius``) and the ``arrow`` model scores Starting a
conversation with ``Robot work radius`` = 0, as in every MannersDB arrow scene.
Scores are in :data:`edd_sim.constants.ACTIONS` order (the real datasets' columns).

A domain's :class:`edd_sim.scene.spec.Norms` then shifts the declared actions
(:func:`apply_modifiers`).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import pandas as pd

from edd_sim.constants import ACTIONS, MANNERSDB_FEATURES, SCORE_MAX, SCORE_MIN
from edd_sim.labels.features import ABSENT_DIRECTION, ABSENT_DISTANCE, scene_features, scene_terms
from edd_sim.resources import assets_dir
from edd_sim.scene.scene_config import SceneConfig
from edd_sim.scene.spec import DomainSpec, Norms
from edd_sim.errors import EddSimError

# Real CSV column -> the action's name in MannersDB and the fitted model files.
MANNERSDB_ACTIONS: dict[str, str] = dict(zip(ACTIONS, (
    "Vacuum cleaning",
    "Mopping the floor",
    "Carry warm food",
    "Carry cold food",
    "Carry drinks",
    "Carry small objects (plates, toys)",
    "Carry big objects (tables, chairs)",
    "Cleaning (Picking up stuff)",
    "Starting conversation",
)))
# Which fitted scene-type model scores each action of a rendered scene.
SCENE_TYPE: dict[str, str] = {a: ("arrow" if a == "Starting a conversation" else "circle") for a in ACTIONS}
# Raw columns the model reads (the scene-type flags are not model inputs).
MODEL_INPUTS: tuple[str, ...] = tuple(f for f in MANNERSDB_FEATURES if f not in ("Using circle", "Using arrow"))
INPUT_COLUMN: dict[str, int] = {f: i for i, f in enumerate(MODEL_INPUTS)}


def norms_dir() -> Path:
    return assets_dir() / "norms"


def is_distance(feature: str) -> bool:
    """Distances and ``Group radius`` (metres; 50 = absent)."""
    return feature.startswith("Distance") or feature == "Group radius"


def is_direction(feature: str) -> bool:
    """Directions (degrees; 1000 = absent)."""
    return feature.startswith("Direction")


def is_absent(feature: str, value: float) -> bool:
    """True when ``value`` is the absent-agent sentinel of a distance/direction feature."""
    return (is_distance(feature) and value >= ABSENT_DISTANCE) or (is_direction(feature) and value >= ABSENT_DIRECTION)


class NormModelError(EddSimError):
    """Bad model files or bad feature input; the message names what is wrong."""


@dataclass(frozen=True)
class NormModel:
    """The fitted ridge models with what is needed to encode raw features and simulate raters."""

    encoded_features: tuple[str, ...]
    intercepts: np.ndarray  # (9,) in ACTIONS order
    coefs: np.ndarray  # (9, n_encoded) in ACTIONS order, columns in encoded_features order
    ranges: dict[str, tuple[float, float]]  # raw feature -> (min, max) of MannersDB's normalisation
    rater_sd: np.ndarray  # (9,) within-scene SD of one rater's score, for the scene type that scores the action
    source: str = ""

    # ------------------------------------------------------------ loading
    @classmethod
    def load(cls, reencoded: str | Path | None = None, normalised: str | Path | None = None) -> "NormModel":
        """Read the re-encoded model and the normalised model's feature ranges and rater noise."""
        reencoded = Path(reencoded or norms_dir() / "home-ridge-reencoded.json")
        normalised = Path(normalised or norms_dir() / "home-ridge-normalised.json")
        model, norm = _read_json(reencoded), _read_json(normalised)
        try:
            names = tuple(model["encoded_features"])
            intercepts, coefs, sds = [], [], []
            for action in ACTIONS:
                name, scene_type = MANNERSDB_ACTIONS[action], SCENE_TYPE[action]
                fitted = model["actions_by_scene_type"][scene_type][name]
                missing = sorted(set(names) - set(fitted["coef"]))
                if missing:
                    raise NormModelError(f"{reencoded}: {scene_type}/{name} has no coefficients for {missing}")
                intercepts.append(float(fitted["intercept"]))
                coefs.append([float(fitted["coef"][f]) for f in names])
                sds.append(float(norm["rater_noise"][name]["by_scene_type"][scene_type]))
            ranges = {f["name"]: (float(f["min"]), float(f["max"])) for f in norm["features"]}
        except KeyError as exc:
            raise NormModelError(f"{reencoded} / {normalised}: missing entry {exc}") from None
        plain = sorted({n for n in names if "|" not in n} - set(ranges))
        if plain:
            raise NormModelError(f"{normalised}: no min/max for features {plain}")
        return cls(names, np.array(intercepts), np.array(coefs), ranges, np.array(sds), str(reencoded))

    # ------------------------------------------------------------ encoding
    def encode_inputs(self, x: np.ndarray, extrapolate: bool = False) -> np.ndarray:
        """Encode raw inputs (n, len(MODEL_INPUTS)), columns in MODEL_INPUTS order (:func:`raw_inputs`), into
        the (n, n_encoded) model matrix."""
        columns = []
        for name in self.encoded_features:
            base, _, part = name.partition("|")
            v = x[:, INPUT_COLUMN[base]]
            if part == "present":
                columns.append((v < (ABSENT_DISTANCE if is_distance(base) else ABSENT_DIRECTION)).astype(float))
            elif part == "m/7":
                columns.append(np.where(v < ABSENT_DISTANCE, np.clip(v, 0.0, 7.0) / 7.0, 1.0))
            elif part in ("sin", "cos"):
                trig = np.sin if part == "sin" else np.cos
                columns.append(np.where(v < ABSENT_DIRECTION, trig(np.deg2rad(v)), 0.0))
            elif part == "":
                lo, hi = self.ranges[base]
                v = (v - lo) / (hi - lo)
                columns.append(v if extrapolate else np.clip(v, 0.0, 1.0))
            else:
                raise NormModelError(f"{self.source}: unknown encoding {name!r}")
        return np.stack(columns, axis=1)

    def encode(self, raw: Mapping[str, float], extrapolate: bool = False) -> dict[str, float]:
        """Encoded features of one scene's raw features, keyed by encoded feature name."""
        row = self.encode_inputs(raw_inputs(raw), extrapolate)[0]
        return dict(zip(self.encoded_features, row.tolist()))

    # ------------------------------------------------------------ prediction
    def predict_raw(self, raw_features: Mapping[str, float] | pd.DataFrame, extrapolate: bool = False) -> np.ndarray:
        """Expected scores (n, 9) in ACTIONS order, on the 1-5 scale, from raw MannersDB features.

        The circle models score the first eight actions with the row's own work
        radius; the arrow model scores Starting a conversation with work radius 0.
        """
        x = raw_inputs(raw_features)
        circle = self.encode_inputs(x, extrapolate)
        x = x.copy()
        x[:, INPUT_COLUMN["Robot work radius"]] = 0.0
        arrow = self.encode_inputs(x, extrapolate)
        is_arrow = np.array([SCENE_TYPE[a] == "arrow" for a in ACTIONS])
        pred = np.where(is_arrow, arrow @ self.coefs.T, circle @ self.coefs.T) + self.intercepts
        return np.clip(pred, SCORE_MIN, SCORE_MAX)

    def expected_scores(self, config: SceneConfig, spec: DomainSpec | Norms | None = None) -> np.ndarray:
        """Expected scores (9,) of a scene: the home model plus the domain's norm modifiers."""
        raw = scene_features(config)
        scores = self.predict_raw(raw)[0]
        norms = spec.norms if isinstance(spec, DomainSpec) else spec
        return apply_modifiers(scores, raw, terms_values=scene_terms(config), norms=norms) if norms else scores

    def label_table(self, table: pd.DataFrame, norms: Norms | None = None, normalised: bool = False) -> pd.DataFrame:
        """Expected scores for a table of MannersDB features (one row per configuration).

        ``table`` has the public feature-file columns (MANNERSDB_FEATURES names;
        ``Using circle``/``Using arrow`` are optional and ignored), in raw units, or
        in MannersDB's min-max-normalised form with ``normalised=True``. Extra
        columns named like :data:`edd_sim.scene.spec.SCENE_TERMS` feed ``norms`` terms.
        Returns a frame with the nine ACTIONS columns, index kept.
        """
        raw = self.denormalise(table) if normalised else raw_table(table)
        scores = self.predict_raw(raw)
        if norms:
            extra = table.to_dict("records")
            raw_rows = raw.to_dict("records")
            scores = np.stack([apply_modifiers(s, r, terms_values=e, norms=norms) for s, r,
                               e in zip(scores, raw_rows, extra)])
        return pd.DataFrame(scores, columns=list(ACTIONS), index=table.index)

    def denormalise(self, table: pd.DataFrame) -> pd.DataFrame:
        """Raw units from MannersDB's min-max-normalised features.

        For distances and directions the max is the sentinel: any normalised value
        above 0.5 (real ones stay below 0.37) maps back to exactly 50 / 1000.
        """
        raw = raw_table(table).copy()
        for name in MODEL_INPUTS:
            lo, hi = self.ranges[name]
            x = raw[name].to_numpy(dtype=float)
            values = lo + x * (hi - lo)
            if is_distance(name) or is_direction(name):
                values = np.where(x > 0.5, hi, values)
            raw[name] = values
        return raw


def raw_inputs(raw: Mapping[str, float] | pd.DataFrame) -> np.ndarray:
    """The model's raw inputs as a float matrix (n, len(MODEL_INPUTS)), columns in MODEL_INPUTS order, from
    one scene's dict (one row, without pandas: a rendered scene is labelled this way) or a table
    (:func:`raw_table`, which checks it); names missing, non-numeric and missing values as it does."""
    if not isinstance(raw, Mapping):
        return raw_table(raw).to_numpy(float)
    missing = [f for f in MODEL_INPUTS if f not in raw]
    if missing:
        raise NormModelError(f"missing MannersDB feature columns: {', '.join(repr(m) for m in missing)}")
    try:
        x = np.array([[float(raw[f]) for f in MODEL_INPUTS]])
    except (TypeError, ValueError) as exc:
        raise NormModelError(f"MannersDB feature columns must be numeric: {exc}") from None
    bad = [f for f, v in zip(MODEL_INPUTS, x[0]) if math.isnan(v)]
    if bad:
        raise NormModelError(f"MannersDB feature columns with missing values: {', '.join(repr(b) for b in bad)}")
    return x


def raw_table(raw: Mapping[str, float] | pd.DataFrame) -> pd.DataFrame:
    """A float frame of the model's raw inputs from one scene's dict or a table; names missing columns."""
    table = pd.DataFrame([dict(raw)]) if isinstance(raw, Mapping) else raw
    if not isinstance(table, pd.DataFrame):
        raise NormModelError(f"expected a dict or a pandas DataFrame of MannersDB features, got {type(raw).__name__}")
    missing = [f for f in MODEL_INPUTS if f not in table.columns]
    if missing:
        raise NormModelError(f"missing MannersDB feature columns: {', '.join(repr(m) for m in missing)}")
    try:
        out = table[list(MODEL_INPUTS)].astype(float)
    except (TypeError, ValueError) as exc:
        raise NormModelError(f"MannersDB feature columns must be numeric: {exc}") from None
    bad = [f for f in MODEL_INPUTS if out[f].isna().any()]
    if bad:
        raise NormModelError(f"MannersDB feature columns with missing values: {', '.join(repr(b) for b in bad)}")
    return out


def apply_modifiers(scores: np.ndarray, raw: Mapping[str, float], *, terms_values: Mapping[str, float],
                    norms: Norms | None) -> np.ndarray:
    """One scene's scores (9,) shifted by a domain's norms (:func:`modifier_shift`), the declared actions
    clipped to [1, 5]; undeclared actions are left as they are."""
    out = np.array(scores, dtype=float, copy=True)
    if not norms:
        return out
    out += modifier_shift(raw, terms_values, norms)
    declared = declared_actions(norms)
    out[declared] = np.clip(out[declared], SCORE_MIN, SCORE_MAX)
    return out


def declared_actions(norms: Norms) -> list[int]:
    """Indices (ACTIONS order) of the actions a domain's norms shift: those with an offset or a term."""
    index = {a: i for i, a in enumerate(ACTIONS)}
    return sorted({index[a] for a in norms.offsets} | {index[t.action] for t in norms.terms})


def modifier_shift(raw: Mapping[str, float], terms_values: Mapping[str, float], norms: Norms) -> np.ndarray:
    """The unclipped shift (9,) a domain's norms add to one scene's scores.

    Each declared action gets its offset plus, for each of its terms, ``coef x value``
    where value is the raw MannersDB feature (metres, degrees, counts, 0/1) or the
    scene term (:func:`edd_sim.labels.features.scene_terms`). An absent agent's sentinel
    distance/direction contributes nothing.
    """
    out = np.zeros(len(ACTIONS))
    index = {a: i for i, a in enumerate(ACTIONS)}
    for action, offset in norms.offsets.items():
        out[index[action]] += offset
    for term in norms.terms:
        if term.feature in raw:
            value = float(raw[term.feature])
            if is_absent(term.feature, value):
                continue
        elif term.feature in terms_values:
            value = float(terms_values[term.feature])
        else:
            raise NormModelError(f"norm term {term.action!r} reads {term.feature!r}, which is neither a "
                                 "MannersDB feature nor a scene term of this scene")
        if math.isnan(value):
            raise NormModelError(f"norm term {term.action!r}: feature {term.feature!r} is missing (NaN)")
        out[index[term.action]] += term.coef * value
    return out


def _read_json(path: Path) -> dict[str, Any]:
    try:
        return json.loads(path.read_text())
    except OSError as exc:
        raise NormModelError(f"{path}: cannot read the norm model: {exc.strerror}") from None
    except json.JSONDecodeError as exc:
        raise NormModelError(f"{path}: not valid JSON: {exc}") from None


@lru_cache(maxsize=None)
def default_model() -> NormModel:
    """The shipped home model (loaded once)."""
    return NormModel.load()


# Module-level shortcuts to the shipped model.
def encode(raw: Mapping[str, float], extrapolate: bool = False) -> dict[str, float]:
    return default_model().encode(raw, extrapolate)


def predict_raw(raw_features: Mapping[str, float] | pd.DataFrame, extrapolate: bool = False) -> np.ndarray:
    return default_model().predict_raw(raw_features, extrapolate)


def expected_scores(config: SceneConfig, spec: DomainSpec | Norms | None = None) -> np.ndarray:
    return default_model().expected_scores(config, spec)


def label_table(table: pd.DataFrame, norms: Norms | None = None, normalised: bool = False) -> pd.DataFrame:
    return default_model().label_table(table, norms, normalised)


__all__ = [
    "MANNERSDB_ACTIONS",
    "MODEL_INPUTS",
    "NormModel",
    "NormModelError",
    "SCENE_TYPE",
    "apply_modifiers",
    "declared_actions",
    "default_model",
    "encode",
    "expected_scores",
    "label_table",
    "modifier_shift",
    "predict_raw",
    "raw_inputs",
    "raw_table",
]


def norm_scores(config: SceneConfig, spec: DomainSpec | Norms) -> np.ndarray:
    """The expected 1-5 label of the nine actions (:data:`ACTIONS` order): the rater model's exact expectation
    given the norm model's scores with ``spec``'s modifiers (a sidecar's ``expected``)."""
    from edd_sim.labels.raters import expected_label

    return np.asarray(expected_label(expected_scores(config, spec)), np.float64)

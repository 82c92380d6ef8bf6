"""Simulated raters: an ordinal response model fitted to how MannersDB's people answer.

A rater ``r`` answering action ``a`` of a scene forms a latent judgement

    L = mu[a] + b_r + e_ra,    b_r ~ N(0, leniency_sd^2),   e_ra ~ N(0, noise_sd[a]^2)

where ``mu`` is the norm model's score of the scene (:func:`edd_sim.labels.norm_model.expected_scores`,
the domain's modifiers included), ``b_r`` the rater's leniency (shared by that rater's nine
answers) and ``e_ra`` per-answer noise. The answer is the number of the action's cut points
``tau[a, 0] < ... < tau[a, 3]`` that ``L`` exceeds, plus one: an integer 1-5. Each call draws
fresh raters (an image's raters are a new sample from a large pool, as in the real datasets'
~3 ratings per image); the label is the mean over raters (:func:`label`).

Because raters are independent, one rater's answer to action ``a`` has, given the scene,

    P(answer <= k) = Phi((tau[a, k-1] - mu[a]) / sigma[a]),   sigma^2 = leniency_sd^2 + noise_sd[a]^2

and the label's exact expectation (the mean of any number of raters has the same one) is

    E[label | scene] = 1 + sum_k Phi((mu[a] - tau[a, k]) / sigma[a])

(:meth:`RaterModel.expected`): the noise-free ceiling ``generate`` writes as a scene's
``expected`` scores. It is computed in closed form, never sampled.

The cut points and ``sigma`` are fitted (``python -m edd_sim.labels.raters_fit``, figures in
``assets/norms/raters.json``) so that simulated raters on sampled Home scenes give
MannersDB's answer shares per action and its within-scene SD; ``docs/raters.md`` says why
this model and what it reproduces. ``leniency_sd`` is not identified by those statistics
(it only decides how much of the noise is shared by an image's nine answers); it is kept at
the previous model's 0.5.

Randomness comes only from the Generator passed in.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np
from scipy.special import ndtr

from edd_sim.constants import ACTIONS, SCORE_MAX, SCORE_MIN
from edd_sim.errors import EddSimError

# Datasets whose manifest names no rater model were made with the rounded Gaussian raters
# (``round(clip(expected + bias + noise, 1, 5))``) of edd-sim 0.1.0, before manifests named their rater model.
LEGACY_VERSION = "gaussian-round-1"
N_LEVELS = SCORE_MAX - SCORE_MIN + 1


class RaterModelError(EddSimError):
    """A bad rater model file; the message names the file and the field."""


def raters_file() -> Path:
    from edd_sim.resources import assets_dir

    return assets_dir() / "norms" / "raters.json"


@dataclass(frozen=True, eq=False)
class RaterModel:
    """Per-action cut points (9, 4) on the latent score scale, leniency SD and per-answer noise SD (9,)."""

    version: str
    thresholds: np.ndarray
    leniency_sd: float
    noise_sd: np.ndarray
    source: str = ""

    def __post_init__(self) -> None:
        tau, noise = np.asarray(self.thresholds, float), np.asarray(self.noise_sd, float)
        where = self.source or "rater model"
        if tau.shape != (len(ACTIONS), N_LEVELS - 1) or not np.all(np.isfinite(tau)):
            raise RaterModelError(f"{where}: thresholds must be {len(ACTIONS)} rows of {N_LEVELS - 1} numbers")
        if np.any(np.diff(tau, axis=1) <= 0):
            raise RaterModelError(f"{where}: each action's thresholds must increase")
        if noise.shape != (len(ACTIONS),) or np.any(noise < 0) or not np.isfinite(self.leniency_sd) \
                or self.leniency_sd < 0:
            raise RaterModelError(f"{where}: noise_sd must be {len(ACTIONS)} numbers >= 0 and leniency_sd >= 0")
        object.__setattr__(self, "thresholds", tau)
        object.__setattr__(self, "noise_sd", noise)

    # ------------------------------------------------------------ loading
    @classmethod
    def load(cls, path: str | Path | None = None) -> "RaterModel":
        path = Path(path or raters_file())
        try:
            data = json.loads(path.read_text())
        except OSError as exc:
            raise RaterModelError(f"{path}: cannot read the rater model: {exc.strerror}") from None
        except json.JSONDecodeError as exc:
            raise RaterModelError(f"{path}: not valid JSON: {exc}") from None
        try:
            tau = [data["actions"][a]["thresholds"] for a in ACTIONS]
            noise = [data["actions"][a]["noise_sd"] for a in ACTIONS]
            return cls(str(data["version"]), np.array(tau, float), float(data["leniency_sd"]), np.array(noise, float),
                       str(path))
        except (KeyError, TypeError, ValueError) as exc:
            if isinstance(exc, RaterModelError):
                raise
            raise RaterModelError(f"{path}: missing or bad entry {exc}") from None

    @property
    def sigma(self) -> np.ndarray:
        """(9,) SD of one rater's latent judgement around the scene's score (leniency and noise)."""
        return np.sqrt(self.leniency_sd**2 + self.noise_sd**2)

    # ------------------------------------------------------------ exact figures
    def cumulative(self, scores: np.ndarray) -> np.ndarray:
        """P(answer <= k), k = 1..4, shape (..., 9, 4), of one rater given scores (..., 9)."""
        mu = _scores(scores)
        return ndtr((self.thresholds - mu[..., None]) / self.sigma[:, None])

    def answer_probs(self, scores: np.ndarray) -> np.ndarray:
        """P(answer = k), k = 1..5, shape (..., 9, 5), of one rater given the norm scores (..., 9)."""
        cum = self.cumulative(scores)
        zeros, ones = np.zeros(cum.shape[:-1] + (1,)), np.ones(cum.shape[:-1] + (1,))
        return np.diff(np.concatenate([zeros, cum, ones], axis=-1), axis=-1)

    def expected(self, scores: np.ndarray) -> np.ndarray:
        """The exact expected label (..., 9) given the norm scores: ``1 + sum_k P(answer > k)``."""
        return SCORE_MIN + (1.0 - self.cumulative(scores)).sum(axis=-1)

    # ------------------------------------------------------------ sampling
    def rate(self, scores: np.ndarray, rng: np.random.Generator, n_raters: int = 3) -> np.ndarray:
        """Integer ratings (n_raters, 9) in 1..5 of one scene's norm scores (9,), drawn with ``rng``."""
        mu = _scores(scores)
        if mu.shape != (len(ACTIONS),):
            raise RaterModelError(f"scores must have shape ({len(ACTIONS)},), got {mu.shape}")
        if not isinstance(n_raters, (int, np.integer)) or n_raters < 1:
            raise RaterModelError(f"n_raters must be an integer of at least 1, got {n_raters!r}")
        leniency = rng.normal(0.0, self.leniency_sd, size=(n_raters, 1))
        noise = rng.normal(0.0, 1.0, size=(n_raters, len(ACTIONS))) * self.noise_sd
        latent = mu + leniency + noise
        return SCORE_MIN + (latent[..., None] > self.thresholds).sum(axis=-1)


def _scores(scores) -> np.ndarray:
    mu = np.asarray(scores, dtype=float)
    if mu.shape[-1:] != (len(ACTIONS),):
        raise RaterModelError(f"scores must end in {len(ACTIONS)} actions, got shape {mu.shape}")
    return mu


@lru_cache(maxsize=None)
def default_model() -> RaterModel:
    """The shipped, fitted rater model (loaded once)."""
    return RaterModel.load()


def version() -> str:
    """The shipped rater model's version, as a dataset manifest records it."""
    return default_model().version


def expected_label(scores: np.ndarray, model: RaterModel | None = None) -> np.ndarray:
    """The exact expectation (..., 9) of the label of a scene with norm scores (..., 9)."""
    return (model or default_model()).expected(scores)


def answer_probs(scores: np.ndarray, model: RaterModel | None = None) -> np.ndarray:
    return (model or default_model()).answer_probs(scores)


def rate(scores: np.ndarray, rng: np.random.Generator, *, n_raters: int = 3,
         model: RaterModel | None = None) -> np.ndarray:
    """Integer ratings (n_raters, 9) in 1..5 from a scene's norm scores (9,), drawn with ``rng``."""
    return (model or default_model()).rate(scores, rng, n_raters)


def label(ratings: np.ndarray) -> np.ndarray:
    """The image's label: the mean over raters (rows) of the integer ratings."""
    return np.asarray(ratings, dtype=float).mean(axis=0)


__all__ = ["LEGACY_VERSION", "RaterModel", "RaterModelError", "answer_probs", "default_model", "expected_label",
           "label", "rate", "raters_file", "version"]

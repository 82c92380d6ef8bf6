"""Simulated raters: integer 1-5 answers around the norm model's expected scores.

A rater ``r`` answering action ``a`` gives ``round(clip(expected[a] + b_r + e_ra, 1, 5))``
where ``b_r ~ N(0, BIAS_SD)`` is the rater's leniency, shared by all nine actions
of that rater, and ``e_ra ~ N(0, noise_sd[a])`` is per-answer noise. Each call
draws fresh raters (an image's raters are a new sample from a large pool, as in
the real datasets' ~3 ratings per image). The label is the mean over raters
(:func:`label`).

How the spread is sized (``shared/norms/README.md``, ``rater_noise`` in
``home-ridge-normalised.json``): in MannersDB one rater's integer score deviates
from the scene mean with SD ``s_a`` = 1.08-1.27 depending on the action (taken for
the scene type whose model scores the action: circle for the first eight,
arrow for Starting a conversation). That variance is split as

    s_a^2 = BIAS_SD^2 + noise_sd[a]^2 + 1/12

where 1/12 is the variance that rounding to integers adds (Sheppard's correction:
the measured ``s_a`` comes from integer answers, our latent score is continuous).
The README gives the total, not the split; ``BIAS_SD`` = 0.5 is a judgement call:
a bias variance of 0.25 is 15-21 % of the within-scene variance (1.18-1.62), so
most disagreement stays action-specific, while a rater's leniency is still as large
as the whole between-scene spread of the food and drink actions (SD of scene means
0.39-0.45), which is why those actions' scene means are unreliable (0.37-0.49).
It leaves noise_sd = 0.92-1.13. With three raters the label's noise SD is
``s_a / sqrt(3)`` = 0.63-0.73 whatever the split; the split only decides how much
of it is a shift shared by the image's nine scores (0.5 / sqrt(3) = 0.29), which
per-image PCC ignores and CCC/RMSE do not. Clipping at 1 and 5 shrinks the realised
spread near the scale's ends, as it does for real raters.

Randomness comes only from the Generator passed in.
"""

from __future__ import annotations

import numpy as np

from .constants import SCORE_MAX, SCORE_MIN
from .norm_model import NormModel, default_model

BIAS_SD = 0.5
ROUNDING_VAR = 1.0 / 12.0


def noise_sd(bias_sd: float = BIAS_SD, model: NormModel | None = None) -> np.ndarray:
    """Per-answer noise SD (9,) in ACTIONS order, so that bias + noise + rounding match MannersDB."""
    within = (model or default_model()).rater_sd
    var = within**2 - bias_sd**2 - ROUNDING_VAR
    if np.any(var <= 0):
        raise ValueError(f"bias_sd={bias_sd:g} leaves no per-answer noise: within-scene SDs are {within.round(3)}")
    return np.sqrt(var)


def rate(expected: np.ndarray, rng: np.random.Generator, n_raters: int = 3, bias_sd: float = BIAS_SD,
         model: NormModel | None = None) -> np.ndarray:
    """Integer ratings (n_raters, 9) in 1..5 from expected scores (9,), drawn with ``rng``."""
    expected = np.asarray(expected, dtype=float)
    if expected.shape != (9,):
        raise ValueError(f"expected scores must have shape (9,), got {expected.shape}")
    if n_raters < 1:
        raise ValueError(f"n_raters must be at least 1, got {n_raters}")
    bias = rng.normal(0.0, bias_sd, size=(n_raters, 1))
    noise = rng.normal(0.0, 1.0, size=(n_raters, 9)) * noise_sd(bias_sd, model)
    return np.clip(np.rint(expected + bias + noise), SCORE_MIN, SCORE_MAX).astype(int)


def label(ratings: np.ndarray) -> np.ndarray:
    """The image's label: the mean over raters (rows) of the integer ratings."""
    return np.asarray(ratings, dtype=float).mean(axis=0)


__all__ = ["BIAS_SD", "label", "noise_sd", "rate"]

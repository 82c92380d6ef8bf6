"""Fit the simulated raters' response model to MannersDB's answer statistics.

    PYTHONPATH=. python -m edd_sim.labels.raters_fit [--answers ../shared/norms/mannersdb-answers.json]
        [--scenes 2000] [--seed 28] [--out assets/norms/raters.json]

What is fitted (the model is :mod:`edd_sim.labels.raters`): on ``--scenes`` Home scenes sampled from
``scenes/home.yaml`` as ``generate`` samples them (dataset seed ``--seed``; no rendering, the
norm scores come from the SceneConfig), for a latent SD ``sigma`` shared by all actions:

1. each action's four cut points solve ``mean over scenes of Phi((tau_k - mu) / sigma) = C_k``
   exactly, with ``C_k`` MannersDB's cumulative answer share at k (circle table for the first
   eight actions, arrow table for Starting a conversation, as the norm model scores them):
   the answer shares are met by construction;
2. ``sigma`` is the one that brings the two disagreement figures closest to people's, in units
   of their tolerance (0.05): the mean within-scene SD at 3 raters (computed exactly from the
   answer probabilities) and the median SD at 15 raters per scene (simulated, with fixed random
   numbers so the objective is deterministic); a coarse grid, then a fine one around its best.

``sigma`` is split into the rater's leniency (``--leniency``, default 0.5: not identified by
these statistics) and per-answer noise. The file also keeps the MannersDB figures the fit
used, for ``edd-sim info`` and the tests; the model's version carries a digest of the fitted
figures, so a refit that changes them is a new rater model for the dataset manifests.
"""

from __future__ import annotations

import argparse
import hashlib
import json
from pathlib import Path

import numpy as np
from scipy.optimize import brentq
from scipy.special import ndtr

from edd_sim.constants import ACTIONS
from edd_sim.io import write_json
from edd_sim.labels.raters import N_LEVELS, RaterModel, raters_file
from edd_sim.errors import EddSimError

MODEL_NAME = "ordinal-probit-1"
COMBINED = "Cleaning (Picking up stuff) / Starting conversation"  # MannersDB's 8th action, by scene type
TOLERANCE = 0.05  # the figures' tolerance in the issue; the objective's unit
DEFAULT_ANSWERS = Path(__file__).resolve().parents[3] / "shared" / "norms" / "mannersdb-answers.json"


class FitError(EddSimError):
    """Unusable input to the fit; the message names the file and the entry."""


def read_figures(path: Path) -> dict:
    """MannersDB's figures the fit matches, per edd-sim action, from ``mannersdb-answers.json``."""
    from edd_sim.labels.norm_model import MANNERSDB_ACTIONS, SCENE_TYPE

    try:
        data = json.loads(Path(path).read_text())
    except OSError as exc:
        raise FitError(f"{path}: cannot read MannersDB's answer statistics: {exc.strerror} (--answers)") from None
    try:
        shares, sds = {}, {}
        for action in ACTIONS:
            name, kind = MANNERSDB_ACTIONS[action], SCENE_TYPE[action]
            table, sd = data["answers_1_to_5"][kind], data["per_scene_sd"][kind]
            key = name if name in table else COMBINED
            row = np.array(table[key], float)
            shares[action] = (row / row.sum()).round(6).tolist()
            sds[action] = float(sd[key])
        every = data["per_scene_sd"]["all"]
        return {"source": str(data.get("source", path)), "shares": shares, "sd_median_by_action": sds,
                "pooled_all": data["answers_1_to_5"]["all"]["pooled"],
                "sd_mean_3_raters": float(every["pooled_mean_3_raters"]),
                "sd_median_3_raters": float(every["pooled_median_3_raters"]),
                "sd_mean_all_raters": float(every["pooled_mean"]),
                "sd_median_all_raters": float(every["pooled_median"])}
    except (KeyError, TypeError) as exc:
        raise FitError(f"{path}: missing entry {exc}") from None


def cut_points(scores: np.ndarray, cumulative: np.ndarray, sigma: float) -> np.ndarray:
    """(9, 4) cut points giving exactly the cumulative shares (9, 4) on scenes with scores (n, 9)."""
    tau = np.empty(cumulative.shape)
    for a in range(scores.shape[1]):
        mu, lo, hi = scores[:, a], scores[:, a].min() - 12 * sigma, scores[:, a].max() + 12 * sigma
        for k in range(cumulative.shape[1]):
            tau[a, k] = brentq(lambda t: ndtr((t - mu) / sigma).mean() - cumulative[a, k], lo, hi, xtol=1e-12)
    return tau


def disagreement(scores: np.ndarray, tau: np.ndarray, *, sigma: float, uniforms: np.ndarray) -> tuple[float, float]:
    """(exact mean SD at 3 raters, median SD at ``uniforms.shape[1]`` raters simulated from ``uniforms``)."""
    from edd_sim.labels.rater_stats import mean_sd_3_exact

    cum = ndtr((tau[None] - scores[..., None]) / sigma)  # (n, 9, 4)
    edge = np.zeros(cum.shape[:-1] + (1,))
    probs = np.diff(np.concatenate([edge, cum, edge + 1], axis=-1), axis=-1)
    answers = (uniforms[..., None] > cum[:, None]).sum(axis=-1)
    return float(mean_sd_3_exact(probs).mean()), float(np.median(answers.std(axis=1, ddof=1)))


def fit(scores: np.ndarray, figures: dict, seed: int) -> dict:
    """Cut points and sigma (see the module's docstring), with the figures reached on the fitting scenes."""
    cumulative = np.cumsum([figures["shares"][a] for a in ACTIONS], axis=1)[:, : N_LEVELS - 1]
    uniforms = np.random.default_rng([seed, 15]).random((len(scores), 15, len(ACTIONS)))
    goal = np.array([figures["sd_mean_3_raters"], figures["sd_median_all_raters"]])

    def loss(sigma: float) -> tuple[float, np.ndarray, tuple[float, float]]:
        tau = cut_points(scores, cumulative, sigma)
        got = disagreement(scores, tau, sigma=sigma, uniforms=uniforms)
        return float((((np.array(got) - goal) / TOLERANCE) ** 2).sum()), tau, got

    coarse = np.round(np.arange(0.5, 2.0001, 0.05), 4)
    best = coarse[int(np.argmin([loss(s)[0] for s in coarse]))]
    fine = np.round(np.arange(best - 0.05, best + 0.05001, 0.0025), 5)
    trials = [(loss(s), s) for s in fine]
    (value, tau, got), sigma = min(trials, key=lambda t: t[0][0])
    return {"sigma": float(sigma), "thresholds": tau, "loss": value, "sd_mean_3": got[0], "sd_median_15": got[1]}


def model_file(result: dict, figures: dict, *, leniency: float, n_scenes: int, seed: int) -> dict:
    sigma = result["sigma"]
    if leniency >= sigma:
        raise FitError(f"--leniency {leniency:g} is not below the fitted latent SD {sigma:g}: no per-answer noise left")
    noise = round(float(np.sqrt(sigma**2 - leniency**2)), 6)
    actions = {a: {"thresholds": np.round(result["thresholds"][i], 6).tolist(), "noise_sd": noise}
               for i, a in enumerate(ACTIONS)}
    digest = hashlib.sha256(json.dumps([actions, leniency], sort_keys=True).encode()).hexdigest()[:8]
    return {
        "_comment": ("Simulated raters' response model (edd_sim/labels/raters.py, docs/raters.md). Fitted by: "
                     f"PYTHONPATH=. python -m edd_sim.labels.raters_fit --scenes {n_scenes} --seed {seed} "
                     f"--leniency {leniency:g}. Only derived statistics of MannersDB are here."),
        "version": f"{MODEL_NAME}+{digest}",
        "model": "latent = norm score + leniency N(0, leniency_sd^2) + noise N(0, noise_sd^2); answer = 1 + number "
                 "of the action's thresholds below the latent",
        "leniency_sd": leniency,
        "actions": actions,
        "fit": {"domain": "Home", "scenes": n_scenes, "dataset_seed": seed, "latent_sd": sigma,
                "objective": "squared distance of (mean SD at 3 raters, median SD at 15 raters) to people's, in "
                             f"units of {TOLERANCE}; answer shares met exactly by the thresholds",
                "loss": round(result["loss"], 6), "sd_mean_3_raters": round(result["sd_mean_3"], 4),
                "sd_median_15_raters": round(result["sd_median_15"], 4)},
        "mannersdb": figures,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m edd_sim.labels.raters_fit", description=__doc__.split("\n\n")[0])
    parser.add_argument("--answers", type=Path, default=DEFAULT_ANSWERS, help="MannersDB's answer statistics")
    parser.add_argument("--scenes", type=int, default=2000, help="Home scenes sampled for the fit")
    parser.add_argument("--seed", type=int, default=28, help="dataset seed of the fitting scenes")
    parser.add_argument("--leniency", type=float, default=0.5, help="SD of a rater's leniency (not fitted)")
    parser.add_argument("--out", type=Path, default=None, help="where to write (default: the shipped raters.json)")
    args = parser.parse_args(argv)
    from edd_sim.labels.rater_stats import home_scores

    figures = read_figures(args.answers)
    scores = home_scores(args.scenes, args.seed)
    data = model_file(fit(scores, figures, args.seed), figures, leniency=args.leniency, n_scenes=args.scenes,
                      seed=args.seed)
    out = args.out or raters_file()
    write_json(out, data)
    model = RaterModel.load(out)  # what was written loads
    print(f"wrote {out}: {model.version}, latent SD {data['fit']['latent_sd']:.4f}, mean SD at 3 raters "
          f"{data['fit']['sd_mean_3_raters']:.3f} (people {figures['sd_mean_3_raters']:.3f}), median SD at 15 "
          f"{data['fit']['sd_median_15_raters']:.3f} (people {figures['sd_median_all_raters']:.3f})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

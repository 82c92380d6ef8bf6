"""How raters answer: answer shares, within-scene disagreement and MannersDB's figures to compare with.

Used by the fit (:mod:`edd_sim.labels.raters_fit`), by ``edd-sim info`` and by the tests. Definitions
follow ``shared/norms/mannersdb-answers.json``:

* **answer shares** of an action: the fraction of all rater answers at 1, 2, 3, 4 and 5;
  *pooled* is the mean of the nine actions' shares (every image carries all nine);
* **within-scene SD**: per (image, action) the sample SD (``ddof=1``) of that image's raters'
  answers; compared as the *mean* at 3 raters (people: 1.04) and the *median* at all of a
  scene's raters (people: 1.18 with ~15 raters);
* **total-variation distance** between two share vectors: half the sum of absolute differences.

MannersDB's figures (:func:`human`) are the derived statistics copied into
``assets/norms/raters.json`` by the fit: its per-action shares (the circle table for the
first eight actions, the arrow table for Starting a conversation, as the norm model scores
them) and within-scene SDs. The data itself is not in the project.
"""

from __future__ import annotations

import itertools
import json
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from edd_sim.constants import ACTIONS, SCORE_MIN
from edd_sim.labels.raters import N_LEVELS, RaterModel, default_model, raters_file
from edd_sim.errors import EddSimError


@dataclass(frozen=True, eq=False)
class HumanFigures:
    shares: np.ndarray  # (9, 5) in ACTIONS order
    mannersdb_pooled: np.ndarray  # (5,) MannersDB's own pooled shares (all scenes, its 8 actions)
    sd_mean_3: float  # mean within-scene SD, 3 raters drawn per scene
    sd_median_all: float  # median within-scene SD, all of a scene's raters (~15)
    sd_median_by_action: np.ndarray  # (9,) median within-scene SD per action, scene type as scored
    sd_median_3: float  # median within-scene SD, 3 raters drawn per scene (coarse: 3 integers)
    sd_mean_all: float  # mean within-scene SD, all of a scene's raters

    @property
    def pooled(self) -> np.ndarray:
        """(5,) mean of the nine actions' shares: what a rendered image's nine answers should pool to."""
        return self.shares.mean(axis=0)


@lru_cache(maxsize=None)
def human() -> HumanFigures:
    """MannersDB's figures as shipped with the fitted rater model."""
    path = raters_file()
    data = json.loads(path.read_text())["mannersdb"]
    return HumanFigures(np.array([data["shares"][a] for a in ACTIONS], float), np.array(data["pooled_all"], float),
                        float(data["sd_mean_3_raters"]), float(data["sd_median_all_raters"]),
                        np.array([data["sd_median_by_action"][a] for a in ACTIONS], float),
                        float(data["sd_median_3_raters"]), float(data["sd_mean_all_raters"]))


def real_answers_file():
    from edd_sim.resources import assets_dir

    return assets_dir() / "norms" / "socialsense-answers.json"


@lru_cache(maxsize=None)
def real_domain_shares() -> dict[str, np.ndarray]:
    """(5,) answer shares of each domain of the real datasets (MannersDB+ / OfficeDB), nine actions pooled,
    as read off the paper's notebook figures (``assets/norms/socialsense-answers.json``)."""
    data = json.loads(real_answers_file().read_text())
    return {d: np.asarray(row["shares"], float) for d, row in data["domains"].items()}


def tv(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Total-variation distance between share vectors along the last axis."""
    return 0.5 * np.abs(np.asarray(p, float) - np.asarray(q, float)).sum(axis=-1)


def answer_shares(ratings: np.ndarray) -> np.ndarray:
    """(9, 5) share of answers 1..5 per action from integer ratings (..., 9) (any leading shape)."""
    flat = np.asarray(ratings).reshape(-1, len(ACTIONS))
    counts = np.stack([(flat == SCORE_MIN + k).sum(axis=0) for k in range(N_LEVELS)], axis=1)
    return counts / max(len(flat), 1)


def within_sd(ratings: np.ndarray) -> np.ndarray:
    """(n_images, 9) sample SD (ddof=1) of each image's raters, from ratings (n_images, n_raters, 9)."""
    ratings = np.asarray(ratings, float)
    if ratings.ndim != 3 or ratings.shape[1] < 2:
        raise EddSimError(f"ratings must be (images, raters >= 2, {len(ACTIONS)}), got {ratings.shape}")
    return ratings.std(axis=1, ddof=1)


@lru_cache(maxsize=None)
def _triples() -> tuple[np.ndarray, np.ndarray]:
    answers = np.array(list(itertools.product(range(N_LEVELS), repeat=3)))
    return answers, (answers + SCORE_MIN).std(axis=1, ddof=1)


def mean_sd_3_exact(probs: np.ndarray) -> np.ndarray:
    """Exact expected sample SD of 3 independent answers with probabilities ``probs`` (..., 5)."""
    answers, sds = _triples()
    p = np.asarray(probs, float)
    weight = p[..., answers[:, 0]] * p[..., answers[:, 1]] * p[..., answers[:, 2]]
    return weight @ sds


def expected_shares(scores: np.ndarray, model: RaterModel | None = None) -> np.ndarray:
    """(9, 5) exact answer shares of one rater over scenes with norm scores (n, 9): no sampling noise."""
    return (model or default_model()).answer_probs(scores).reshape(-1, len(ACTIONS), N_LEVELS).mean(axis=0)


def simulate(scores: np.ndarray, seeds, n_raters: int, stage: str = "raters",
             model: RaterModel | None = None) -> np.ndarray:
    """Ratings (n, n_raters, 9) of scenes with norm scores (n, 9) and scene seeds (n,), each scene's raters
    drawn from ``stage_rng(scene seed, stage)``: with the default stage, the very answers ``generate`` writes
    for those scenes."""
    from edd_sim.scene.sampling import stage_rng

    model = model or default_model()
    return np.stack([model.rate(s, stage_rng(int(seed), stage), n_raters) for s, seed in zip(np.asarray(scores), seeds)])


@dataclass(frozen=True)
class Report:
    """Simulated raters' figures beside MannersDB's, on one set of scenes."""

    shares: np.ndarray  # (9, 5) sampled answer shares
    shares_exact: np.ndarray  # (9, 5) exact (probability-weighted) shares
    sd_mean_3: float  # mean within-image SD at 3 raters (exact expectation)
    sd_mean_3_sampled: float  # the same from the 3 sampled raters
    sd_median_15: float  # median within-scene SD at 15 raters (sampled)
    sd_median_15_by_action: np.ndarray  # (9,)
    n_scenes: int

    def tv_by_action(self, exact: bool = False) -> np.ndarray:
        return tv(self.shares_exact if exact else self.shares, human().shares)

    def tv_pooled(self, exact: bool = False) -> float:
        return float(tv((self.shares_exact if exact else self.shares).mean(axis=0), human().pooled))


def report(scores: np.ndarray, seeds, model: RaterModel | None = None) -> Report:
    """Shares and disagreement of simulated raters on scenes with norm scores (n, 9) and scene seeds (n,):
    shares of the 3 raters ``generate`` draws (sampled) and exact, the mean SD at 3 raters (exact), the
    median SD at 15 raters per scene (sampled, from another stage of the scene seed)."""
    model = model or default_model()
    scores = np.asarray(scores, float)
    three = simulate(scores, seeds, 3, model=model)
    fifteen = within_sd(simulate(scores, seeds, 15, "raters-15", model))
    return Report(answer_shares(three), expected_shares(scores, model),
                  float(mean_sd_3_exact(model.answer_probs(scores)).mean()), float(within_sd(three).mean()),
                  float(np.median(fifteen)),
                  np.median(fifteen, axis=0), len(scores))


def sample_scores(n: int, seed: int, domain: str = "Home") -> tuple[np.ndarray, np.ndarray]:
    """Norm scores (n, 9) and scene seeds (n,) of the first ``n`` scenes of ``domain`` in a dataset of seed
    ``seed``, sampled as ``generate`` samples them; no rendering: the labels come from the SceneConfig."""
    from edd_sim.labels.norm_model import expected_scores
    from edd_sim.scene.sampling import sample_scene, scene_seed
    from edd_sim.scene.spec import get_spec

    spec = get_spec(domain)
    seeds = np.array([scene_seed(seed, domain, i) for i in range(n)], dtype=np.int64)
    return np.stack([expected_scores(sample_scene(spec, int(s)), spec) for s in seeds]), seeds


def home_scores(n: int, seed: int, domain: str = "Home") -> np.ndarray:
    """Norm scores (n, 9) only (:func:`sample_scores`)."""
    return sample_scores(n, seed, domain)[0]


def format_report(rep: Report) -> str:
    """The measured table: per action the answer shares and their distance to MannersDB's, then the SDs."""
    from edd_sim.constants import SHORT_ACTIONS as SHORT

    h = human()
    lines = [f"Simulated raters on {rep.n_scenes} sampled scenes vs MannersDB's people",
             "", "| action | simulated 1-5 (3 raters) | MannersDB 1-5 | TV | TV exact | SD@15 sim | SD people |",
             "|---|---|---|---|---|---|---|"]
    fmt = " ".join
    for i, a in enumerate(ACTIONS):
        lines.append(f"| {SHORT[a]} | {fmt(f'{x:.2f}' for x in rep.shares[i])} | {fmt(f'{x:.2f}' for x in h.shares[i])} "
                     f"| {rep.tv_by_action()[i]:.3f} | {rep.tv_by_action(True)[i]:.3f} "
                     f"| {rep.sd_median_15_by_action[i]:.2f} | {h.sd_median_by_action[i]:.2f} |")
    lines.append(f"| pooled | {fmt(f'{x:.2f}' for x in rep.shares.mean(0))} | {fmt(f'{x:.2f}' for x in h.pooled)} "
                 f"| {rep.tv_pooled():.3f} | {rep.tv_pooled(True):.3f} | {rep.sd_median_15:.2f} | {h.sd_median_all:.2f} |")
    lines += ["", f"pooled TV to MannersDB's own pooled shares ({fmt(f'{x:.2f}' for x in h.mannersdb_pooled)}): "
              f"{float(tv(rep.shares.mean(0), h.mannersdb_pooled)):.3f}",
              f"worst action TV: {rep.tv_by_action().max():.3f} (exact {rep.tv_by_action(True).max():.3f})",
              f"mean within-image SD at 3 raters: {rep.sd_mean_3:.3f} exact, {rep.sd_mean_3_sampled:.3f} sampled "
              f"(people {h.sd_mean_3:.3f})",
              f"median within-scene SD at 15 raters: {rep.sd_median_15:.3f} (people {h.sd_median_all:.3f})"]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    import argparse

    parser = argparse.ArgumentParser(prog="python -m edd_sim.labels.rater_stats",
                                     description="Simulated raters' answer shares and disagreement beside MannersDB's "
                                                 "on the scenes generate would make (no rendering).")
    parser.add_argument("--domain", default="Home")
    parser.add_argument("--scenes", type=int, default=600, help="images of the domain (the demo makes 600)")
    parser.add_argument("--seed", type=int, default=0, help="dataset seed (the demo's is 0)")
    args = parser.parse_args(argv)
    scores, seeds = sample_scores(args.scenes, args.seed, args.domain)
    print(f"{args.domain}, dataset seed {args.seed}, rater model {default_model().version}")
    print(format_report(report(scores, seeds)))
    return 0


__all__ = ["HumanFigures", "Report", "answer_shares", "real_domain_shares", "expected_shares", "format_report", "home_scores", "human",
           "mean_sd_3_exact", "report", "sample_scores", "simulate", "tv", "within_sd"]


if __name__ == "__main__":
    raise SystemExit(main())

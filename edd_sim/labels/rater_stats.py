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
from pathlib import Path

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


def simulate(scores: np.ndarray, seeds, *, n_raters: int, stage: str = "raters",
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
    three = simulate(scores, seeds, n_raters=3, model=model)
    fifteen = within_sd(simulate(scores, seeds, n_raters=15, stage="raters-15", model=model))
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


def action_rows(rep: Report) -> list[list[str]]:
    """Per action, then pooled: simulated and MannersDB's answer shares, their TV (sampled, exact), the median
    within-scene SD at 15 simulated raters and people's."""
    from edd_sim.constants import SHORT_ACTIONS as SHORT

    h = human()

    def fmt(xs) -> str:
        return " ".join(f"{x:.2f}" for x in xs)

    rows = [[SHORT[a], fmt(rep.shares[i]), fmt(h.shares[i]), f"{rep.tv_by_action()[i]:.3f}",
             f"{rep.tv_by_action(True)[i]:.3f}", f"{rep.sd_median_15_by_action[i]:.2f}",
             f"{h.sd_median_by_action[i]:.2f}"] for i, a in enumerate(ACTIONS)]
    return rows + [["pooled", fmt(rep.shares.mean(0)), fmt(h.pooled), f"{rep.tv_pooled():.3f}",
                    f"{rep.tv_pooled(True):.3f}", f"{rep.sd_median_15:.2f}", f"{h.sd_median_all:.2f}"]]


ACTION_COLUMNS = ["action", "simulated 1–5 (3 raters)", "MannersDB 1–5", "TV", "TV exact", "SD@15 sim", "SD people"]


def format_report(rep: Report) -> str:
    """The measured table: per action the answer shares and their distance to MannersDB's, then the SDs."""
    h = human()
    lines = [f"Simulated raters on {rep.n_scenes} sampled scenes vs MannersDB's people", "",
             "| " + " | ".join(ACTION_COLUMNS) + " |", "|" + "---|" * len(ACTION_COLUMNS)]
    lines += ["| " + " | ".join(row) + " |" for row in action_rows(rep)]
    fmt = " ".join
    lines += ["", f"pooled TV to MannersDB's own pooled shares ({fmt(f'{x:.2f}' for x in h.mannersdb_pooled)}): "
              f"{float(tv(rep.shares.mean(0), h.mannersdb_pooled)):.3f}",
              f"worst action TV: {rep.tv_by_action().max():.3f} (exact {rep.tv_by_action(True).max():.3f})",
              f"mean within-image SD at 3 raters: {rep.sd_mean_3:.3f} exact, {rep.sd_mean_3_sampled:.3f} sampled "
              f"(people {h.sd_mean_3:.3f})",
              f"median within-scene SD at 15 raters: {rep.sd_median_15:.3f} (people {h.sd_median_all:.3f})"]
    return "\n".join(lines)


# The code the figures depend on: the labels (norm and rater models, their fits), Home's spec and the scene
# sampler that makes its scenes, and the shipped fitted figures.
CODE = ("edd_sim/labels", "edd_sim/scene/spec.py", "edd_sim/scene/sampling.py", "scenes/home.yaml", "assets/norms")
TOLERANCE_SD = 0.05  # the disagreement figures' tolerance around people's
TARGETS = (("pooled answer-share TV", "≤ 0.03"), ("worst action TV", "≤ 0.06"))


def _met(ok: bool) -> str:
    return "met" if ok else "not met"


def results_tables(rep: Report, scores: np.ndarray, *, seeds, model: RaterModel | None = None) -> tuple[dict, dict]:
    """The results file's tables and values (:mod:`edd_sim.results`): ``actions`` (:func:`format_report`'s
    per-action table), ``targets`` (each target, the figure it judges and whether that figure as written meets
    it), ``cuts`` (the shipped fit's cut points) and the page's inline figures: MannersDB's, the fit's, how close
    the expected label stays to the norm score and how noisy a 3-rater label is around it."""
    from edd_sim.results import table

    model = model or default_model()
    h = human()
    actions = table(ACTION_COLUMNS, action_rows(rep))

    # Each target judged on its figure as the table writes it.
    pooled, worst = f"{rep.tv_pooled():.3f}", f"{rep.tv_by_action().max():.3f}"
    sd3, sd15 = f"{rep.sd_mean_3:.3f}", f"{rep.sd_median_15:.3f}"
    people3, people15 = f"{h.sd_mean_3:.2f}", f"{h.sd_median_all:.2f}"
    own = float(tv(rep.shares.mean(0), h.mannersdb_pooled))
    targets = table(["figure", "target", "recorded", "judged"], [
        [TARGETS[0][0], TARGETS[0][1], f"{pooled} ({own:.3f} to MannersDB's own pooled shares)",
         _met(float(pooled) <= 0.03)],
        [TARGETS[1][0], TARGETS[1][1], f"{worst} (exact {rep.tv_by_action(True).max():.3f})",
         _met(float(worst) <= 0.06)],
        ["mean within-image SD, 3 raters", f"{people3} ± {TOLERANCE_SD:.2f}",
         f"{sd3} exact, {rep.sd_mean_3_sampled:.3f} sampled",
         _met(abs(float(sd3) - float(people3)) <= TOLERANCE_SD + 1e-9)],
        ["median within-scene SD, 15 raters", f"{people15} ± {TOLERANCE_SD:.2f}", sd15,
         _met(abs(float(sd15) - float(people15)) <= TOLERANCE_SD + 1e-9)]])

    cuts = table(["action", "τ₁", "τ₂", "τ₃", "τ₄"], [[a, *(f"{x:.2f}" for x in model.thresholds[i])]
                                                      for i, a in enumerate(ACTIONS)])
    noise = model.noise_sd
    fit = json.loads(Path(model.source or raters_file()).read_text()).get("fit", {})

    expected, scores = model.expected(scores), np.asarray(scores, float)
    label = simulate(scores, seeds, n_raters=3, model=model).mean(axis=1)
    rmse = np.sqrt(((label - expected) ** 2).mean(axis=0))
    values = {
        "version": model.version, "scenes": str(rep.n_scenes),
        "people.pooled": " / ".join(f"{x:.2f}" for x in h.mannersdb_pooled),
        "people.sd_median_all": f"{h.sd_median_all:.2f}", "people.sd_mean_3": f"{h.sd_mean_3:.2f}",
        "people.sd_mean_3_exact": f"{h.sd_mean_3:.3f}", "people.sd_median_all_exact": f"{h.sd_median_all:.3f}",
        "sigma": f"{float(model.sigma.mean()):.3f}" if np.ptp(model.sigma) == 0
        else f"{model.sigma.min():.3f}–{model.sigma.max():.3f}",
        "leniency": f"{model.leniency_sd:g}",
        "noise": f"{noise[0]:.3f}, the same for every action" if np.ptp(noise) == 0
        else f"{noise.min():.3f}–{noise.max():.3f} by action",
        "fit.scenes": str(fit.get("scenes", "--")), "fit.seed": str(fit.get("dataset_seed", "--")),
        "fit.sigma": f"{fit['latent_sd']:.2f}" if "latent_sd" in fit else "--",
        "fit.sd_mean_3": f"{fit['sd_mean_3_raters']:.3f}" if "sd_mean_3_raters" in fit else "--",
        "fit.sd_median_15": f"{fit['sd_median_15_raters']:.3f}" if "sd_median_15_raters" in fit else "--",
        "sd_by_action_gap": f"{np.abs(rep.sd_median_15_by_action - h.sd_median_by_action).max():.2f}",
        "expected.gap_mean": f"{np.abs(expected - scores).mean():.2f}",
        "expected.gap_max": f"{np.abs(expected - scores).max():.2f}",
        "expected.corr_min": f"{min(np.corrcoef(expected[:, a], scores[:, a])[0, 1] for a in range(len(ACTIONS))):.3f}",
        "expected.sd": f"{expected.std(axis=0).mean():.2f}", "score.sd": f"{scores.std(axis=0).mean():.2f}",
        "label.rmse": f"{float(np.sqrt((rmse ** 2).mean())):.3f}",
        "label.rmse_range": f"{rmse.min():.2f}–{rmse.max():.2f}", "label.sd": f"{label.std(axis=0).mean():.2f}"}
    return {"actions": actions, "targets": targets, "cuts": cuts}, values


def main(argv: list[str] | None = None) -> int:
    import argparse
    import sys

    parser = argparse.ArgumentParser(prog="python -m edd_sim.labels.rater_stats",
                                     description="Simulated raters' answer shares and disagreement beside MannersDB's "
                                                 "on the scenes generate would make (no rendering).")
    parser.add_argument("--domain", default="Home")
    parser.add_argument("--scenes", type=int, default=600, help="images of the domain (the demo makes 600)")
    parser.add_argument("--seed", type=int, default=0, help="dataset seed (the demo's is 0)")
    parser.add_argument("--out", type=Path, default=None,
                        help="results JSON (edd_sim/results.py), e.g. docs/results/raters-home.json")
    args = parser.parse_args(argv)
    if args.scenes < 2:
        print("error: --scenes must be at least 2", file=sys.stderr)
        return 2
    from edd_sim.results import start

    recorder = start(f"raters-{args.domain.lower()}", code=CODE, command="python -m edd_sim.labels.rater_stats " + " ".join(
        argv if argv is not None else sys.argv[1:]))
    try:
        scores, seeds = sample_scores(args.scenes, args.seed, args.domain)
    except EddSimError as exc:
        print(f"error: {exc} (--domain)", file=sys.stderr)
        return 2
    rep = report(scores, seeds)
    print(f"{args.domain}, dataset seed {args.seed}, rater model {default_model().version}")
    print(format_report(rep))
    if args.out:
        tables, values = results_tables(rep, scores, seeds=seeds)
        recorder.write(args.out, tables, values, domain=args.domain, dataset_seed=args.seed)
        print(f"wrote {args.out}")
    return 0


__all__ = ["HumanFigures", "Report", "action_rows", "answer_shares", "real_domain_shares", "expected_shares", "format_report", "home_scores", "human",
           "mean_sd_3_exact", "report", "results_tables", "sample_scores", "simulate", "tv", "within_sd"]


if __name__ == "__main__":
    raise SystemExit(main())

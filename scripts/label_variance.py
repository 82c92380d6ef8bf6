"""How much of the labels' variance the norm model takes from the people and how much from the room.

    PYTHONPATH=. python scripts/label_variance.py [--scenes 600] [--seed 52] [--out OUT/label-variance.json]

A rendered scene's noise-free score of an action is ``clip(S + T + O)``: ``S`` the home ridge model on the
scene's MannersDB features (the people, children and pets around the robot and the robot's work radius:
the social side), ``T`` the domain's declared terms (room-dependent readings such as people per 10 m2) and
``O`` the domain's offsets (the room as such: the environment side). On ``--scenes`` scenes per paper domain,
sampled as ``generate`` samples them (no rendering), per action over all six domains pooled (each domain
equally): the shares of the score's variance that ``Var(S)``, ``Var(T + O)`` and the between-domain
variance of the score (``Var(E[score | domain])``) make up, beside the cross-validated R2 of MannersDB's
ridge fit on the real ratings (``assets/norms/home-ridge-reencoded.json``: the social features' share of the
real per-scene mean ratings' variance, in one environment).

Then one answer pooled over the nine actions, as the real datasets' per-domain histograms give it
(``assets/norms/socialsense-answers.json``): the share of its variance between the domains
(``sum_d w_d (mean_d - mean)^2`` over the total, ``w_d`` the real number of answers of domain ``d``), for
the real answers and for edd-sim's one-rater answer shares (the rater model on the scores) with the same
weights. Writes a results file (:mod:`edd_sim.results`).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from edd_sim import results
from edd_sim.constants import ACTIONS, PAPER_DOMAINS, SCORE_MAX, SCORE_MIN
from edd_sim.labels.norm_model import MANNERSDB_ACTIONS, default_model, modifier_shift, norms_dir
from edd_sim.labels.rater_stats import real_answers_file
from edd_sim.labels.raters import default_model as default_raters
from edd_sim.scene.spec import Norms, get_spec

CODE = ("edd_sim/labels", "edd_sim/scene", "scenes", "assets/norms", "scripts/label_variance.py")
LEVELS = np.arange(SCORE_MIN, SCORE_MAX + 1, dtype=float)


def sample(domain: str, n: int, seed: int) -> dict[str, np.ndarray]:
    """The home model's scores S, the terms' shift T and the offsets O (each n x 9) of ``n`` scenes of ``domain``."""
    from edd_sim.labels.features import scene_features, scene_terms
    from edd_sim.scene.sampling import sample_scene, scene_seed

    spec = get_spec(domain)
    model, only_terms = default_model(), Norms({}, spec.norms.terms)
    offsets = np.array([spec.norms.offsets.get(a, 0.0) for a in ACTIONS])
    s, t = [], []
    for i in range(n):
        config = sample_scene(spec, int(scene_seed(seed, domain, i)))
        raw = scene_features(config)
        s.append(model.predict_raw(raw)[0])
        t.append(modifier_shift(raw, scene_terms(config), only_terms))
    s, t = np.array(s), np.array(t)
    return {"S": s, "T": t, "O": np.broadcast_to(offsets, s.shape).copy()}


def scores(parts: dict[str, np.ndarray], domain: str) -> np.ndarray:
    """The noise-free scores as the norm model makes them: declared actions clipped to [1, 5] after the shift."""
    from edd_sim.labels.norm_model import declared_actions

    out = parts["S"] + parts["T"] + parts["O"]
    declared = declared_actions(get_spec(domain).norms)
    out[:, declared] = np.clip(out[:, declared], SCORE_MIN, SCORE_MAX)
    return out


def between_share(means: np.ndarray, variances: np.ndarray, weights: np.ndarray) -> float:
    """Between-group variance over the total, groups with ``means``, ``variances`` and ``weights``."""
    w = weights / weights.sum()
    mean = float(w @ means)
    between = float(w @ (means - mean) ** 2)
    return between / (between + float(w @ variances))


def share_stats(shares: np.ndarray) -> tuple[float, float]:
    """Mean and variance of an answer with these (5,) level shares."""
    mean = float(shares @ LEVELS)
    return mean, float(shares @ LEVELS**2) - mean**2


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", type=int, default=600, help="scenes sampled per paper domain")
    parser.add_argument("--seed", type=int, default=52, help="dataset seed of the sampled scenes")
    parser.add_argument("--out", type=Path, default=Path("out/label-variance.json"))
    args = parser.parse_args(argv)
    recorder = results.start("label-variance", code=CODE)
    parts = {d: sample(d, args.scenes, args.seed) for d in PAPER_DOMAINS}
    y = {d: scores(p, d) for d, p in parts.items()}
    pooled = {k: np.concatenate([parts[d][k] for d in PAPER_DOMAINS]) for k in ("S", "T", "O")}
    every = np.concatenate([y[d] for d in PAPER_DOMAINS])
    total = every.var(axis=0)
    domain_means = np.stack([y[d].mean(axis=0) for d in PAPER_DOMAINS])
    between = domain_means.var(axis=0)  # the domains weigh equally (as many scenes each)
    fit = json.loads((norms_dir() / "home-ridge-reencoded.json").read_text())["fit"]
    rows, values = [], {}
    for a, action in enumerate(ACTIONS):
        social = pooled["S"][:, a].var() / total[a]
        room = (pooled["T"][:, a] + pooled["O"][:, a]).var() / total[a]
        r2 = fit[MANNERSDB_ACTIONS[action]]["cv_r2"]
        rows.append([action, f"{np.sqrt(total[a]):.2f}", f"{social:.2f}", f"{room:.2f}", f"{between[a] / total[a]:.2f}",
                     f"{r2:.2f}"])
        values[f"social.{action}"], values[f"between.{action}"] = f"{social:.2f}", f"{between[a] / total[a]:.2f}"
    per_action = results.table(
        ["action", "score SD (edd-sim)", "Var(S) share: people (edd-sim)", "Var(T + O) share: room (edd-sim)",
         "between-domain share (edd-sim)", "MannersDB ridge CV R2 (real ratings, one room)"], rows,
        f"{args.scenes} sampled scenes per paper domain (seed {args.seed}), noise-free scores; the shares of S and "
        "T + O need not sum to 1 (their covariance and the clipping).")
    real = json.loads(Path(real_answers_file()).read_text())["domains"]
    weights = np.array([sum(real[d]["counts"]) for d in PAPER_DOMAINS])
    raters = default_raters()
    sim_shares = {d: raters.answer_probs(y[d]).reshape(-1, len(LEVELS)).mean(axis=0) for d in PAPER_DOMAINS}
    shares = {"real": {d: np.asarray(real[d]["shares"], float) for d in PAPER_DOMAINS}, "edd-sim": sim_shares}
    pooled_rows = []
    for name, by_domain in shares.items():
        stats = np.array([share_stats(by_domain[d]) for d in PAPER_DOMAINS])
        share = between_share(stats[:, 0], stats[:, 1], weights)
        values[f"between.pooled.{name}"] = f"{share:.4f}"
        pooled_rows.append([name, *(f"{m:.2f}" for m in stats[:, 0]), f"{share:.4f}"])
    pooled_table = results.table(["answers", *(f"mean {d}" for d in PAPER_DOMAINS), "between-domain share"],
                                 pooled_rows, "one answer pooled over the nine actions; the domains weighted by the "
                                 "real number of answers")
    path = recorder.write(args.out, {"per-action": per_action, "pooled": pooled_table}, values)
    for t in (per_action, pooled_table):
        print(" | ".join(t["columns"]))
        for r in t["rows"]:
            print(" | ".join(r))
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

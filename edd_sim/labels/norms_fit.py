"""Fit the paper office domains' norm offsets to the real datasets' per-domain answer shares.

    PYTHONPATH=. python -m edd_sim.labels.norms_fit [--answers assets/norms/socialsense-answers.json]
        [--scenes 1500] [--seed 38] [--eval-scenes 600] [--eval-seed 3801] [--write-specs]
        [--out docs/results/office-norms.json]

What is fitted: for each paper office domain (:data:`OFFICES`), its nine per-action offsets
(``norms.offsets`` of its spec), with the rater model (:mod:`edd_sim.labels.raters`), the home
norm model and the domain's declared ``terms`` as they are. On ``--scenes`` scenes of the
domain sampled as ``generate`` samples them (dataset seed ``--seed``; no rendering: the norm
scores come from the SceneConfig), the offsets minimise

* the squared distance of the pooled answer shares (the nine actions' exact one-rater shares,
  averaged over scenes: what the notebook's per-domain histogram pools) to the real ones, in
  units of :data:`SHARE_TOL`, plus the mean answer's, in units of :data:`MEAN_TOL`;
* plus the offsets' departure from the spec's offsets (where the fit starts) *beyond a common shift*, in units of
  :data:`PATTERN_TOL`: a domain moves as a whole freely, and its actions keep the declared
  order of strictness unless the shares need otherwise. The reference is the spec as it is, so a
  rerun on fitted specs refits around the fitted offsets and need not return them exactly.

Home keeps its spec (no offsets; its raters were fitted to MannersDB, :mod:`edd_sim.labels.raters_fit`);
the extra domains keep their declared offsets. ``--write-specs`` writes the fitted offsets
(rounded to 0.01) into the office specs' ``offsets:`` lines.

Then every paper domain is measured on ``--eval-scenes`` fresh scenes (dataset seed
``--eval-seed``) as ``generate`` would label them: exact answer shares, the 3 raters'
sampled shares, the mean answer, the share of 5s, the mean within-image SD at 3 raters and
the TV distance to the real shares; Home's also against MannersDB's people; the means'
Spearman correlation with the real ones (the six domains', and the five offices'). ``--out``
writes it all, with the command, commit and date, as JSON.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from scipy.optimize import minimize
from scipy.stats import spearmanr

from edd_sim.constants import ACTIONS, PAPER_DOMAINS, SCORE_MAX, SCORE_MIN
from edd_sim.errors import EddSimError
from edd_sim.results import start, table as result_table
from edd_sim.labels.norm_model import declared_actions, default_model, modifier_shift
from edd_sim.labels.rater_stats import answer_shares, human, mean_sd_3_exact, real_answers_file, simulate, tv, within_sd
from edd_sim.labels.raters import N_LEVELS
from edd_sim.labels.raters import default_model as default_raters
from edd_sim.scene.spec import DomainSpec, Norms, get_spec

OFFICES = ("MeetingRoom", "Hallway", "BigOffice-2", "SmallOffice", "BigOffice-3")
SHARE_TOL = 0.01
MEAN_TOL = 0.02
PATTERN_TOL = 0.3
LEVELS = np.arange(SCORE_MIN, SCORE_MAX + 1)


# The code the figures depend on: the labels, the specs (their fitted offsets) and the rater and norm fits.
CODE = ("edd_sim/labels", "edd_sim/scene/spec.py", "edd_sim/scene/sampling.py", "scenes", "assets/norms")


class NormsFitError(EddSimError):
    """Unusable input to the fit; the message names the file and the entry."""


def default_answers() -> Path:
    return real_answers_file()


def read_real(path: Path) -> dict[str, np.ndarray]:
    """The real per-domain answer shares (5,) of the paper's six domains."""
    try:
        data = json.loads(Path(path).read_text())
        return {d: np.asarray(data["domains"][d]["shares"], float) for d in PAPER_DOMAINS}
    except OSError as exc:
        raise NormsFitError(f"{path}: cannot read the real answer shares: {exc.strerror} (--answers)") from None
    except (KeyError, TypeError, json.JSONDecodeError) as exc:
        raise NormsFitError(f"{path}: missing or bad entry {exc} (--answers)") from None


@dataclass(frozen=True)
class Scenes:
    """A domain's sampled scenes: the home model's scores (n, 9), the declared terms' shift (n, 9), seeds."""

    base: np.ndarray
    terms: np.ndarray
    seeds: np.ndarray


def sample(spec: DomainSpec, n: int, seed: int) -> Scenes:
    from edd_sim.labels.features import scene_features, scene_terms
    from edd_sim.scene.sampling import sample_scene, scene_seed

    model, only_terms = default_model(), Norms({}, spec.norms.terms)
    seeds = np.array([scene_seed(seed, spec.domain, i) for i in range(n)], dtype=np.int64)
    base, shift = [], []
    for s in seeds:
        config = sample_scene(spec, int(s))
        raw = scene_features(config)
        base.append(model.predict_raw(raw)[0])
        shift.append(modifier_shift(raw, scene_terms(config), only_terms))
    return Scenes(np.array(base), np.array(shift), seeds)


def scores(scenes: Scenes, norms: Norms) -> np.ndarray:
    """Norm scores (n, 9) of the scenes under ``norms`` (offsets and the scenes' terms), as
    :func:`edd_sim.labels.norm_model.apply_modifiers` makes them."""
    offsets = np.array([norms.offsets.get(a, 0.0) for a in ACTIONS])
    out = scenes.base + scenes.terms + offsets
    declared = declared_actions(norms)
    out[:, declared] = np.clip(out[:, declared], SCORE_MIN, SCORE_MAX)
    return out


def pooled_shares(s: np.ndarray) -> np.ndarray:
    """(5,) exact one-rater answer shares pooled over scenes and the nine actions."""
    return default_raters().answer_probs(s).reshape(-1, N_LEVELS).mean(axis=0)


def fit_offsets(spec: DomainSpec, scenes: Scenes, real: np.ndarray) -> tuple[dict[str, float], float]:
    """The nine fitted offsets (rounded to 0.01) and the objective's value at them."""
    declared = np.array([spec.norms.offsets.get(a, 0.0) for a in ACTIONS])

    def norms_of(theta: np.ndarray) -> Norms:
        return Norms(dict(zip(ACTIONS, map(float, theta))), spec.norms.terms)

    def loss(theta: np.ndarray) -> float:
        shares = pooled_shares(scores(scenes, norms_of(theta)))
        departure = theta - declared
        departure = departure - departure.mean()
        return float((((shares - real) / SHARE_TOL) ** 2).sum() + ((shares @ LEVELS - real @ LEVELS) / MEAN_TOL) ** 2
                     + ((departure / PATTERN_TOL) ** 2).sum())

    result = minimize(loss, declared, method="Powell", options={"xtol": 1e-3, "ftol": 1e-6, "maxfev": 20000})
    theta = np.round(result.x, 2) + 0.0  # + 0.0: no -0.0 in the specs
    return dict(zip(ACTIONS, map(float, theta))), loss(theta)


def measure(spec: DomainSpec, scenes: Scenes, real: np.ndarray) -> dict:
    """A domain's figures on the scenes, exact and from the 3 raters ``generate`` draws."""
    s = scores(scenes, spec.norms)
    raters = default_raters()
    exact = pooled_shares(s)
    three = simulate(s, scenes.seeds, n_raters=3)
    sampled = answer_shares(three).mean(axis=0)
    out = {"scenes": len(s),
           "shares": np.round(exact, 4).tolist(), "mean": round(float(exact @ LEVELS), 4),
           "share_5": round(float(exact[-1]), 4), "tv_real": round(float(tv(exact, real)), 4),
           "shares_sampled": np.round(sampled, 4).tolist(), "mean_sampled": round(float(three.mean()), 4),
           "share_5_sampled": round(float(sampled[-1]), 4), "tv_real_sampled": round(float(tv(sampled, real)), 4),
           "sd_mean_3_raters": round(float(mean_sd_3_exact(raters.answer_probs(s)).mean()), 4),
           "sd_mean_3_raters_sampled": round(float(within_sd(three).mean()), 4)}
    if spec.domain == "Home":
        h = human()
        per_action = raters.answer_probs(s).mean(axis=0)
        out["mannersdb"] = {"pooled_tv": round(float(tv(per_action.mean(axis=0), h.pooled)), 4),
                            "pooled_tv_sampled": round(float(tv(answer_shares(three).mean(axis=0), h.pooled)), 4),
                            "sd_mean_3_raters_people": h.sd_mean_3}
    return out


def write_offsets(spec: DomainSpec, offsets: dict[str, float]) -> None:
    """Replace the ``offsets:`` line of the spec file's ``norms:`` block with ``offsets``."""
    path = Path(spec.path)
    text = path.read_text()
    line = "  offsets: {" + ", ".join(f"{a}: {v:g}" for a, v in offsets.items()) + "}"
    new, count = re.subn(r"(?m)^(norms:\n)  offsets: \{[^}\n]*\}$", lambda m: m.group(1) + line, text)
    if count != 1:
        raise NormsFitError(f"{path}: no one-line 'offsets: {{...}}' right under 'norms:' to rewrite")
    path.write_text(new)


def table(results: dict) -> dict:
    """The measured figures as a results table (exact shares; the real ones beside)."""
    rows = []
    for d, r in results["domains"].items():
        m, real = r["after"], np.array(r["real_shares"])
        rows.append([d, " ".join(f"{x:.2f}" for x in m["shares"]), " ".join(f"{x:.2f}" for x in real),
                     f"{m['mean']:.2f} ({real @ LEVELS:.2f})", f"{m['share_5']:.2f} ({real[-1]:.2f})",
                     f"{m['sd_mean_3_raters']:.2f}", f"{m['tv_real']:.3f}"])
    return result_table(["domain", "answers 1-5 (edd-sim)", "real 1-5", "mean (real)", "5s (real)",
                         "within-image SD, 3 raters", "TV to the real answers"], rows)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m edd_sim.labels.norms_fit", description=__doc__.split("\n\n")[0])
    parser.add_argument("--answers", type=Path, default=None, help="the real per-domain answer shares")
    parser.add_argument("--scenes", type=int, default=1500, help="scenes per office domain for the fit")
    parser.add_argument("--seed", type=int, default=38, help="dataset seed of the fitting scenes")
    parser.add_argument("--eval-scenes", type=int, default=600, help="fresh scenes per domain for the figures")
    parser.add_argument("--eval-seed", type=int, default=3801, help="dataset seed of the measuring scenes")
    parser.add_argument("--no-fit", action="store_true", help="measure the specs as they are")
    parser.add_argument("--write-specs", action="store_true", help="write the fitted offsets into the office specs")
    parser.add_argument("--out", type=Path, default=None, help="results JSON")
    args = parser.parse_args(argv)
    for name in ("scenes", "eval_scenes"):
        if getattr(args, name) < 10:
            print(f"error: --{name.replace('_', '-')} must be at least 10", file=sys.stderr)
            return 2
    try:
        real = read_real(args.answers or default_answers())
    except NormsFitError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    recorder = start("office-norms", code=CODE, command="python -m edd_sim.labels.norms_fit " + " ".join(
        argv if argv is not None else sys.argv[1:]))
    results: dict = {"rater_model": default_raters().version, "answers": str(args.answers or default_answers()),
                     "fit": {"scenes": args.scenes, "seed": args.seed},
                     "eval": {"scenes": args.eval_scenes, "seed": args.eval_seed}, "domains": {}}
    for domain in PAPER_DOMAINS:
        spec = get_spec(domain)
        row: dict = {"real_shares": real[domain].tolist(), "real_mean": round(float(real[domain] @ LEVELS), 4),
                     "real_share_5": float(real[domain][-1]), "declared_offsets": dict(spec.norms.offsets)}
        evaluation = sample(spec, args.eval_scenes, args.eval_seed)
        row["before"] = measure(spec, evaluation, real[domain])
        if domain in OFFICES and not args.no_fit:
            offsets, value = fit_offsets(spec, sample(spec, args.scenes, args.seed), real[domain])
            row["fitted_offsets"], row["fit_loss"] = offsets, round(value, 4)
            spec = replace(spec, norms=Norms(offsets, spec.norms.terms))
            if args.write_specs:
                write_offsets(spec, offsets)
        row["after"] = measure(spec, evaluation, real[domain])
        if domain in OFFICES:
            row["checks"] = {"mean_within_0.1": abs(row["after"]["mean"] - row["real_mean"]) <= 0.1,
                             "share_5_within_0.04": abs(row["after"]["share_5"] - row["real_share_5"]) <= 0.04}
        results["domains"][domain] = row
        print(f"{domain}: mean {row['before']['mean']:.3f} -> {row['after']['mean']:.3f} "
              f"(real {row['real_mean']:.3f}), "
              f"5s {row['before']['share_5']:.3f} -> {row['after']['share_5']:.3f} (real {row['real_share_5']:.3f}), "
              f"TV {row['before']['tv_real']:.3f} -> {row['after']['tv_real']:.3f}", flush=True)
    for when in ("before", "after"):
        for key, domains in (("", PAPER_DOMAINS), ("_offices", OFFICES)):
            means = [results["domains"][d][when]["mean"] for d in domains]
            real_means = [results["domains"][d]["real_mean"] for d in domains]
            results[f"spearman{key}_{when}"] = round(float(spearmanr(means, real_means).statistic), 4)
    home = results["domains"]["Home"]["after"]
    results["home_checks"] = {"pooled_tv_within_0.03": home["mannersdb"]["pooled_tv"] <= 0.03,
                              "sd_within_0.05_of_people": abs(home["sd_mean_3_raters"]
                                                              - home["mannersdb"]["sd_mean_3_raters_people"]) <= 0.05}
    print(f"Spearman of the six means vs the real ones: {results['spearman_before']:.2f} -> "
          f"{results['spearman_after']:.2f} (the five offices': {results['spearman_offices_before']:.2f} -> "
          f"{results['spearman_offices_after']:.2f})")
    offices = table(results)
    print("\n".join(" | ".join(row) for row in [offices["columns"], *offices["rows"]]))
    if args.out:
        values = {key: f"{results[key]:.2f}" for key in results if key.startswith("spearman")}
        recorder.write(args.out, {"offices": offices}, values, **results)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""How appropriate each of the nine actions is where the robot stands: the norm model or a trained run.

* :func:`edd_sim.labels.norm_model.norm_scores` (the norm model's truth) is what ``generate`` writes as a scene's ``expected`` scores: the exact
  expectation of the simulated raters' label (:func:`edd_sim.labels.raters.expected_label`) given the
  home norm model's scores on the scene's 29 MannersDB features, shifted by the domain's modifiers.
* :class:`RunScorer` asks a trained EDD run instead: one fold's final model sees the
  rendered frame decomposed as the run decomposes its images (ground-truth instances as
  detections, the fold's decoy pool), and predicts the nine scores on the 1-5 scale.
  ``learners/`` is only read.
"""

from __future__ import annotations

import numpy as np

from edd_sim.constants import ACTIONS
from edd_sim.scene.scene_config import SceneConfig
from edd_sim.errors import EddSimError


class ScorerError(EddSimError):
    """A trained run that cannot score frames; the message names the run and what is wrong."""


def action_index(action: str | int) -> int:
    """The index in :data:`ACTIONS` of an action given by name or index."""
    if isinstance(action, (int, np.integer)) and not isinstance(action, bool) and 0 <= action < len(ACTIONS):
        return int(action)
    if isinstance(action, str) and action in ACTIONS:
        return ACTIONS.index(action)
    raise ScorerError(f"action {action!r}: expected one of {', '.join(ACTIONS)} or an index 0-{len(ACTIONS) - 1}")


class RunScorer:
    """Scores rendered frames with fold ``fold``'s final model of the EDD run in ``run``."""

    def __init__(self, run: str, fold: int = 0):
        from pathlib import Path

        from learners.networks import inference_copy
        from learners.evaluation import load_fold_model
        from learners.protocol import ProtocolError, load_config, load_pools

        self.run = Path(run)
        if not (self.run / "config.yaml").is_file():
            raise ScorerError(f"model run {run}: no config.yaml there (expected a folder written by edd-sim train)")
        try:
            self.cfg = load_config(self.run)
            if not 0 <= fold < self.cfg.folds:
                raise ScorerError(f"model run {run}: fold {fold} does not exist; allowed: 0-{self.cfg.folds - 1}")
            model, _ = load_fold_model(self.run, fold, cfg=self.cfg, device="cpu")
            self.model = inference_copy(model)  # BatchNorms folded once: every frame is predicted alone
        except (ProtocolError, RuntimeError, KeyError, OSError) as exc:
            raise ScorerError(f"model run {run}: cannot be loaded ({str(exc).splitlines()[0]})") from None
        pools = self.run / "folds" / f"fold{fold}" / "pools.npz"
        self.pools = load_pools(pools) if pools.exists() else {}

    def scores(self, rgb: np.ndarray, instances: np.ndarray, config: SceneConfig) -> np.ndarray:
        """The run's 1-5 predictions of the nine actions for one frame (uint8 HxWx3, its instance map)."""
        import torch

        from learners.protocol import seed_of
        from learners.train import predict

        from edd_sim.views.decomposition import decompose_image
        from edd_sim.scene.frame import Detections

        kinds = {i + 1: a.kind for i, a in enumerate(config.agents)}
        det = Detections.from_instances(np.asarray(instances), kinds)
        views = decompose_image(np.asarray(rgb), det, strategy=self.cfg.strategy, pool=self.pools.get(config.domain),
                                domain=config.domain, image_id=f"{config.domain}_{config.seed}",
                                size=tuple(self.cfg.size), m=self.cfg.decoys, seed=seed_of(self.cfg.seed, "decoys"))
        batch = torch.from_numpy(np.ascontiguousarray(views.transpose(0, 3, 1, 2)))[None]
        pred01 = predict(self.model, batch, idx=[0], device="cpu", amp=False, fold=False)[0]  # folded already
        return 1 + 4 * pred01


__all__ = ["ACTIONS", "RunScorer", "ScorerError", "action_index"]

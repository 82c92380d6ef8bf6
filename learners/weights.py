"""Encoder weights: what ``--weights`` names, reading a file safely, and the pretraining card.

``--weights`` takes

- ``imagenet``: torchvision's MobileNetV2 ImageNet file in the torch hub cache (never
  downloaded); missing, the encoders start from random weights with a loud warning, as
  before (the paper's path);
- ``none``: random weights;
- a short name of a shipped file (:data:`SHIPPED`, e.g. ``sim``: the sim-pretrained
  encoder made by ``edd-sim pretrain``, ``assets/weights/``);
- a path to a state_dict of ``mobilenet_v2().features`` (or of a whole MobileNetV2).

A file is loaded with ``weights_only=True`` into a fresh ``mobilenet_v2().features``
before any training, so a corrupt file or one of another architecture is one clear
error. A file with a card beside it (``<file>.json``, written by ``edd-sim pretrain``)
is checked against the run's data: the card must describe this very file (sha256),
and its corpus must share no domain and no scene seed with the data.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

from edd_sim.resources import assets_dir
from edd_sim.errors import EddSimError

IMAGENET_FILE = "mobilenet_v2-b0353104.pth"  # torchvision MobileNet_V2_Weights.IMAGENET1K_V1
SHIPPED = {"sim": "weights/sim-mobilenetv2-72x128.pt"}  # short name -> file under assets/


class WeightsError(EddSimError):
    """An unusable ``--weights`` value, raised before any training."""


def imagenet_path() -> Path:
    """Where torchvision keeps MobileNetV2's ImageNet weights in the torch hub cache."""
    import torch

    return Path(torch.hub.get_dir()) / "checkpoints" / IMAGENET_FILE


def shipped_path(name: str) -> Path:
    return assets_dir() / SHIPPED[name]


def resolve(weights: str) -> Path | None:
    """The file ``weights`` names (None for ``none``); may not exist for ``imagenet``."""
    if weights == "none":
        return None
    if weights == "imagenet":
        return imagenet_path()
    if weights in SHIPPED:
        path = shipped_path(weights)
        if not path.is_file():
            raise WeightsError(f"--weights {weights}: the shipped file {path} is missing (reinstall, or make it "
                               f"with the command in its README section)")
        return path
    path = Path(weights)
    if not path.is_file():
        raise WeightsError(f"--weights {weights}: no such file (use imagenet, none, "
                           f"{', '.join(SHIPPED)} or a weights file)")
    return path


def init_kind(weights: str, loaded: bool) -> str:
    """What the encoders start from, as recorded in a run's config: imagenet | sim | file | random."""
    if not loaded:
        return "random"
    if weights == "imagenet":
        return "imagenet"
    return "sim" if weights in SHIPPED or card_path(Path(weights)).is_file() else "file"


def features_state(path: Path) -> dict:
    """The ``mobilenet_v2().features`` state_dict in ``path``, checked by loading it (strict)."""
    import torch
    from torchvision.models import mobilenet_v2

    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001  torch raises many kinds for a bad file
        raise WeightsError(f"--weights {path}: not a readable torch weights file ({type(exc).__name__}: "
                           f"{str(exc).splitlines()[0][:120]})") from None
    if not isinstance(state, dict):
        raise WeightsError(f"--weights {path}: holds a {type(state).__name__}, not a state_dict")
    if isinstance(state.get("state_dict"), dict):
        state = state["state_dict"]
    if any(str(k).startswith("features.") for k in state):
        state = {k[len("features."):]: v for k, v in state.items() if k.startswith("features.")}
    try:
        mobilenet_v2(weights=None).features.load_state_dict(state, strict=True)
    except RuntimeError as exc:
        first = [line.strip() for line in str(exc).splitlines() if line.strip()][1:2]
        raise WeightsError(f"--weights {path}: not MobileNetV2 features weights ({first[0][:160] if first else exc})"
                           ) from None
    return state


# ---------------------------------------------------------------- the card
def card_path(weights: Path) -> Path:
    return weights.with_suffix(".json")


def read_card(weights: Path) -> dict | None:
    """The pretraining card beside ``weights``, checked to describe this file; None if there is none."""
    path = card_path(weights)
    if not path.is_file():
        return None
    try:
        card = json.loads(path.read_text())
        corpus = card["corpus"]
        corpus["domains"], corpus["seed"], corpus["per_domain"]
    except (ValueError, KeyError, TypeError) as exc:
        raise WeightsError(f"{path}: not a pretraining card ({type(exc).__name__}: {exc})") from None
    digest = hashlib.sha256(weights.read_bytes()).hexdigest()
    if card.get("sha256") != digest:
        raise WeightsError(f"{path}: the card describes another file (sha256 {str(card.get('sha256'))[:12]}..., "
                           f"{weights.name} is {digest[:12]}...)")
    return card


def corpus_seeds(card: dict) -> set[int]:
    from edd_sim.scene.sampling import scene_seed

    corpus = card["corpus"]
    return {scene_seed(corpus["seed"], d, i) for d in corpus["domains"] for i in range(corpus["per_domain"])}


def check_card(card: dict, weights: Path, *, domains, scene_seeds) -> None:
    """Refuse weights pretrained on the data they would be evaluated on: a shared domain or scene seed."""
    shared = sorted(set(card["corpus"]["domains"]) & set(domains))
    if shared:
        raise WeightsError(f"--weights {weights}: pretrained on {', '.join(shared)}, which this run trains and "
                           f"tests on (its card {card_path(weights).name}); pretrain on other domains "
                           "(edd-sim pretrain --domains ...)")
    seeds = sorted(corpus_seeds(card) & {int(s) for s in scene_seeds})
    if seeds:
        raise WeightsError(f"--weights {weights}: {len(seeds)} scene seed(s) of its pretraining corpus are in this "
                           f"run's data (e.g. {seeds[0]}); pretrain with another --seed")


_SEEDS: dict[str, tuple] = {}  # sidecar path -> (mtime_ns, size, its scene seed or None)


def _sidecar_seed(path: str):
    st = os.stat(path)
    known = _SEEDS.get(path)
    if known is None or known[:2] != (st.st_mtime_ns, st.st_size):
        known = _SEEDS[path] = (st.st_mtime_ns, st.st_size, json.loads(Path(path).read_text()).get("seed"))
    return known[2]


def dataset_scene_seeds(table) -> list[int]:
    """Scene seeds of a rendered dataset's images (from their sidecars, each parsed once per version of the
    file in a process: a sweep checks every trial's data); empty for real data."""
    if "scene_path" not in table:
        return []
    seeds = (_sidecar_seed(p) for p in table["scene_path"] if isinstance(p, str) and p)
    return [int(s) for s in seeds if s is not None]


_CHECKED: set[tuple] = set()  # (path, mtime, size) of the files that loaded


def check_file(weights: str) -> Path | None:
    """The file ``weights`` names, read and loaded into MobileNetV2 features to check it (once per version
    of the file in a process: a sweep checks every trial); None when the encoders start from random weights
    (``none``, or ``imagenet`` without its file)."""
    path = resolve(weights)
    if path is None or not path.is_file():
        return None
    st = path.stat()
    key = (str(path.resolve()), st.st_mtime_ns, st.st_size)
    if key not in _CHECKED:
        features_state(path)
        _CHECKED.add(key)
    return path


def check_weights(weights: str, table, order) -> Path | None:
    """Everything about ``--weights`` that can fail, before training: the file, its card, the overlap.
    Returns the file (None: random weights)."""
    path = check_file(weights)
    if path is None:
        return None
    card = read_card(path)
    if card is not None:
        check_card(card, path, domains=order, scene_seeds=dataset_scene_seeds(table))
    return path


def available() -> list[tuple[str, Path | None, str]]:
    """(name, path, description) of every weights name and whether its file is here (for doctor)."""
    out = []
    path = imagenet_path()
    out.append(("imagenet", path if path.is_file() else None,
                str(path) if path.is_file() else f"not in the torch hub cache ({path})"))
    for name in SHIPPED:
        path = shipped_path(name)
        if path.is_file():
            card = json.loads(card_path(path).read_text()) if card_path(path).is_file() else {}
            corpus = card.get("corpus", {})
            out.append((name, path, f"{path} (pretrained on {corpus.get('n_scenes', '?')} scenes of "
                                    f"{', '.join(corpus.get('domains', []))} at {corpus.get('size')})"))
        else:
            out.append((name, None, f"missing: {path}"))
    return out

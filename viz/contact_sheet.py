"""A contact sheet of rendered scenes with their instance masks overlaid."""

from __future__ import annotations

import cv2
import numpy as np

from edd_sim.scene.frame import Frame, boxes_from_masks

# One colour per agent kind (RGB), shared with the Rerun annotation context.
KIND_COLORS = {
    "adult": (230, 57, 70),
    "child": (255, 183, 3),
    "robot": (33, 158, 188),
    "dog": (106, 153, 78),
    "cat": (155, 93, 229),
}


def overlay(frame: Frame, alpha: float = 0.55) -> np.ndarray:
    """RGB with every agent's silhouette tinted by kind, its box and its label."""
    image = frame.rgb.astype(np.float32)
    ids = [k for k, info in frame.table.items() if info.pixels > 0]
    for k in ids:
        color = np.array(KIND_COLORS[frame.table[k].kind], np.float32)
        mask = frame.instances == k
        image[mask] = (1 - alpha) * image[mask] + alpha * color
    out = image.astype(np.uint8)
    if ids:
        boxes = boxes_from_masks(np.stack([frame.instances == k for k in ids]))
        scale = max(frame.rgb.shape[0] / 288, 0.5)
        for k, (x0, y0, x1, y1) in zip(ids, boxes.astype(int)):
            color = KIND_COLORS[frame.table[k].kind]
            cv2.rectangle(out, (x0, y0), (x1 - 1, y1 - 1), color, 1)
            cv2.putText(out, f"{k}:{frame.table[k].kind}", (x0, max(y0 - 2, 8)), cv2.FONT_HERSHEY_SIMPLEX,
                        0.3 * scale, color, 1, cv2.LINE_AA)
    return out


def contact_sheet(frames: list[Frame], labels: list[str], *, columns: int = 2, tile_width: int = 384) -> np.ndarray:
    """Tiles of (RGB | overlay) pairs, each captioned, ``columns`` pairs per row."""
    tiles = []
    for frame, label in zip(frames, labels):
        h, w = frame.rgb.shape[:2]
        size = (tile_width, round(tile_width * h / w))
        pair = np.concatenate([cv2.resize(frame.rgb, size, interpolation=cv2.INTER_AREA),
                               cv2.resize(overlay(frame), size, interpolation=cv2.INTER_NEAREST)], axis=1)
        caption = np.full((18, pair.shape[1], 3), 255, np.uint8)
        cv2.putText(caption, label, (4, 13), cv2.FONT_HERSHEY_SIMPLEX, 0.42, (20, 20, 20), 1, cv2.LINE_AA)
        tiles.append(np.concatenate([caption, pair], axis=0))
    if not tiles:
        raise ValueError("contact_sheet: no frames")
    blank = np.full_like(tiles[0], 255)
    tiles += [blank] * (-len(tiles) % columns)
    rows = [np.concatenate(tiles[i : i + columns], axis=1) for i in range(0, len(tiles), columns)]
    return np.concatenate(rows, axis=0)

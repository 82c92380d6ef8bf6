"""Procedural surface textures, made here with numpy and OpenCV (nothing is downloaded).

A material is a recipe for a seeded, tileable colour texture of one base colour (an
sRGB palette entry) and the real-world size one copy of it covers (``tile``, metres):
planks are 15 cm wide and tiles 30 cm on any floor, because meshes carry UVs in metres
divided by that size (:mod:`edd_sim.scene.surfaces`). Every pattern is built from periodic
noise (white noise filtered in the Fourier domain, so it wraps at the borders) and from
layouts whose periods divide the texture, so copies meet without a seam.

Per-texture variation: each element (plank, tile, carpet square) gets its own shade and
hue shift, and ``variant`` picks another seed, so two rooms of the same colour differ.
Textures are cached as PNG files under the cache folder (``textures/``), keyed by
material, colour, variant, size and :data:`TEXTURE_VERSION`.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from edd_sim.io import atomic_write
from edd_sim.resources import cache_dir
from edd_sim.errors import EddSimError, unknown

TEXTURE_VERSION = 2
SIZE = 512  # texels per side of every texture
VARIANTS = 4  # seeds per (material, colour)
RGB = tuple[float, float, float]


# ---------------------------------------------------------------- noise
def noise(rng: np.random.Generator, size: int, *, sigma_u: float, sigma_v: float | None = None) -> np.ndarray:
    """Periodic Gaussian-filtered noise (mean 0, std 1); ``sigma_*`` in texels along u (columns) and v (rows)."""
    sigma_v = sigma_u if sigma_v is None else sigma_v
    fy, fx = np.fft.fftfreq(size)[:, None], np.fft.fftfreq(size)[None, :]
    gain = np.exp(-2 * np.pi ** 2 * ((sigma_u * fx) ** 2 + (sigma_v * fy) ** 2))
    out = np.fft.ifft2(np.fft.fft2(rng.standard_normal((size, size))) * gain).real
    return (out - out.mean()) / (out.std() + 1e-12)


def fbm(rng: np.random.Generator, size: int, *, sigmas: tuple[float, ...], falloff: float = 0.6) -> np.ndarray:
    """A sum of noise octaves (coarsest first, each ``falloff`` times the last), std 1."""
    out = sum(falloff ** i * noise(rng, size, sigma_u=s) for i, s in enumerate(sigmas))
    return out / out.std()


def _shade(base: RGB, rng: np.random.Generator, value: float, hue: float) -> np.ndarray:
    """``base`` made lighter/darker by up to ``value`` and warmer/cooler by up to ``hue`` (fractions)."""
    v = 1 + rng.uniform(-value, value)
    h = rng.uniform(-hue, hue)
    return np.clip(np.asarray(base) * v * (1 + h * np.array([1.0, 0.0, -1.0])), 0, 1)


def _emboss(height: np.ndarray, strength: float) -> np.ndarray:
    """Shading of a height field lit from the upper left (periodic differences, so it still tiles)."""
    dx = np.roll(height, -1, 1) - np.roll(height, 1, 1)
    dy = np.roll(height, -1, 0) - np.roll(height, 1, 0)
    return 1 + strength * (dx + dy) / (np.abs(dx + dy).mean() + 1e-12) * 0.5


# ---------------------------------------------------------------- patterns
# Each maker returns an n x n x 3 float image (sRGB, 0-1) covering the material's tile.
def _planks(rng, base: RGB, n: int) -> np.ndarray:
    """Floor boards along u: 8 rows of 15 cm in a 1.2 m tile, staggered joints, grain and rings."""
    rows, row_px = 8, n // 8
    grain = 0.55 * noise(rng, n, sigma_u=48, sigma_v=1.2) + 0.45 * noise(rng, n, sigma_u=14, sigma_v=0.7)
    warp = noise(rng, n, sigma_u=60, sigma_v=20)
    out = np.zeros((n, n, 3))
    for r in range(rows):
        lo, hi = r * row_px, (r + 1) * row_px
        joints = sorted(rng.choice(np.arange(n // 8, n, n // 8), size=int(rng.integers(1, 3)), replace=False)
                        + int(rng.integers(0, n)))
        bounds = [j % n for j in joints]
        for k, start in enumerate(bounds):  # one plank from each joint to the next (wrapping)
            end = bounds[(k + 1) % len(bounds)]
            cols = np.arange(start, end if end > start else end + n) % n
            colour = _shade(base, rng, 0.16, 0.05)
            dv, du = int(rng.integers(0, n)), int(rng.integers(0, n))
            g = np.roll(grain, (dv, du), (0, 1))[lo:hi][:, cols]
            w = np.roll(warp, (dv, du), (0, 1))[lo:hi][:, cols]
            across = (np.arange(lo, hi)[:, None] - lo) / row_px + 0 * g
            rings = np.sin(2 * np.pi * (across * rng.uniform(1.5, 3.5) + 1.8 * w)) ** 8
            lum = 1 + 0.13 * g - 0.16 * rings
            out[lo:hi][:, cols] = colour * lum[..., None]
            out[lo:hi, cols[0]] *= 0.55  # the joint's dark line
        out[lo] *= 0.5  # the gap between rows
        out[lo + 1] *= 0.8
    return out


def _tiles(rng, base: RGB, n: int) -> np.ndarray:
    """Square 30 cm tiles (4x4 in a 1.2 m tile) with light grout, per-tile shade and fine speckle."""
    cells, cell = 4, n // 4
    speckle = 0.05 * noise(rng, n, sigma_u=0.7) + 0.05 * noise(rng, n, sigma_u=18)
    out = np.zeros((n, n, 3))
    edge = np.minimum(np.arange(cell), np.arange(cell)[::-1])
    for i in range(cells):
        for j in range(cells):
            colour = _shade(base, rng, 0.07, 0.02)
            bevel = 1 - 0.08 * np.exp(-np.minimum(edge[:, None], edge[None, :]) / 2.0)
            patch = speckle[i * cell:(i + 1) * cell, j * cell:(j + 1) * cell]
            out[i * cell:(i + 1) * cell, j * cell:(j + 1) * cell] = colour * ((1 + patch) * bevel)[..., None]
    grout = np.zeros(n, bool)
    for k in range(cells):
        grout[[k * cell, k * cell + 1, (k * cell - 1) % n]] = True
    mask = grout[:, None] | grout[None, :]
    out[mask] = np.clip(np.asarray(base) * 0.62 + 0.12, 0, 1)
    return out


def _carpet(rng, base: RGB, n: int) -> np.ndarray:
    """Office carpet squares (2x2 of 50 cm in 1 m), quarter-turned, with tufted pile and mottling."""
    tufts = 0.14 * noise(rng, n, sigma_u=0.6)
    rows_u, rows_v = 0.10 * noise(rng, n, sigma_u=5, sigma_v=0.6), 0.10 * noise(rng, n, sigma_u=0.6, sigma_v=5)
    mottle = 0.04 * noise(rng, n, sigma_u=26)
    half = n // 2
    out = np.zeros((n, n, 3))
    for i in range(2):
        for j in range(2):
            s = (slice(i * half, (i + 1) * half), slice(j * half, (j + 1) * half))
            pile = rows_u[s] if (i + j) % 2 == 0 else rows_v[s]
            out[s] = _shade(base, rng, 0.05, 0.01) * (1 + tufts[s] + pile + mottle[s])[..., None]
    for k in (0, half):  # the seams between squares
        out[k] *= 0.85
        out[:, k] *= 0.85
    return out


def _concrete(rng, base: RGB, n: int) -> np.ndarray:
    """Polished concrete (2 m tile): cloudy mottling, fine grit and sparse pores."""
    lum = 1 + 0.06 * noise(rng, n, sigma_u=40) + 0.04 * noise(rng, n, sigma_u=6) + 0.05 * noise(rng, n, sigma_u=0.7)
    pores = noise(rng, n, sigma_u=0.8) > 3.0
    lum[pores] *= 0.7
    return np.asarray(base) * lum[..., None]


def _plaster(rng, base: RGB, n: int) -> np.ndarray:
    """Rough painted plaster (1 m tile): an embossed height field, faint cloudiness."""
    height = fbm(rng, n, sigmas=(5.0, 2.0, 0.9), falloff=0.75)
    lum = _emboss(height, 0.13) * (1 + 0.03 * noise(rng, n, sigma_u=60)) + 0.035 * height
    return np.asarray(base) * lum[..., None]


def _wood(rng, base: RGB, n: int) -> np.ndarray:
    """Furniture wood (1 m tile): grain along u with ring figure, 25 cm boards of slightly different shade."""
    grain = 0.6 * noise(rng, n, sigma_u=50, sigma_v=1.0) + 0.4 * noise(rng, n, sigma_u=12, sigma_v=0.6)
    warp = noise(rng, n, sigma_u=70, sigma_v=25)
    rings = np.sin(2 * np.pi * (np.arange(n)[:, None] / n * 7 + 1.5 * warp)) ** 10
    lum = 1 + 0.12 * grain - 0.14 * rings
    boards = np.stack([_shade(base, rng, 0.07, 0.03) for _ in range(4)])
    colour = np.repeat(boards, n // 4, axis=0)[:, None, :]
    return colour * lum[..., None]


def _fabric(rng, base: RGB, n: int) -> np.ndarray:
    """Upholstery weave (25 cm tile): 2 mm threads in a basket weave, heathered yarn, soft mottling."""
    period = 4
    x = np.arange(n)
    warp = np.cos(np.pi * x / period)[None, :] ** 2 + 0 * x[:, None]
    weft = np.cos(np.pi * x / period)[:, None] ** 2 + 0 * x[None, :]
    over = ((x[:, None] // period + x[None, :] // period) % 2).astype(bool)
    weave = np.where(over, warp, weft)
    lum = 0.88 + 0.2 * weave + 0.07 * noise(rng, n, sigma_u=0.6) + 0.06 * noise(rng, n, sigma_u=30)
    return _shade(base, rng, 0.04, 0.02) * lum[..., None]


def _leather(rng, base: RGB, n: int) -> np.ndarray:
    """Leather (40 cm tile): crinkled grain of small cells, slight sheen variation."""
    cells = np.abs(noise(rng, n, sigma_u=2.2))
    lum = 1 - 0.12 * np.exp(-cells * 3) + 0.05 * noise(rng, n, sigma_u=25)
    return np.asarray(base) * lum[..., None]


def _metal(rng, base: RGB, n: int) -> np.ndarray:
    """Brushed metal or painted steel (50 cm tile): long fine streaks along u."""
    lum = 1 + 0.09 * noise(rng, n, sigma_u=90, sigma_v=0.5) + 0.04 * noise(rng, n, sigma_u=30)
    return np.asarray(base) * lum[..., None]


def _plastic(rng, base: RGB, n: int) -> np.ndarray:
    """Laminate or painted surfaces (50 cm tile): a faint orange-peel and cloudiness."""
    lum = 1 + 0.035 * noise(rng, n, sigma_u=1.0) + 0.04 * noise(rng, n, sigma_u=35)
    return np.asarray(base) * lum[..., None]


def _foliage(rng, base: RGB, n: int) -> np.ndarray:
    """Leaves (30 cm tile): overlapping leaf blobs of several greens with dark gaps between."""
    out = np.zeros((n, n, 3))
    lum = np.full((n, n), 0.45)
    for _ in range(3):
        field = noise(rng, n, sigma_u=5)
        leaf = field > 0.3
        out[leaf] = _shade(base, rng, 0.25, 0.12)
        lum[leaf] = 0.9 + 0.35 * np.clip(field[leaf] - 0.3, 0, 1)
    out[lum == 0.45] = np.asarray(base)
    return out * lum[..., None]


def _paper(rng, base: RGB, n: int) -> np.ndarray:
    """Paper, boards and cork (50 cm tile): fine fibres."""
    lum = 1 + 0.05 * noise(rng, n, sigma_u=0.7) + 0.03 * noise(rng, n, sigma_u=12)
    return np.asarray(base) * lum[..., None]


def _books(rng, base: RGB, n: int) -> np.ndarray:
    """Book spines (50 cm tile): 2-5 cm columns of many covers around the shelf's colour, dark gaps."""
    out = np.zeros((n, n, 3))
    covers = [np.asarray(base)] + [np.asarray(c) for c in BOOK_COLOURS]
    x = 0
    while x < n:
        w = min(int(rng.integers(7, 21)), n - x)
        colour = covers[int(rng.integers(0, len(covers)))] * rng.uniform(0.75, 1.1)
        band = int(rng.integers(n // 12, n // 5))
        out[:, x:x + w] = colour
        out[band:band + 4, x:x + w] *= 0.6  # a band on the spine
        out[:, x] *= 0.35  # the gap between two books
        x += w
    return out * (1 + 0.04 * noise(rng, n, sigma_u=0.8))[..., None]


BOOK_COLOURS = ((0.55, 0.16, 0.14), (0.14, 0.25, 0.45), (0.85, 0.8, 0.68), (0.2, 0.35, 0.22), (0.75, 0.55, 0.2),
                (0.1, 0.1, 0.1), (0.45, 0.3, 0.45))


def _glass(rng, base: RGB, n: int) -> np.ndarray:
    """Window glass (2 m tile): a brighter and a darker band of sky and faint reflections."""
    v = np.arange(n)[:, None] / n
    lum = 1 + 0.1 * np.cos(2 * np.pi * v) + 0.05 * noise(rng, n, sigma_u=40, sigma_v=8) + 0 * v.T
    return np.asarray(base) * lum[..., None]


def _screen(rng, base: RGB, n: int) -> np.ndarray:
    """A lit display (1 m tile): the screen's colour as a desktop with a few windows and lines of text."""
    v = np.linspace(0, 1, n)[:, None]
    out = np.asarray(base) * (1.15 - 0.35 * v)[..., None] * np.ones((1, n, 1))
    for _ in range(int(rng.integers(2, 4))):
        w, h = int(rng.integers(n // 4, n // 2)), int(rng.integers(n // 5, n // 2.5))
        x, y = int(rng.integers(0, n - w)), int(rng.integers(0, n - h))
        paper = rng.uniform(0.75, 0.95)
        out[y:y + h, x:x + w] = paper
        out[y:y + max(4, h // 12), x:x + w] = _shade((0.25, 0.4, 0.65), rng, 0.2, 0.1)  # title bar
        for line in range(y + h // 6, y + h - 6, 9):  # text lines
            length = int(rng.integers(w // 3, w - 8))
            out[line:line + 3, x + 6:x + 6 + length] = 0.3
    return out


@dataclass(frozen=True)
class Material:
    name: str
    make: Callable[[np.random.Generator, RGB, int], np.ndarray]
    tile: float  # metres covered by one copy of the texture (square)
    roughness: float
    metallic: float = 0.0
    size: int = SIZE // 2  # texels per side: 512 for the room's large surfaces, 256 for furniture's


MATERIALS: dict[str, Material] = {m.name: m for m in (
    Material("planks", _planks, 1.2, 0.5, size=SIZE),
    Material("tiles", _tiles, 1.2, 0.3, size=SIZE),
    Material("carpet", _carpet, 1.0, 0.95, size=SIZE),
    Material("concrete", _concrete, 2.0, 0.7, size=SIZE),
    Material("plaster", _plaster, 1.0, 0.9, size=SIZE),
    Material("wood", _wood, 1.0, 0.55, size=SIZE),
    Material("fabric", _fabric, 0.25, 0.95),
    Material("leather", _leather, 0.4, 0.5),
    Material("metal", _metal, 0.5, 0.35, 0.3),
    Material("plastic", _plastic, 0.5, 0.5),
    Material("foliage", _foliage, 0.3, 0.8),
    Material("paper", _paper, 0.5, 0.85),
    Material("books", _books, 0.5, 0.8),
    Material("glass", _glass, 2.0, 0.1),
    Material("screen", _screen, 1.0, 0.2),
)}
# A room's floor_material (spec.FLOOR_MATERIALS) -> the material drawn.
FLOOR_TEXTURES = {"wood": "planks", "tiles": "tiles", "carpet": "carpet", "concrete": "concrete"}
WALL_TEXTURE = "plaster"


def _seed(material: str, color: RGB, variant: int) -> np.random.Generator:
    key = f"{material}:{','.join(f'{c:.4f}' for c in color)}:{variant}:{TEXTURE_VERSION}"
    return np.random.default_rng(int.from_bytes(hashlib.sha1(key.encode()).digest()[:8], "little"))


def make_texture(material: str, color: RGB, *, variant: int = 0, size: int | None = None) -> np.ndarray:
    """The texture of ``material`` in ``color`` as HxWx3 uint8 sRGB (the same arguments give the same texels)."""
    if material not in MATERIALS:
        raise EddSimError(unknown("material", material, allowed=MATERIALS))
    size = size or MATERIALS[material].size
    image = MATERIALS[material].make(_seed(material, color, variant), tuple(float(c) for c in color), size)
    return np.clip(image * 255 + 0.5, 0, 255).astype(np.uint8)


def texture_path(material: str, color: RGB, *, variant: int = 0, size: int | None = None) -> Path:
    """The cached PNG of :func:`make_texture` (made on first use)."""
    size = size or MATERIALS[material].size
    key = f"{material}-{'-'.join(f'{c:.4f}' for c in color)}-{variant}-{size}-v{TEXTURE_VERSION}"
    path = cache_dir() / "textures" / f"{material}-{hashlib.sha1(key.encode()).hexdigest()[:16]}.png"
    if not path.exists():
        path.parent.mkdir(parents=True, exist_ok=True)
        _, data = cv2.imencode(".png", make_texture(material, color, variant=variant, size=size)[..., ::-1])
        atomic_write(path, data.tobytes(), tidy=False)
    return path


def load_texture(material: str, color: RGB, *, variant: int = 0, size: int | None = None) -> np.ndarray:
    """HxWx4 uint8 RGBA of the cached texture (what SAPIEN's RenderTexture2D takes)."""
    bgr = cv2.imread(str(texture_path(material, color, variant=variant, size=size)), cv2.IMREAD_COLOR)
    rgba = np.empty((*bgr.shape[:2], 4), np.uint8)
    rgba[..., :3], rgba[..., 3] = bgr[..., ::-1], 255
    return rgba

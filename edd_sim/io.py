"""Atomic file writes and PNG helpers: every output appears whole or not at all."""

from __future__ import annotations

import json
import os
import pickle
import tempfile
import zipfile
from collections.abc import Callable
from contextlib import contextmanager, suppress
from pathlib import Path
from typing import Any, Sequence

import cv2
import numpy as np

from edd_sim.errors import EddSimError, damaged


def _file_mode() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


FILE_MODE = _file_mode()  # what open() would give a new file (mkstemp's own files are 0600)
TEMP_ATTEMPTS = 20  # races with writers that remove an empty .tmp/ (see atomic_path)
TEMP_DIR = ".tmp"  # temporaries live in DIR/.tmp/, where no loader pattern (DIR/*.csv, ...) can match them


@contextmanager
def atomic_path(path: Path | str, suffix: str = "", tidy: bool = True):
    """Yield a temporary path in ``path``'s folder's ``.tmp/``; on success it is renamed onto
    ``path``, on failure removed. A kill in between leaves the temporary in ``.tmp/``, which
    the loaders never read and the next run of the command sweeps
    (:func:`edd_sim.guard.sweep_temporaries`). ``suffix`` (default: ``path``'s) keeps writers
    that add an extension (numpy) happy. ``tidy=False`` leaves the empty ``.tmp/`` for the next write
    (the mesh and texture caches, written dozens of times a scene: removing and making the folder again
    doubles the cost of a small write)."""
    path = Path(path)
    tmp_dir = path.parent / TEMP_DIR
    for attempt in range(TEMP_ATTEMPTS):
        try:  # another writer may remove the empty .tmp/ at any moment (even inside mkdir): make it again
            tmp_dir.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(dir=tmp_dir, prefix=f"{path.name}.", suffix=suffix or path.suffix)
            break
        except (FileNotFoundError, FileExistsError):
            if attempt == TEMP_ATTEMPTS - 1:
                raise
        except OSError:  # a full disk, a quota, a read-only filesystem: leave no empty .tmp/ behind
            with suppress(OSError):
                os.rmdir(tmp_dir)
            raise
    os.close(fd)
    try:
        yield Path(tmp)
        os.chmod(tmp, FILE_MODE)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
        if tidy:
            with suppress(OSError):
                os.rmdir(tmp_dir)  # only when empty: finished writes leave no .tmp/ behind


def atomic_write(path: Path | str, data: bytes, tidy: bool = True) -> Path:
    """Write ``data`` to ``path`` atomically (:func:`atomic_path`); returns ``path``."""
    with atomic_path(path, tidy=tidy) as tmp:
        tmp.write_bytes(data)
    return Path(path)


def write_with(path: Path | str, write: Callable[[Path], Any]) -> Path:
    """Call ``write(tmp)`` on a temporary path and move the result onto ``path`` atomically; returns ``path``.

    For writers that want a file name of their own (``DataFrame.to_csv``, ``torch.save``, ``np.savez``)."""
    with atomic_path(path) as tmp:
        write(tmp)
    return Path(path)


def stored_npy(path: Path | str, key: str, mmap_mode: str | None = None) -> np.ndarray | None:
    """The array :func:`cached_npy` stored as ``path`` if its ``path.json`` records ``key``; None otherwise.
    Only reads (``mmap_mode="r"`` maps it read-only)."""
    path = Path(path)
    info = path.with_suffix(".json")
    if path.is_file() and info.is_file() and json.loads(info.read_text()).get("key") == key:
        return np.load(path, mmap_mode=mmap_mode)
    return None


def cached_npy(path: Path | str, key: str, make, **meta) -> np.ndarray:
    """The array stored as ``path`` (.npy) if its ``path.json`` records ``key``, else ``make()`` stored
    there (the array atomically, then the JSON with ``key`` and ``meta``)."""
    path = Path(path)
    stored = stored_npy(path, key)
    if stored is not None:
        return stored
    array = np.asarray(make())
    with atomic_path(path, ".npy") as tmp:
        np.save(tmp, array)
    atomic_write(path.with_suffix(".json"), json.dumps({"key": key, **meta}).encode())
    return array


def json_bytes(data: Any) -> bytes:
    """The bytes :func:`write_json` writes (sorted keys, indent 1, final newline)."""
    return (json.dumps(data, indent=1, sort_keys=True) + "\n").encode()


def write_json(path: Path | str, data: Any) -> Path:
    return atomic_write(path, json_bytes(data))


def encode_png(image: np.ndarray) -> bytes:
    """RGB uint8 HxWx3, or a single-channel uint8/uint16 map, as PNG bytes."""
    if image.ndim == 3:
        image = cv2.cvtColor(image, cv2.COLOR_RGB2BGR)
    ok, buf = cv2.imencode(".png", image)
    if not ok:
        raise ValueError("PNG encoding failed")
    return buf.tobytes()


def write_png(path: Path | str, image: np.ndarray) -> Path:
    return atomic_write(path, encode_png(image))


def read_rgb(path: Path | str) -> np.ndarray:
    """An image file as RGB uint8 HxWx3."""
    try:
        data = Path(path).read_bytes()
    except OSError:
        data = b""
    return decode_rgb(data, path)


def decode_rgb(data: bytes, path: Path | str) -> np.ndarray:
    """An image file's bytes (read from ``path``, which errors name) as RGB uint8 HxWx3."""
    image = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR) if data else None
    if image is None:
        raise FileNotFoundError(f"{path}: missing or not an image")
    return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)


def markdown_table(header: Sequence[str], rows: Sequence[Sequence]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


def read_back(path: str | Path, read: Callable[[Path], Any], fix: str) -> Any:
    """``read(path)`` of a file an earlier step wrote, or one line naming the file when it is damaged.

    A truncated or corrupt file makes its reader fail in the reader's own way (torch's zip reader, pickle,
    pandas, numpy); all of those become :class:`edd_sim.errors.DamagedFileError` with ``fix`` (what to do),
    so a resumed command says which file to set aside. A missing file and other OS errors pass unchanged.
    """
    path = Path(path)
    try:
        return read(path)
    except EddSimError:
        raise
    except (RuntimeError, EOFError, ValueError, KeyError, TypeError, pickle.UnpicklingError,
            zipfile.BadZipFile) as exc:
        raise damaged(path, exc, fix) from None

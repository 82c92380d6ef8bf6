"""What every writing command shares so that nothing is silent, mixed or exposed.

- :func:`output_lock`: one writer per output. An exclusive ``flock`` on
  ``OUT/.edd-sim.lock`` (a file output ``dets/x.npz`` locks ``dets/.x.npz.lock``); the
  OS drops it when the process dies, even on ``kill -9``. The holder writes its PID
  and command into the file, so a second writer is refused with a message naming it.
  A folder the call created is removed again when the work fails before writing
  anything into it. (``filelock`` truncates the lock file on every attempt, which
  would erase the holder's PID, so this uses ``fcntl`` directly.)
- :func:`sweep_temporaries`: removes the ``.tmp/`` folders that an interrupted
  :func:`edd_sim.io.atomic_path` left behind.
- :func:`clear_output`: empties an output folder for ``--overwrite``, refusing folders
  that do not hold what the command writes and folders another writer holds.
- :func:`check_name`: names that become part of a path (robot, collection, image
  ref) stay one plain path component.
- :func:`changes`: what differs between a recorded fingerprint and the current one.
- :func:`die_with_parent`: worker processes exit when their parent dies.
- :func:`interruptible`: Ctrl-C ends a command with one line saying how to resume
  (exit code 130).
- :func:`os_error_message`: a full disk, a quota, a read-only filesystem or a refused permission
  as one line naming the path, what happened and how to go on (the CLI prints it, exit 2).
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import os
import re
import shutil
import signal
import sys
import threading
from pathlib import Path

from edd_sim.io import TEMP_DIR
from edd_sim.errors import EddSimError

LOCK_NAME = ".edd-sim.lock"
ROBOT_NAME = re.compile(r"^[A-Za-z][A-Za-z0-9-]{0,63}$")  # no "_": IMAGE_ID is <Robot>_<Domain>_<ref>
COMPONENT = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._+-]{0,199}$")  # one plain path component


class GuardError(EddSimError):
    """A refused output (locked, not writable, holding something else) or an unsafe name."""


# ---------------------------------------------------------------- names
def check_name(value: str, what: str, *, pattern: re.Pattern = COMPONENT, allowed: str | None = None) -> str:
    """``value`` if it is a safe name for ``what`` (one path component, no ``..``), else GuardError."""
    if not isinstance(value, str) or not pattern.match(value) or ".." in value:
        raise GuardError(f"{what} {value!r}: {allowed or 'letters, digits, and . _ + - (one name, not a path)'}")
    return value


def check_robot(value: str, what: str = "--robot") -> str:
    return check_name(value, what, pattern=ROBOT_NAME,
                      allowed="expected a name of letters, digits and '-' starting with a letter, "
                      "e.g. Pepper (it becomes a folder and the first part of every IMAGE_ID)")


# ---------------------------------------------------------------- the lock
_HELD: dict[str, int] = {}  # lock file -> depth, for nested calls in one process (sequence -> generate)


def _holder(lock: Path) -> str:
    try:
        text = lock.read_text().strip()
    except OSError:
        text = ""
    pid, _, command = text.partition(" ")
    return f"PID {pid}, {command}" if pid.isdigit() else "PID unknown"


def check_output(folder: str | Path) -> None:
    """GuardError unless ``folder`` is a folder or can be made one (no part of it is a file); writes nothing."""
    _created_dirs(Path(folder))


def _created_dirs(folder: Path) -> list[Path]:
    """The missing ancestors of ``folder`` (itself included), outermost first; GuardError if one is a file."""
    missing = []
    for p in [folder, *folder.parents]:
        if p.exists():
            if not p.is_dir():
                what = "is a file" if p == folder else f"is inside {p}, which is a file"
                raise GuardError(f"{folder}: {what}, not a folder")
            break
        missing.append(p)
    return missing[::-1]


def _only_guard_files(folder: Path, lock: Path) -> bool:
    return all(p == lock or p.name == TEMP_DIR for p in folder.iterdir())


@contextlib.contextmanager
def output_lock(target: str | Path, command: str, file: bool = False):
    """Hold the exclusive lock of the output ``target`` (a folder, or with ``file`` a file) for the block.

    Creates the folder (or the file's folder) if needed and fails with a GuardError when
    it cannot be written or another process holds the lock. Sweeps stale temporaries
    when it takes the lock. Re-entrant within a process.
    """
    target = Path(target)
    folder = target.parent if file else target
    lock = folder / (f".{target.name}.lock" if file else LOCK_NAME)
    key = str(lock.resolve())
    if key in _HELD:
        _HELD[key] += 1
        try:
            yield lock
        finally:
            _HELD[key] -= 1
        return
    created = _created_dirs(folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o666)
    except OSError as exc:
        _remove_dirs(created)
        raise GuardError(os_error_message(OSError(exc.errno, exc.strerror), target)
                         or f"{target}: cannot write there ({exc.strerror})") from None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        os.close(fd)
        raise GuardError(f"{target} is being written by another process ({_holder(lock)}); wait for it to finish "
                         "or use another --out") from None
    os.ftruncate(fd, 0)
    os.write(fd, f"{os.getpid()} {command}\n".encode())
    _HELD[key] = 1
    failed = False
    prefix = target.name if file else None
    try:
        sweep_temporaries(folder, prefix)  # what a killed writer left
        yield lock
    except BaseException:
        failed = True
        raise
    finally:
        del _HELD[key]
        os.ftruncate(fd, 0)  # an idle lock file is empty: finished outputs are the same byte for byte
        if failed and created and not file and _only_guard_files(folder, lock):
            shutil.rmtree(folder, ignore_errors=True)  # nothing half-made: the folder was ours and holds nothing
            _remove_dirs(created[:-1])
        os.close(fd)


def _remove_dirs(dirs: list[Path]) -> None:
    for d in reversed(dirs):
        with contextlib.suppress(OSError):
            d.rmdir()  # only if empty


def _locked_elsewhere(lock: Path) -> bool:
    try:
        fd = os.open(lock, os.O_RDONLY)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        fcntl.flock(fd, fcntl.LOCK_UN)
        return False
    except BlockingIOError:
        return True
    finally:
        os.close(fd)


def _walk_own(root: Path):
    """(folder, subfolders, files) under ``root``, not entering folders with their own lock (another output)."""
    for folder, dirs, files in os.walk(root):
        dirs[:] = [d for d in dirs if not (Path(folder, d) / LOCK_NAME).exists()]
        yield Path(folder), dirs, files


def sweep_temporaries(root: str | Path, prefix: str | None = None) -> int:
    """Remove stale temporaries under ``root`` (call it holding ``root``'s lock); returns how many.

    ``prefix``: only ``root/.tmp/<prefix>.*`` (a file output sharing its folder with others).
    """
    root = Path(root)
    removed = 0
    if prefix is not None:
        tmp = root / TEMP_DIR
        for p in tmp.glob(f"{prefix}.*") if tmp.is_dir() else ():
            with contextlib.suppress(OSError):
                p.unlink()
                removed += 1
        return removed
    if not root.is_dir():
        return 0
    for folder, dirs, _ in _walk_own(root):
        if TEMP_DIR in dirs:
            removed += sum(1 for p in (folder / TEMP_DIR).rglob("*") if p.is_file())
            shutil.rmtree(folder / TEMP_DIR, ignore_errors=True)
            dirs.remove(TEMP_DIR)
    return removed


def clear_output(folder: str | Path, marker: str, what: str) -> None:
    """Remove everything in ``folder`` but its lock (``--overwrite``; call it holding the lock).

    Refused unless the folder holds ``marker`` (the file the command writes, so a
    mistyped ``--out`` of another folder is never wiped) or is empty, and while
    another process holds a lock on a folder inside it.
    """
    folder = Path(folder)
    entries = [p for p in folder.iterdir() if p.name != LOCK_NAME]
    if not entries:
        return
    if not (folder / marker).exists():
        raise GuardError(f"--overwrite {folder}: this folder is not {what} (no {marker}); not removing its "
                         "contents: remove it yourself or use another --out")
    for sub, _, files in os.walk(folder):
        if sub != str(folder) and LOCK_NAME in files and _locked_elsewhere(Path(sub) / LOCK_NAME):
            raise GuardError(f"--overwrite {folder}: {sub} is being written by another process "
                             f"({_holder(Path(sub) / LOCK_NAME)}); wait for it to finish")
    for p in entries:
        if p.is_dir() and not p.is_symlink():
            shutil.rmtree(p)
        else:
            p.unlink()


# ---------------------------------------------------------------- fingerprints
def file_identity(path: str | Path) -> dict:
    """Where a file is, its size and modification time: enough to notice it was replaced."""
    path = Path(path).resolve()
    st = path.stat()
    return {"path": str(path), "size": st.st_size, "mtime_ns": st.st_mtime_ns}


def changes(old: dict, new: dict, *, labels: dict[str, str] | None = None, opaque=()) -> list[str]:
    """``"<label>: <old> -> <new>"`` for every key whose value differs (keys of either side);
    ``"<label> changed"`` for the ``opaque`` keys (digests, file identities)."""
    labels = labels or {}
    out = []
    for key in list(old) + [k for k in new if k not in old]:
        a, b = old.get(key), new.get(key)
        if a != b:
            label = labels.get(key, key)
            out.append(f"{label} changed" if key in opaque else f"{label}: {_short(a)} -> {_short(b)}")
    return out


def _short(value) -> str:
    text = "(none)" if value is None else str(value)
    return text if len(text) <= 60 else text[:57] + "..."


# ---------------------------------------------------------------- processes
PR_SET_PDEATHSIG = 1


def die_with_parent(parent_pid: int) -> None:
    """Make this (child) process exit when ``parent_pid`` dies, on ``kill -9`` too.

    Linux: the kernel sends SIGKILL on the parent's death (prctl PR_SET_PDEATHSIG);
    elsewhere a daemon thread polls the parent. A parent already gone exits at once.
    """
    if sys.platform.startswith("linux"):
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
    else:
        def watch():
            while os.getppid() == parent_pid:
                threading.Event().wait(1.0)
            os._exit(1)

        threading.Thread(target=watch, daemon=True, name="parent-watch").start()
    if os.getppid() != parent_pid:
        os._exit(1)


@contextlib.contextmanager
def interruptible(resume: str):
    """Turn Ctrl-C into one line, ``interrupted; <resume>``, and exit code 130 (no traceback)."""
    try:
        yield
    except KeyboardInterrupt:
        print(f"\ninterrupted; {resume}", file=sys.stderr, flush=True)
        raise SystemExit(130) from None


_FULL = (errno.ENOSPC, errno.EDQUOT, errno.EFBIG)
_NOT_ALLOWED = (errno.EROFS, errno.EACCES, errno.EPERM)


def os_error_message(exc: OSError, out: str | os.PathLike | None = None) -> str | None:
    """One line for an operating-system error a user can act on (None for any other OSError).

    Every write goes through a temporary that is removed on failure (:func:`edd_sim.io.atomic_path`), so
    what is on disk is whole: after a full disk, the same command resumes where it stopped."""
    where = exc.filename or out or "the output folder"
    if exc.errno in _FULL:
        what = {errno.ENOSPC: "no space left on the device", errno.EDQUOT: "disk quota exceeded",
                errno.EFBIG: "file too large for this filesystem"}[exc.errno]
        return (f"{where}: {what}; nothing half-written is left: free space (or raise the quota), then run the "
                "same command again to resume")
    if exc.errno == errno.EROFS:
        return f"{where}: the filesystem is read-only; write to another folder (--out), or remount it read-write"
    if exc.errno in (errno.EACCES, errno.EPERM):
        return (f"{where}: permission denied; write to a folder you own (--out), or give yourself write "
                "permission on it")
    return None

"""The one base of every error a user can cause, and the one wording of "unknown X".

Every error class that means "this input, option or file is wrong" derives from
:class:`EddSimError`; the commands catch it (and ``OSError``) and print its message as one line
with exit code 2. Anything else that escapes a command is a bug and ends in a traceback.
"""

from __future__ import annotations

from collections.abc import Iterable


class EddSimError(ValueError):
    """A user's mistake: bad input, an option out of range, a file that is not what it should be.

    A ``ValueError`` so that callers written against the older per-module errors keep working.
    The message is one line that names the option or file and says what is allowed.
    """


class DamagedFileError(EddSimError):
    """A file a command reads back (a checkpoint, a table, a cache) is truncated or unreadable."""


def unknown(what: str, name: object, *, allowed: Iterable[object], hint: str = "") -> str:
    """The message for a name that is not one of ``allowed``.

    Args:
        what: What the name is meant to be (``"method"``, ``"domain"``, ``"--strategy"``).
        name: The name given.
        allowed: The names that would have been accepted, in the order to show them.
        hint: Text appended in parentheses (where the names come from, how to add one).

    Returns:
        ``unknown <what> '<name>'; allowed: a, b, c`` (and `` (<hint>)``).
    """
    text = f"unknown {what} {str(name)!r}; allowed: {', '.join(str(a) for a in allowed)}"
    return f"{text} ({hint})" if hint else text


def damaged(path: object, what: str, fix: str) -> DamagedFileError:
    """The error for a file that cannot be read back.

    Args:
        path: The damaged file.
        what: What went wrong reading it (the reader's own message, shortened to one line).
        fix: What the user can do (set the file aside, redo the step that wrote it).

    Returns:
        A :class:`DamagedFileError` whose message names the file, the problem and the fix.
    """
    first = " ".join(str(what).split())[:200]
    return DamagedFileError(f"{path}: damaged or truncated file ({first}); {fix}")


class MissingPackageError(EddSimError, ImportError, RuntimeError):
    """An optional package or weight file that a chosen feature needs is not installed.

    Also an ``ImportError`` and a ``RuntimeError``, the two kinds callers caught before."""


USER_ERRORS = (EddSimError, FileNotFoundError, NotADirectoryError, IsADirectoryError)
"""What the commands report in one line with exit code 2: user errors, and a path given that is missing or of
the wrong kind (the OS's message names it). Other OS errors go to :func:`edd_sim.guard.os_error_message`: a
full disk or a refused permission is one line too, anything else stays a traceback."""

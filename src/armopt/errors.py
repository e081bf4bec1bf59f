"""Exceptions that armopt raises for bad input, and how a bad value is shown in a message."""

import math
import reprlib

EXCERPT_CHARS = 60  # the most of a bad value an error message shows


class ArmoptError(Exception):
    """Base class of armopt's input errors."""


class UnreachableError(ArmoptError, ValueError):
    """A Cartesian point lies outside the arm's reachable annulus."""


class ProblemError(ArmoptError, ValueError):
    """A problem file is malformed; the message names the file and the key path."""


class BatchError(ArmoptError):
    """A batch cannot start: its output folder is locked by another batch, or its
    inputs are too many or none."""


_REPR = reprlib.Repr()
_REPR.maxlevel, _REPR.maxdict, _REPR.maxlist, _REPR.maxtuple = 2, 3, 4, 4
_REPR.maxstring, _REPR.maxother, _REPR.maxlong = 40, 40, 24


def excerpt(value) -> str:
    """A short, bounded ``repr`` of ``value`` for an error message: never the whole of
    a large or deeply nested value (whose full repr could take minutes and gigabytes)."""
    if isinstance(value, int) and not isinstance(value, bool) and value.bit_length() > 80:
        try:
            return f"an integer of {len(str(abs(value)))} digits"
        except ValueError:  # beyond Python's int-to-text limit (4300 digits)
            return f"an integer of about {int(math.log10(abs(value))) + 1} digits"
    try:
        text = _REPR.repr(value)
    except Exception:  # a repr that fails is no reason to lose the real message
        text = f"<{type(value).__name__}>"
    text = "".join(c if c.isprintable() else repr(c)[1:-1] for c in text)
    return text if len(text) <= EXCERPT_CHARS else text[: EXCERPT_CHARS - 3] + "..."


def display_path(path) -> str:
    """``path`` as text that prints on one line in any locale: control characters
    escaped, bytes that are not UTF-8 shown as ``\\xNN``."""
    text = str(path)
    try:
        text = text.encode("utf-8", "surrogateescape").decode("utf-8", "backslashreplace")
    except UnicodeEncodeError:  # a lone surrogate that no file system gave
        text = text.encode("utf-8", "backslashreplace").decode("utf-8")
    return "".join(c if c.isprintable() or c == " " else repr(c)[1:-1] for c in text)

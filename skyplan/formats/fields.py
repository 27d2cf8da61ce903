"""Shape checks shared by the artifact readers: every damaged file becomes one InputError.

A reader parses inside :func:`parsing`, which turns the ``KeyError``/``TypeError``/
``ValueError``/``AttributeError``/``IndexError`` of a wrongly shaped document into "malformed
WHAT (missing key 'x')" naming the file; :func:`vec` checks a coordinate's length.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

from skyplan.errors import InputError


def vec(value, n: int = 3, name: str = "position") -> tuple[float, ...]:
    """``value`` as a tuple of exactly ``n`` floats (ValueError otherwise)."""
    if isinstance(value, (str, bytes, dict)):
        raise TypeError(f"{name} must be a list of {n} numbers")
    seq = list(value)
    if len(seq) != n:
        raise ValueError(f"{name} has {len(seq)} numbers, expected {n}")
    return tuple(float(x) for x in seq)


def describe(err: BaseException) -> str:
    """A short reason for a parsing error (a missing key is named as such)."""
    if isinstance(err, KeyError):
        return f"missing key {err.args[0]!r}" if err.args else "missing key"
    if isinstance(err, AttributeError):
        return "an entry has the wrong type (expected an object)"
    errors = getattr(err, "errors", None)  # pydantic: the first problem, on one line
    if callable(errors):
        with contextlib.suppress(Exception):
            first = errors()[0]
            return f"{'.'.join(map(str, first['loc']))}: {first['msg']}"
    return " ".join(str(err).split()) or type(err).__name__


@contextlib.contextmanager
def parsing(what: str, where: str, fix: str) -> Iterator[None]:
    """Turn a shape error raised while reading ``what`` from ``where`` into an InputError."""
    try:
        yield
    except InputError:
        raise
    except (KeyError, TypeError, ValueError, AttributeError, IndexError) as err:
        raise InputError(f"malformed {what} ({describe(err)})", where, fix) from err

"""Checks of a value at an edge: a finite real number, one within a bound, an integer in a range.

Every layer validates what enters it (a message field, a wire field, a ROS argument, a command
line option, a geometry argument) by the same rules and in the same words; each check takes the
exception to raise, so each layer keeps its own error type (``MessageError``, a ``WireError``
factory, ``ValueError``, ``TypeError``). ``error`` is anything that turns the one-line text into
an exception: an exception class, or a function such as ``runtime.fields._field``. It imports
only the standard library, so every layer of ``anchorcov`` may import it.

The rules: a bool is never a number (a ``True`` radius is a bug, not 1 metre); an integer too
large for a float is "not finite"; NaN and ±inf are not finite. The checks run on every message
field, so an exact ``float`` (or ``int``) takes a shortcut past the abstract-class tests.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Callable

__all__ = [
    "Error",
    "bounded",
    "integer",
    "non_negative",
    "positive",
    "real",
]

Error = Callable[[str], BaseException]
"""Turns a one-line reason into the exception to raise: an exception class or a function."""

_INF = math.inf


def real(
    name: str,
    value: object,
    error: Error = ValueError,
    type_error: Error | None = None,
) -> float:
    """``value`` as a finite float.

    Raises ``type_error`` (default: ``error``) with ``"{name} must be a real number; got {type}"``
    unless ``value`` is a real number and not a bool, and ``error`` with ``"{name} must be finite;
    got {value!r}"`` for a NaN, an infinity or an integer beyond float range.
    """
    # Exact-type check first: the abstract-class checks below cost most of a message's time.
    if type(value) is float:
        x = value
    else:
        if isinstance(value, bool) or not isinstance(value, numbers.Real):
            raise (type_error or error)(f"{name} must be a real number; got {type(value).__name__}")
        try:
            x = float(value)
        except OverflowError:
            raise error(f"{name} must be finite; got an integer beyond range") from None
    if not math.isfinite(x):
        raise error(f"{name} must be finite; got {x!r}")
    return x


def positive(
    name: str, value: object, bound: float = _INF, bound_text: str = "", error: Error = ValueError
) -> float:
    """:func:`real` with ``0 < value <= bound``; ``bound_text`` names the bound in the error
    (e.g. ``"MAX_WEIGHT = 1e+12"``; default: the bound itself). Without a bound the error reads
    ``"{name} must be finite and > 0; got ..."``, with one ``"... must be finite, > 0 and <=
    {bound_text}; got ..."``."""
    x = real(name, value, error)
    if not 0.0 < x <= bound:
        raise error(_out_of_range(name, "> 0", bound, bound_text, x))
    return x


def non_negative(
    name: str, value: object, bound: float = _INF, bound_text: str = "", error: Error = ValueError
) -> float:
    """:func:`real` with ``0 <= value <= bound`` (words as in :func:`positive`, ``>= 0``)."""
    x = real(name, value, error)
    if not 0.0 <= x <= bound:
        raise error(_out_of_range(name, ">= 0", bound, bound_text, x))
    return x


def _out_of_range(name: str, lower: str, bound: float, bound_text: str, x: float) -> str:
    """The words of a range error: ``lower`` is ``"> 0"`` or ``">= 0"``, or ``""`` for ``|x|``."""
    upper = bound_text or f"{bound:g}"
    if not lower:
        return f"{name} must be finite with absolute value <= {upper}; got {x!r}"
    if bound == _INF:
        return f"{name} must be finite and {lower}; got {x!r}"
    return f"{name} must be finite, {lower} and <= {upper}; got {x!r}"


def bounded(
    name: str, value: object, bound: float, bound_text: str = "", error: Error = ValueError
) -> float:
    """:func:`real` with ``|value| <= bound``: ``"{name} must be finite with absolute value <=
    {bound_text}; got ..."``."""
    x = real(name, value, error)
    if not -bound <= x <= bound:
        raise error(_out_of_range(name, "", bound, bound_text, x))
    return x


def integer(
    name: str,
    value: object,
    low: int,
    high: int,
    error: Error = ValueError,
    range_text: str = "",
) -> int:
    """``value`` as an int with ``low <= value <= high``.

    Raises ``error`` with ``"{name} must be an integer; got {type}"`` unless ``value`` is an
    integral number and not a bool (NumPy integers are), and with ``"{name} must be in
    {range_text}; got {n}"`` out of range; ``range_text`` defaults to ``"[low, high]"`` (a
    message may say ``"[0, 2**32)"``).
    """
    if type(value) is int:
        n = value
    elif isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise error(f"{name} must be an integer; got {type(value).__name__}")
    else:
        n = int(value)
    if not low <= n <= high:
        raise error(f"{name} must be in {range_text or f'[{low}, {high}]'}; got {n}")
    return n

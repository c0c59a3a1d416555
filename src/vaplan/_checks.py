"""Argument checks shared by every layer: one message format, one place (scikit-learn style).

Each check returns the value converted to its plain Python type, or raises ``error`` (a
:class:`~vaplan.errors.VaplanError` subclass; :class:`~vaplan.errors.InputError` by default, which
also takes ``place=`` and ``source=``) with the message ``"<name> must be <constraint>, got
<value>"``, e.g. ``A_L must be an integer in [0, 7], got 9``. Booleans are never integers here, and
an integral float such as ``3.0`` is accepted as ``3`` (JSON numbers often arrive that way). The
value is echoed cut to 40 characters (:func:`short`): a 5,000-digit number is not echoed whole.

A check no helper covers raises through :func:`reject` (the same message, any constraint text).
An empty ``name`` gives ``"must be <constraint>, got <value>"``, for a message whose place already
names the argument (``--accuracy: must be a number in [0, 1], got 2``; an ``argparse`` type
function, whose error argparse prefixes with the option). ``error`` may also be a plain exception
class taking one message, such as :class:`argparse.ArgumentTypeError`.
"""

from __future__ import annotations

import difflib
import math
import numbers
from collections.abc import Iterable
from typing import Any, Literal, NoReturn, overload

from vaplan.errors import InputError

__all__ = [
    "check_int",
    "check_level",
    "check_number",
    "check_probability",
    "check_choice",
    "check_callable",
    "reject",
    "problem",
    "clamp_probability",
    "closest",
    "did_you_mean",
    "nearest",
    "short",
]


def short(value: Any, limit: int = 40) -> str:
    """``repr(value)`` cut to ``limit`` characters (a 5,000-digit number is not echoed whole)."""
    try:
        text = repr(value) if isinstance(value, str) else str(value)
    except ValueError:  # an int past Python's digit limit for str()
        return "an integer of more than 4300 digits"
    return text if len(text) <= limit else f"{text[:limit]}... ({len(text)} characters)"


def problem(name: str, constraint: str, shown: str) -> str:
    """The one message format: ``"<name> must be <constraint>, got <shown>"`` (no name: from
    ``"must be"`` on).

    >>> problem("trials", "an integer >= 1", "0"), problem("", "a port number", "'x'")
    ('trials must be an integer >= 1, got 0', "must be a port number, got 'x'")
    """
    return f"{name + ' ' if name else ''}must be {constraint}, got {shown}"


def _raise(
    error: type[Exception], message: str, place: str | None, source: str | None,
) -> NoReturn:
    if (place is not None or source is not None) and issubclass(error, InputError):
        raise error(message, source=source, place=place)
    raise error(message)


def reject(
    value: Any, name: str, constraint: str, *, shown: str | None = None,
    error: type[Exception] = InputError, place: str | None = None, source: str | None = None,
) -> NoReturn:
    """Raise ``error`` with the message ``"<name> must be <constraint>, got <value>"``.

    For a rule no other check here covers. ``shown`` replaces the echo of ``value`` when its text
    says less than a description (``"int"`` for a value that should be callable, ``"a file"``).

    >>> reject((3, 0), "box", "(x, y, w, h) with w, h > 0")
    Traceback (most recent call last):
    ...
    vaplan.errors.InputError: box must be (x, y, w, h) with w, h > 0, got (3, 0)
    """
    _raise(error, problem(name, constraint, short(value) if shown is None else shown), place, source)


def _range_text(low: float | None, high: float | None) -> str:
    if low is not None and high is not None:
        return f"in [{low}, {high}]"
    if low is not None:
        return f">= {low}"
    if high is not None:
        return f"<= {high}"
    return ""


@overload
def check_int(
    value: Any, name: str, *, low: int | None = ..., high: int | None = ...,
    allow_none: Literal[False] = ..., error: type[Exception] = ..., place: str | None = ...,
    source: str | None = ...,
) -> int: ...


@overload
def check_int(
    value: Any, name: str, *, low: int | None = ..., high: int | None = ..., allow_none: bool,
    error: type[Exception] = ..., place: str | None = ..., source: str | None = ...,
) -> int | None: ...


def check_int(
    value: Any,
    name: str,
    *,
    low: int | None = None,
    high: int | None = None,
    allow_none: bool = False,
    error: type[Exception] = InputError,
    place: str | None = None,
    source: str | None = None,
) -> int | None:
    """An integer in ``[low, high]`` (either bound optional); ``None`` passes if ``allow_none``.

    Examples
    --------
    >>> from vaplan._checks import check_int
    >>> check_int(3.0, "trials", low=1)
    3
    >>> check_int(True, "trials", low=1)
    Traceback (most recent call last):
    ...
    vaplan.errors.InputError: trials must be an integer >= 1, got True
    """
    if value is None and allow_none:
        return None
    constraint = " ".join(filter(None, ["an integer", _range_text(low, high)]))
    if allow_none:
        constraint += " or None"
    ok = False
    if isinstance(value, numbers.Integral) and not isinstance(value, bool):
        ivalue, ok = int(value), True
    elif isinstance(value, float) and math.isfinite(value) and value.is_integer():
        ivalue, ok = int(value), True
    if ok and (low is None or ivalue >= low) and (high is None or ivalue <= high):
        return ivalue
    reject(value, name, constraint, error=error, place=place, source=source)


def check_level(
    value: Any, maximum: int, *, name: str = "level", error: type[Exception] = InputError,
    place: str | None = None, source: str | None = None,
) -> int:
    """An autonomy level (or A_L) in ``[0, maximum]``."""
    return check_int(value, name, low=0, high=maximum, error=error, place=place, source=source)


def check_number(
    value: Any,
    name: str,
    *,
    low: float | None = None,
    high: float | None = None,
    low_open: bool = False,
    high_open: bool = False,
    error: type[Exception] = InputError,
    place: str | None = None,
    source: str | None = None,
) -> float:
    """A finite real number in the given range (``low_open``: ``value > low``; ``high_open``:
    ``value < high``).

    >>> check_number(0.25, "test_fraction", low=0, high=1, high_open=True)
    0.25
    >>> check_number(1, "test_fraction", low=0, high=1, high_open=True)
    Traceback (most recent call last):
    ...
    vaplan.errors.InputError: test_fraction must be a number in [0, 1), got 1
    """
    if low is not None and high is not None:
        constraint = f"in {'(' if low_open else '['}{low:g}, {high:g}{')' if high_open else ']'}"
    elif low is not None:
        constraint = f"{'>' if low_open else '>='} {low:g}"
    elif high is not None:
        constraint = f"{'<' if high_open else '<='} {high:g}"
    else:
        constraint = "finite"
    constraint = "a number" + (f" {constraint}" if constraint != "finite" else " (finite)")
    if isinstance(value, numbers.Real) and not isinstance(value, bool):
        x = float(value)
        if (math.isfinite(x) and (low is None or (x > low if low_open else x >= low))
                and (high is None or (x < high if high_open else x <= high))):
            return x
    reject(value, name, constraint, error=error, place=place, source=source)


def check_probability(
    value: Any, name: str, *, zero: bool = False, error: type[Exception] = InputError,
    place: str | None = None, source: str | None = None,
) -> float:
    """A probability in ``(0, 1]`` (``[0, 1]`` with ``zero=True``)."""
    return check_number(value, name, low=0.0, high=1.0, low_open=not zero, error=error, place=place,
                        source=source)


def clamp_probability(p: float) -> float:
    """``p`` clipped into [0, 1] (a probability summed in floating point may land at
    ``1.0000000000000004``); NaN stays NaN, so a bug still shows.

    >>> clamp_probability(1.0000000000000004), clamp_probability(-1e-17), clamp_probability(0.25)
    (1.0, 0.0, 0.25)
    """
    p = float(p)
    return 1.0 if p > 1.0 else 0.0 if p < 0.0 else p


def closest(word: str, choices: Iterable[str], *, cutoff: float = 0.6) -> str | None:
    """The choice nearest to ``word``, ignoring case, or ``None``.

    A choice equal to ``word`` but for case wins (``s`` -> ``S``); otherwise the closest by
    :func:`difflib.get_close_matches` on the case-folded texts (``manaul`` -> ``manual``).

    >>> closest("s", ["S", "G"]), closest("Manaul", ["autonomous", "manual"]), closest("xyz", ["a"])
    ('S', 'manual', None)
    """
    options = [str(c) for c in choices]
    w = str(word).casefold()
    folded: dict[str, str] = {}
    for c in options:
        folded.setdefault(c.casefold(), c)
    if w in folded:
        return folded[w]
    close = difflib.get_close_matches(w, list(folded), n=1, cutoff=cutoff)
    return folded[close[0]] if close else None


def did_you_mean(word: str, choices: Iterable[str]) -> str:
    """``"; did you mean 'x'?"`` for the closest choice (:func:`closest`), or ``""`` (the task
    files' and trial logs' form)."""
    close = closest(word, choices)
    return f"; did you mean {close!r}?" if close is not None else ""


def nearest(word: str, choices: Iterable[str]) -> str:
    """``" (did you mean 'x'?)"`` for the closest choice (:func:`closest`), or ``""``."""
    close = closest(word, choices)
    return f" (did you mean {close!r}?)" if close is not None else ""


def check_choice(
    value: Any, name: str, choices: Iterable[str], *, error: type[Exception] = InputError,
    place: str | None = None, source: str | None = None,
) -> str:
    """One of ``choices``; the error suggests the nearest and lists them."""
    options = list(choices)
    if isinstance(value, str) and value in options:
        return value
    reject(value, name, f"one of {', '.join(map(repr, options))}",
           shown=short(value) + nearest(str(value), options), error=error, place=place, source=source)


def check_callable(
    value: Any, name: str, *, error: type[Exception] = InputError, place: str | None = None,
    source: str | None = None,
) -> Any:
    """A callable (a module, a callback); the error names the type it got.

    >>> check_callable(print, "module") is print
    True
    >>> check_callable(3, "the manual module of 'P1'")
    Traceback (most recent call last):
    ...
    vaplan.errors.InputError: the manual module of 'P1' must be callable, got int
    """
    if callable(value):
        return value
    reject(value, name, "callable", shown=type(value).__name__, error=error, place=place, source=source)

"""Words for text output: values without Python reprs, counts that agree with their nouns (the
command line and the console's run log share them)."""

from __future__ import annotations

from typing import Any

__all__ = ["plain", "plural"]


def plain(value: Any) -> str:
    """A value for text output, never a Python repr: a list is comma-separated (``-`` when empty),
    a mapping ``key value`` pairs, None ``-``, a float ``.4g``."""
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:.4g}"
    if isinstance(value, dict):
        return ", ".join(f"{k} {plain(v)}" for k, v in value.items()) or "-"
    if isinstance(value, list | tuple | set | frozenset):
        return ", ".join(plain(v) for v in value) or "-"
    return str(value)


def plural(n: int, noun: str, many: str | None = None) -> str:
    """``"1 trial"``, ``"2 trials"``: a count with its noun in agreement (``many``: an irregular plural)."""
    return f"{n} {noun if n == 1 else (many or noun + 's')}"

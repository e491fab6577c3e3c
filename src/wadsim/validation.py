"""One-line validation of scene values: name, allowed range, and what was given."""

from __future__ import annotations

import difflib
import math
from dataclasses import dataclass
from typing import Any

from .errors import InputError


def check_range(name: str, value: Any, lo: float, hi: float, *, lo_open: bool = False,
                hi_open: bool = False, unit: str = "") -> float:
    """``value`` as a float if lo ≤ value ≤ hi (lo < value with ``lo_open``, value < hi
    with ``hi_open``), else raise."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise InputError(f"{name} must be a number, got {value!r}")
    value = float(value)
    below = value <= lo if lo_open else value < lo
    above = value >= hi if hi_open else value > hi
    if not math.isfinite(value) or below or above:
        bracket, close = "(" if lo_open else "[", ")" if hi_open else "]"
        raise InputError(f"{name} must be in {bracket}{lo:g}, {hi:g}{close}{unit}, "
                         f"got {value:g}")
    return value


def check_int(name: str, value: Any, lo: int, hi: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
        raise InputError(f"{name} must be an integer in [{lo}, {hi}], got {value!r}")
    return value


@dataclass(frozen=True)
class Range:
    """The allowed values of one key, declared once: the check that enforces them and the
    text the key table prints (docs/keys.md) both come from here."""

    lo: float
    hi: float
    lo_open: bool = False
    hi_open: bool = False
    unit: str = ""
    integer: bool = False

    def check(self, name: str, value: Any):
        if self.integer:
            return check_int(name, value, int(self.lo), int(self.hi))
        return check_range(name, value, self.lo, self.hi, lo_open=self.lo_open,
                           hi_open=self.hi_open, unit=self.unit)

    def text(self) -> str:
        if self.integer:
            return f"integer in [{_number(self.lo)}, {_number(self.hi)}]"
        return (f"{'(' if self.lo_open else '['}{_number(self.lo)}, {_number(self.hi)}"
                f"{')' if self.hi_open else ']'}{self.unit}")


def _number(value: float) -> str:
    """A bound as people write it: 1e6 rather than 1e+06 or 1000000."""
    if value != 0 and not 1e-2 <= abs(value) < 1e4:
        mantissa, exponent = f"{value:e}".split("e")
        return f"{mantissa.rstrip('0').rstrip('.')}e{int(exponent)}"
    return f"{value:g}"


def check_ranges(obj, ranges: dict[str, Range]) -> None:
    """Check every key of ``ranges`` on the frozen dataclass ``obj`` (a key left unset,
    None, is not checked) and store the checked value (a float for a real range)."""
    for name, allowed in ranges.items():
        value = getattr(obj, name)
        if value is not None:
            object.__setattr__(obj, name, allowed.check(name, value))


def check_choice(name: str, value: Any, choices: tuple[str, ...]) -> str:
    if value not in choices:
        raise InputError(f"{name} must be one of {', '.join(map(repr, choices))}, got {value!r}")
    return value


def reject_unknown(kind: str, given, known, listed_in: str | None = None) -> None:
    """Raise for keys not in ``known``: the closest known keys as suggestions, and where
    the whole list is (``listed_in``) rather than fifty names on one line."""
    unknown = sorted(set(given) - set(known))
    if unknown:
        key = unknown[0]
        close = difflib.get_close_matches(key, sorted(known), n=3, cutoff=0.6)
        # Beside the best, only names as close as a typo (not every *_length).
        close = close[:1] + [c for c in close[1:]
                             if difflib.SequenceMatcher(None, key, c).ratio() >= 0.8]
        hint = f" (did you mean {' or '.join(map(repr, close))}?)" if close else ""
        where = f"every key is in {listed_in}" if listed_in \
            else f"known: {', '.join(sorted(known))}"
        raise InputError(f"unknown {kind} {key!r}{hint}; {where}")

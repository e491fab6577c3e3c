"""One-line validation of scene values: name, allowed range, and what was given."""

from __future__ import annotations

import difflib
import math
from dataclasses import dataclass
from typing import Any

from .errors import InputError


def check_range(name: str, value: Any, lo: float, hi: float, *, lo_open: bool = False,
                hi_open: bool = False, unit: str = "", or_zero: bool = False) -> float:
    """``value`` as a float if lo ≤ value ≤ hi (lo < value with ``lo_open``, value < hi
    with ``hi_open``), or 0 with ``or_zero``, else raise."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise InputError(f"{name} must be a number, got {value!r}")
    value = float(value)
    if or_zero and value == 0:
        return 0.0
    below = value <= lo if lo_open else value < lo
    above = value >= hi if hi_open else value > hi
    if not math.isfinite(value) or below or above:
        bracket, close = "(" if lo_open else "[", ")" if hi_open else "]"
        raise InputError(f"{name} must be {'0 or ' if or_zero else ''}in {bracket}{lo:g}, "
                         f"{hi:g}{close}{unit}, got {value:g}")
    return value


def check_int(name: str, value: Any, lo: int, hi: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
        raise InputError(f"{name} must be an integer in [{lo}, {hi}], got {value!r}")
    return value


@dataclass(frozen=True)
class Of:
    """A bound that follows another key: ``factor`` times its value (``otherwise`` where
    that key is unset), e.g. ``Of("bead_spacing", 2.0)`` for 2·b."""

    key: str
    factor: float = 1.0
    otherwise: float | None = None

    def value(self, values: dict[str, Any]) -> float:
        given = values.get(self.key)
        if given is None:
            if self.otherwise is None:
                raise ValueError(f"the bound {self.text()} needs {self.key}")
            return self.otherwise
        return self.factor * float(given)

    def text(self) -> str:
        if self.factor == 1.0:
            return self.key
        if self.factor < 1.0 and float(1.0 / self.factor).is_integer():
            return f"{self.key}/{int(1.0 / self.factor)}"
        return f"{_number(self.factor)}·{self.key}"


Bound = float | Of


@dataclass(frozen=True)
class Range:
    """The allowed values of one key, declared once: the check that enforces them and the
    text the key table prints (docs/keys.md) both come from here. A bound may follow
    another key (:class:`Of`); ``or_zero`` also allows 0 (off) below the interval."""

    lo: Bound
    hi: Bound
    lo_open: bool = False
    hi_open: bool = False
    unit: str = ""
    integer: bool = False
    or_zero: bool = False

    @property
    def dependent(self) -> bool:
        return isinstance(self.lo, Of) or isinstance(self.hi, Of)

    def bounds(self, values: dict[str, Any] | None = None) -> tuple[float, float]:
        """(lo, hi) with the bounds that follow other keys read from ``values``."""
        def resolve(bound: Bound) -> float:
            return bound.value(values or {}) if isinstance(bound, Of) else bound
        return resolve(self.lo), resolve(self.hi)

    def check(self, name: str, value: Any, values: dict[str, Any] | None = None):
        """``value`` checked (a float for a real range, an int for an integer one);
        ``values``: the other keys the bounds follow."""
        lo, hi = self.bounds(values)
        if self.integer:
            return check_int(name, value, int(lo), int(hi))
        unit = self.unit + (f", i.e. {self.text(unit=False)}" if self.dependent else "")
        return check_range(name, value, lo, hi, lo_open=self.lo_open, hi_open=self.hi_open,
                           unit=unit, or_zero=self.or_zero)

    def text(self, unit: bool = True) -> str:
        def bound(b: Bound) -> str:
            return b.text() if isinstance(b, Of) else _number(b)
        if self.integer:
            return f"integer in [{bound(self.lo)}, {bound(self.hi)}]"
        interval = (f"{'(' if self.lo_open else '['}{bound(self.lo)}, {bound(self.hi)}"
                    f"{')' if self.hi_open else ']'}{self.unit if unit else ''}")
        return f"0 or {interval}" if self.or_zero else interval


def _number(value: float) -> str:
    """A bound as people write it: 1e6 rather than 1e+06 or 1000000."""
    if value != 0 and not 1e-2 <= abs(value) < 1e4:
        mantissa, exponent = f"{value:e}".split("e")
        return f"{mantissa.rstrip('0').rstrip('.')}e{int(exponent)}"
    return f"{value:g}"


def check_ranges(obj, ranges: dict[str, Range]) -> None:
    """Check every key of ``ranges`` on the frozen dataclass ``obj`` (a key left unset,
    None, is not checked) and store the checked value (a float for a real range); a
    bound that follows another key reads it from ``obj``."""
    for name, allowed in ranges.items():
        value = getattr(obj, name)
        if value is not None:
            object.__setattr__(obj, name, allowed.check(name, value, vars(obj)))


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

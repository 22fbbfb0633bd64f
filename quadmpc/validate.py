"""The one check every validated parameter of the project starts from."""

from __future__ import annotations

import math
import numbers

import numpy as np

from quadmpc.errors import ConfigError


def finite_float(value: object) -> float | None:
    """``value`` as a finite Python float (:func:`as_float`) if it is a real number by value,
    else None: a bool, a string, NaN, an infinity, an integer too large for a float (10**400)."""
    if not is_real(value):
        return None
    try:
        v = as_float(value)  # type: ignore[arg-type]
    except OverflowError:  # an int too large for a float
        return None
    return v if math.isfinite(v) else None


def finite_number(
    name: str, value: object, unit: str = "", *, owner: str | None = None, index: str = ""
) -> float:
    """``value`` as a float if it is a finite real number, else a ConfigError naming ``name``.

    Bools and strings are refused (TOML ``"2"`` is not the number 2), so are NaN, infinities and
    integers too large for a float. ``unit`` (e.g. ``"N"``) is shown in the message. ``owner``
    and ``index``: the error's field is ``name`` of the settings table ``owner`` (its entry
    ``index``, e.g. ``"[2]"``), as :class:`ConfigError` carries it.
    """
    v = finite_float(value)
    if v is None:
        where = "must be a finite number" + (f" [{unit}]" if unit else "")
        raise ConfigError(
            f"{where}, got {value!r}", field=name, owner=owner, index=index, value=value
        )
    return v


def is_real(value: object) -> bool:
    """Whether ``value`` is a real number by value: Python's int and float and numpy's integer
    and floating scalars (every ``numbers.Real``), not a bool (Python's or numpy's)."""
    t = type(value)
    if t is float or t is int:
        return True
    return isinstance(value, numbers.Real) and not isinstance(value, bool | np.bool_)


def as_float(value: numbers.Real) -> float:
    """A real number as a Python float, by the value it shows: a numpy float of lower precision
    by its shortest decimal (``np.float32(0.05)`` is 0.05, not 0.0500000007, which no step of
    1 ms divides), any other number by ``float``."""
    if isinstance(value, np.floating) and not isinstance(value, np.float64):
        return float(str(value))
    return float(value)


def whole_number(
    name: str, value: object, lo: int | None = None, *, owner: str | None = None
) -> int:
    """``value`` as an int if it is an integer by value (an int, a numpy integer, or a real
    number equal to one, 40.0), and ``>= lo`` when given; else a ConfigError naming ``name``
    (of the settings table ``owner``, as :class:`ConfigError` carries it)."""
    if is_real(value) and isinstance(value, numbers.Integral):
        v = int(value)
    elif is_real(value) and float(value).is_integer():  # type: ignore[arg-type]  # not inf, NaN
        v = int(value)  # type: ignore[call-overload]
    else:
        raise ConfigError(
            f"must be an integer, got {value!r}", field=name, owner=owner, value=value
        )
    if lo is not None and v < lo:
        raise ConfigError(
            f"must be >= {lo}, got {v}", field=name, owner=owner, value=v, allowed=f">= {lo}"
        )
    return v

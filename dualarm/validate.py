"""Input validation shared by parameters, scenarios, controller settings and the impact.

Every failure is a ``ValueError`` whose message starts with the field's name, then says
what was expected and what was given.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

#: Longest rendering of a given value in a message (a 3000-element list is cut short).
SHOW_MAX = 60
_REAL = (int, float, np.integer, np.floating)


def show(value: Any) -> str:
    """``repr(value)`` for a message: short, one line, safe for any value.

    Parameters
    ----------
    value : Any
        What was given.

    Returns
    -------
    str
        The repr, cut to :data:`SHOW_MAX` characters; a huge integer as its digit count.
    """
    if isinstance(value, int) and not isinstance(value, bool) and value.bit_length() > 64:
        return f"an integer of {int(math.log10(abs(value))) + 1} digits"
    try:
        text = repr(value)
    except Exception:  # a repr that fails is no reason to lose the message
        text = f"<{type(value).__name__}>"
    text = " ".join(text.split())
    return text if len(text) <= SHOW_MAX else text[: SHOW_MAX - 3] + "..."


def _real(name: str, value: Any) -> float:
    """``float(value)`` of a real number that is not a bool, else a ``ValueError``."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, _REAL):
        what = "a boolean" if isinstance(value, (bool, np.bool_)) else type(value).__name__
        raise ValueError(f"{name}: expected a number, got {show(value)} ({what})")
    try:
        return float(value)
    except OverflowError:
        raise ValueError(
            f"{name}: must be finite, got {show(value)} (too large for a float)"
        ) from None


def number(name: str, value: Any, minimum: float | None = None, strict: bool = True) -> float:
    """A finite real number (not a bool), optionally bounded below.

    Parameters
    ----------
    name : str
        Field name for the message.
    value : Any
        What was given.
    minimum : float, optional
        Lower bound; ``None`` for none.
    strict : bool
        ``value > minimum`` when true, ``value >= minimum`` otherwise.

    Returns
    -------
    float
    """
    value = _real(name, value)
    if not math.isfinite(value):
        raise ValueError(f"{name}: must be finite, got {value!r}")
    if minimum is not None and (value <= minimum if strict else value < minimum):
        op = ">" if strict else ">="
        raise ValueError(f"{name}: must be a finite number {op} {minimum:g}, got {value!r}")
    return value


def _as_float_array(name: str, value: Any, shape: tuple[int, ...]) -> np.ndarray:
    """``value`` as a new float64 array, each element checked to be a real number."""
    if isinstance(value, np.ndarray) and value.dtype.kind in "iuf":
        return value.astype(float)  # a copy
    if isinstance(value, np.ndarray) and value.dtype.kind != "O":
        raise ValueError(
            f"{name}: expected real numbers of shape {shape}, got an array of {value.dtype}"
        )
    if isinstance(value, (str, bytes, dict)):
        raise ValueError(f"{name}: expected numbers of shape {shape}, got {show(value)}")
    try:
        obj = np.array(value, dtype=object)
    except (TypeError, ValueError, RecursionError):
        raise ValueError(f"{name}: expected numbers of shape {shape}, got {show(value)}") from None
    if obj.shape != shape:
        raise ValueError(f"{name}: expected shape {shape}, got {obj.shape}")
    arr = np.empty(shape)
    for idx, v in np.ndenumerate(obj):
        where = idx[0] if len(idx) == 1 else idx
        arr[idx] = _real(f"{name}: element {where}", v)
    return arr


def array(name: str, value: Any, shape: tuple[int, ...], readonly: bool = False) -> np.ndarray:
    """A finite float64 array of exactly ``shape``, of real numbers (not bools, not
    complex, not strings).

    Parameters
    ----------
    name : str
        Field name for the message.
    value : Any
        What was given (an array, a list, nested lists).
    shape : tuple of int
        The required shape.
    readonly : bool
        Return a read-only array (for frozen dataclasses).

    Returns
    -------
    ndarray
        A new array (never a view of ``value``).
    """
    arr = _as_float_array(name, value, shape)
    if arr.shape != shape:
        raise ValueError(f"{name}: expected shape {shape}, got {arr.shape}")
    bad = np.argwhere(~np.isfinite(arr))
    if bad.size:
        idx = tuple(int(i) for i in bad[0])
        where = idx[0] if len(idx) == 1 else idx
        raise ValueError(f"{name}: element {where} is {arr[idx]}")
    if readonly:
        arr.setflags(write=False)
    return arr


def table(where: str, data: Any, known: list[str] | tuple[str, ...]) -> dict[str, Any]:
    """A TOML table (dict) whose keys are all in ``known``.

    Parameters
    ----------
    where : str
        Name of the table, prefixed to the key in the message (``params``, ``controller``).
    data : Any
        What was given.
    known : sequence of str
        The keys the table may hold.

    Returns
    -------
    dict
        ``data`` itself.
    """
    if not isinstance(data, dict):
        raise ValueError(f"{where}: expected a table, got {show(data)}")
    unknown = sorted(set(data) - set(known))
    if unknown:
        raise ValueError(f"{where}.{unknown[0]}: unknown key (known: {', '.join(known)})")
    return data

"""Argument validators shared by the engine modules (and by the parsers beside the engine:
:mod:`app.osm`, :mod:`app.scenarios`, :mod:`app.observations.forgetting`).

Every validator raises ``ValueError`` with a message that starts with the argument's name, and
returns the value converted (a Python scalar, or a new array the caller may keep).  Where the
engine's functions have always accepted slightly different inputs, a keyword-only option says
so at the call site.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np
import numpy.typing as npt

__all__ = [
    "broadcast",
    "index_array",
    "integer",
    "positive_float",
    "real_array",
    "real_number",
]

FloatArray = npt.NDArray[np.float64]
IndexArray = npt.NDArray[np.intp]


def _at(arr: npt.NDArray[np.generic], flat: int) -> str:
    """Subscript of element ``flat`` of `arr` for a message: ``[i]``, ``[i, j]``, or ``""``."""
    if arr.ndim == 0:
        return ""
    return "[" + ", ".join(str(int(i)) for i in np.unravel_index(flat, arr.shape)) + "]"


def _first_bad(
    arr: npt.NDArray[np.generic], bad: npt.NDArray[np.bool_], message: str, name: str
) -> None:
    """Raise ``message`` with the first element of `arr` where `bad` holds, if any."""
    where = np.flatnonzero(bad)
    if where.size:
        k = int(where[0])
        raise ValueError(f"{message}, got {name}{_at(arr, k)} = {arr.flat[k]}")


def _check_shape(
    arr: npt.NDArray[np.generic], name: str, ndim: int | None, shape: tuple[int, ...] | None
) -> None:
    if shape is not None:
        if arr.shape != shape:
            raise ValueError(f"{name} must have shape {shape}, got {arr.shape}")
    elif ndim is not None and arr.ndim != ndim:
        dims = {1: "one", 2: "two"}.get(ndim, str(ndim))
        raise ValueError(f"{name} must be {dims}-dimensional, got shape {arr.shape}")


def integer(value: object, name: str, *, low: int = 0, allow_numpy: bool = True) -> int:
    """An integer ``>= low`` (not a bool), as ``int``.

    ``allow_numpy=False`` accepts only Python ``int``, not NumPy integer scalars.
    """
    types = (int, np.integer) if allow_numpy else (int,)
    if isinstance(value, bool) or not isinstance(value, types):
        kind = "an integer" if allow_numpy else "a Python int"
        raise ValueError(f"{name} must be {kind}, got {value!r}")
    if value < low:
        raise ValueError(f"{name} must be >= {low}, got {value}")
    return int(value)


def real_number(value: object, name: str) -> float:
    """A real number (int or float, Python or NumPy; not a bool, not complex), as ``float``."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name} must be a real number, got {value!r}")
    return float(value)


def positive_float(value: object, name: str) -> float:
    """A finite real number ``> 0``, as ``float``."""
    out = real_number(value, name)
    if not math.isfinite(out) or out <= 0.0:
        raise ValueError(f"{name} must be finite and > 0, got {value!r}")
    return out


def real_array(
    values: npt.ArrayLike,
    name: str,
    *,
    ndim: int | None = 1,
    shape: tuple[int, ...] | None = None,
    allow_scalar: bool = False,
    coerce: bool = False,
    integral: bool = False,
    positive: bool = False,
    nonnegative: bool = False,
) -> FloatArray:
    """A finite float64 array, as a new array.

    Parameters
    ----------
    values : array_like
        The argument.
    name : str
        Its name, for messages.
    ndim : int or None, default 1
        Required number of dimensions; None accepts any.
    shape : tuple of int, optional
        Required shape; replaces `ndim`.
    allow_scalar : bool, default False
        Treat a scalar as an array of length 1.
    coerce : bool, default False
        Convert whatever NumPy can cast to float64 (booleans, numeric strings); by default
        only integer and floating dtypes are accepted.
    integral : bool, default False
        Require every element to be a whole number.
    positive, nonnegative : bool, default False
        Require every element to be ``> 0``, or ``>= 0``.
    """
    if coerce:
        out = np.array(values, dtype=np.float64)
    else:
        arr = np.asarray(values)
        if arr.dtype == np.bool_ or not (
            np.issubdtype(arr.dtype, np.integer) or np.issubdtype(arr.dtype, np.floating)
        ):
            raise ValueError(f"{name} must be a real-valued array, got dtype {arr.dtype}")
        out = arr.astype(np.float64)
    if allow_scalar:
        out = np.atleast_1d(out)
    _check_shape(out, name, ndim, shape)
    _first_bad(out, ~np.isfinite(out), f"{name} must be finite (no NaN or inf)", name)
    if integral:
        _first_bad(out, out != np.round(out), f"{name} must hold whole numbers", name)
    if positive or nonnegative:
        bound = "> 0" if positive else ">= 0"
        _first_bad(out, out <= 0.0 if positive else out < 0.0, f"{name} must be {bound}", name)
    return out


def index_array(
    values: npt.ArrayLike,
    name: str,
    *,
    low: int = 0,
    high: int,
    ndim: int = 1,
    allow_scalar: bool = False,
    allow_integral_floats: bool = False,
) -> IndexArray:
    """An array of integer indices in ``[low, high)``, as a new intp array.

    Empty input is accepted whatever its dtype.

    Parameters
    ----------
    values : array_like
        The argument.
    name : str
        Its name, for messages.
    low, high : int
        Allowed range, ``low <= index < high``.
    ndim : int, default 1
        Required number of dimensions.
    allow_scalar : bool, default False
        Treat a scalar as an array of length 1.
    allow_integral_floats : bool, default False
        Also accept finite floats with integer values.
    """
    arr = np.asarray(values)
    if allow_scalar:
        arr = np.atleast_1d(arr)
    _check_shape(arr, name, ndim, None)
    if arr.size == 0:
        return np.zeros(arr.shape, dtype=np.intp)
    if allow_integral_floats and np.issubdtype(arr.dtype, np.floating):
        whole = np.isfinite(arr) & (arr == np.round(arr))
        _first_bad(arr, ~whole, f"{name} must hold integer indices", name)
    elif arr.dtype == np.bool_ or not np.issubdtype(arr.dtype, np.integer):
        raise ValueError(f"{name} must hold integer indices, got dtype {arr.dtype}")
    _first_bad(arr, (arr < low) | (arr >= high), f"{name} must lie in [{low}, {high})", name)
    return arr.astype(np.intp)


def broadcast(arrays: Mapping[str, FloatArray]) -> tuple[FloatArray, ...]:
    """The named arrays broadcast against each other, as by ``np.broadcast_arrays``.

    Raises ``ValueError`` naming every argument and its shape if they do not broadcast.
    """
    try:
        return tuple(np.broadcast_arrays(*arrays.values()))
    except ValueError as exc:
        names = list(arrays)
        listed = ", ".join(names[:-1]) + " and " + names[-1] if len(names) > 1 else names[0]
        shapes = ", ".join(f"{k}{v.shape}" for k, v in arrays.items())
        raise ValueError(f"{listed} do not broadcast: {shapes}") from exc

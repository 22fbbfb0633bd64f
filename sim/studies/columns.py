"""How a run's row becomes table columns: factor values laid out as columns (a list of numbers
spread over ``path[i]``), and the Arrow type of each metric and factor column, so that every part
of a study's table has one schema (:mod:`quadmpc.sim.studies.store`)."""

from __future__ import annotations

import json
from typing import Any

import pyarrow as pa


def factor_columns(factors: dict[str, Any]) -> dict[str, Any]:
    """Factor values as table columns (lists of numbers spread over ``path[i]``)."""
    out: dict[str, Any] = {}
    for k, v in factors.items():
        if isinstance(v, list) and v and all(isinstance(x, int | float) for x in v):
            out.update({f"{k}[{i}]": x for i, x in enumerate(v)})
        elif isinstance(v, list | dict):
            out[k] = json.dumps(v)
        else:
            out[k] = v
    return out


def _json(values: list[Any]) -> pa.Array:
    return pa.array([None if v is None else json.dumps(v) for v in values], pa.string())


def _column(values: list[Any], kind: pa.DataType | None = None) -> pa.Array:
    """``values`` as an Arrow array of type ``kind`` (None: inferred); values of mixed types
    (e.g. a choice of str and numbers) as JSON text."""
    if kind is not None and kind != pa.null():
        if kind == pa.string() and any(v is not None and not isinstance(v, str) for v in values):
            return _json(values)
        try:
            return pa.array(values, kind)
        except (pa.ArrowInvalid, pa.ArrowTypeError, OverflowError):
            pass
    try:
        return pa.array(values)
    except (pa.ArrowInvalid, pa.ArrowTypeError):
        return _json(values)


_ARROW = {float: pa.float64(), int: pa.int64(), bool: pa.bool_(), str: pa.string()}


def arrow_type(hint: Any) -> pa.DataType:
    """The Arrow type of a metric column declared with Python type ``hint``
    (:func:`quadmpc.sim.run.metrics.metric_types`): ``float``, ``int``, ``bool``, ``str``; a
    ``list`` (``steps``) is JSON text, as a factor's list of tables (:func:`factor_columns`)."""
    import typing

    if typing.get_origin(hint) is list:
        return pa.string()
    if hint not in _ARROW:
        raise TypeError(f"no Arrow type for a metric of type {hint!r}")
    return _ARROW[hint]


def factor_types(candidates: dict[str, list[Any]]) -> dict[str, pa.DataType]:
    """The Arrow type of each factor column, from every value each factor can take
    (``candidates``: path -> values; a continuous random factor: one drawn value), so that
    every part of a study has the same schema."""
    out: dict[str, pa.DataType] = {}
    for path, values in candidates.items():
        cols: dict[str, list[Any]] = {}
        for v in values:
            for k, x in factor_columns({path: v}).items():
                cols.setdefault(k, []).append(x)
        for k, xs in cols.items():
            out[k] = _column(xs).type
    return out

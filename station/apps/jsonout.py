"""JSON that is JSON: every report, summary and ``--json`` the programs write goes through here.

Python's ``json`` writes ``NaN`` and ``Infinity`` for non-finite floats, which no other JSON
reader accepts.  :func:`json_safe` turns every non-finite number into ``null`` (a clear sky's
infinite visibility included: "no value") and NumPy scalars and arrays into plain numbers
and lists; :func:`dumps` then writes with ``allow_nan=False``, so a non-finite value that
slipped past is an error here rather than garbage in a file.
"""

from __future__ import annotations

import dataclasses
import enum
import json
import math
import os
from collections.abc import Mapping
from datetime import date, datetime
from pathlib import Path

import numpy as np

from station.files.atomic import write_text

__all__ = ["JsonValue", "json_safe", "dumps", "write_json"]

#: What :func:`json_safe` returns: the types ``json`` writes unchanged.
JsonValue = None | bool | int | float | str | list["JsonValue"] | dict[str, "JsonValue"]


def json_safe(obj: object) -> JsonValue:
    """``obj`` as plain JSON values, non-finite numbers as ``None``.

    Mappings become dicts with string keys, sequences and arrays lists, NumPy scalars
    Python numbers, dates ISO 8601 text, enums their value, dataclasses dicts, and anything
    else its ``str``.

    Examples
    --------
    >>> json_safe({"rmse": float("nan"), "sun": (315.0, np.float64("inf")), "n": np.int64(3)})
    {'rmse': None, 'sun': [315.0, None], 'n': 3}
    """
    if obj is None or isinstance(obj, bool | str):
        return obj
    if isinstance(obj, int | np.integer):
        return int(obj)
    if isinstance(obj, float | np.floating):
        value = float(obj)
        return value if math.isfinite(value) else None
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, complex | np.complexfloating):
        return str(obj)
    if isinstance(obj, np.ndarray):
        return json_safe(obj.tolist())
    if isinstance(obj, Mapping):
        return {str(k): json_safe(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple | set | frozenset):
        return [json_safe(v) for v in obj]
    if isinstance(obj, datetime | date):
        return obj.isoformat()
    if isinstance(obj, enum.Enum):
        return json_safe(obj.value)
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return json_safe(dataclasses.asdict(obj))
    return str(obj)


def dumps(obj: object, *, indent: int | None = None, sort_keys: bool = False) -> str:
    """JSON text of ``json_safe(obj)`` (``allow_nan=False``: never ``NaN`` or ``Infinity``)."""
    return json.dumps(json_safe(obj), indent=indent, sort_keys=sort_keys, allow_nan=False)


def write_json(
    path: str | os.PathLike[str], obj: object, *, indent: int | None = 2, sort_keys: bool = False
) -> Path:
    """Write ``obj`` as JSON (and a newline) at ``path``, whole or not at all."""
    return write_text(path, dumps(obj, indent=indent, sort_keys=sort_keys) + "\n")

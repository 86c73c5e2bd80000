"""JSON-safe conversion of results (the one sanitizer every ddc writer uses).

Results hold numpy and JAX scalars and arrays, dataclasses, NamedTuples and non-finite floats.
:func:`jsonable` turns them into plain JSON types; a non-finite float becomes ``None`` (JSON has no
NaN: ``json.dumps`` would write the non-standard token ``NaN``, which strict parsers reject).
Readers that expect a number therefore map ``None`` back to NaN where they load it.
"""
from __future__ import annotations

import math
from dataclasses import asdict, is_dataclass

import numpy as np


def jsonable(o):
    """Recursively convert ``o`` to JSON types: mappings (keys to ``str``), sequences, dataclasses
    and NamedTuples, numpy/JAX scalars and arrays (to nested lists), non-finite floats to ``None``,
    callables to their name. Anything else is returned unchanged (``json.dumps`` judges it)."""
    if is_dataclass(o) and not isinstance(o, type):
        return jsonable(asdict(o))
    if hasattr(o, "_asdict"):  # NamedTuple
        return jsonable(o._asdict())
    if isinstance(o, dict):
        return {str(k): jsonable(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [jsonable(v) for v in o]
    if isinstance(o, (bool, np.bool_)):
        return bool(o)
    if isinstance(o, (int, np.integer)):
        return int(o)
    if isinstance(o, (float, np.floating)):
        v = float(o)
        return v if math.isfinite(v) else None
    if hasattr(o, "shape") and hasattr(o, "dtype"):  # numpy / JAX arrays, 0-d included
        return jsonable(np.asarray(o).tolist())
    if callable(o):
        return getattr(o, "__name__", repr(o))
    return o


def finite_or_nan(v) -> float:
    """A number read back from :func:`jsonable` output: ``None`` (a non-finite value) -> NaN."""
    return float("nan") if v is None else float(v)

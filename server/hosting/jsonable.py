"""Plain JSON values out of the twin's dicts, in one place: numpy scalars and
arrays become Python numbers and lists, a pydantic model its JSON dump, and a
non-finite float becomes null (JSON has no NaN). With `sig`, every float is
rounded to that many significant digits (the recording format's rule)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np


def jsonable(obj: Any, sig: int | None = None) -> Any:
    if obj is None or isinstance(obj, (str, bool)):
        return obj
    if isinstance(obj, int):
        return int(obj)
    if isinstance(obj, float):
        if not math.isfinite(obj):
            return None
        return obj if sig is None else float(f"{obj:.{sig}g}")
    if isinstance(obj, dict):
        return {str(k): jsonable(v, sig) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v, sig) for v in obj]
    if isinstance(obj, (np.ndarray, np.generic)):
        return jsonable(obj.tolist(), sig)
    if hasattr(obj, "model_dump"):
        return jsonable(obj.model_dump(mode="json"), sig)
    return str(obj)

"""Atomic writing of the JSON and text files a campaign keeps rewriting (summary.json, meta.json, reports).

Each file is written beside its place and renamed over it, so a reader (or a kill) never sees half of
one; NaN and infinities are written as null, since JSON has no NaN and a missing metric is "not defined".
"""

from __future__ import annotations

import json
import math
import os
import uuid
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any


def write_json_atomic(path: Path, data: Any) -> None:
    """``data`` as indented JSON into ``path``, replacing it atomically."""
    write_text_atomic(path, dumps(data) + "\n")


def dumps(data: Any) -> str:
    """``data`` as the indented JSON every file of a run and campaign holds (NaN as null)."""
    return json.dumps(finite(data), indent=2, default=json_default, allow_nan=False)


def dumps_with_items(data: Mapping[str, Any], key: str, items: Sequence[str]) -> str:
    """``dumps(data)`` with the list under its top-level ``key`` given as its items' own ``dumps`` texts: the
    same text, without encoding those items again (a campaign's summary holds every run so far)."""
    marker = f"items-{uuid.uuid4().hex}"
    text = dumps({**data, key: marker})
    nested = ",\n    ".join(item.replace("\n", "\n    ") for item in items)  # one list level deeper
    return text.replace(json.dumps(marker), f"[\n    {nested}\n  ]" if items else "[]", 1)


def write_text_atomic(path: Path, text: str) -> None:
    """``text`` (UTF-8) into ``path``, replacing it atomically."""
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)


def finite(value: Any) -> Any:
    """``value`` with every NaN and infinity (in dicts, lists and tuples too) made None."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [finite(v) for v in value]
    return value


def json_default(value: Any) -> Any:
    """What JSON cannot hold as it is: a path as its text, a NumPy scalar as its Python value."""
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if hasattr(value, "item"):
        return value.item()
    raise TypeError(f"cannot write {type(value).__name__} to JSON")

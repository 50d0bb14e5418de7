"""The studies' JSON result cache: settings as plain data, their digest, rows read and written.

A study that runs the simulated machine keys each run by everything it depends on (the
plant's and the sensors' every field, the run's settings), so a cached row is read back only
for the same machine and run.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import fields, is_dataclass
from pathlib import Path

import numpy as np

__all__ = ["cached_row", "digest", "plain", "store"]


def plain(value):
    """``value`` as JSON-ready data: dataclasses field by field, arrays as lists."""
    if is_dataclass(value) and not isinstance(value, type):
        return {f.name: plain(getattr(value, f.name)) for f in fields(value)}
    if isinstance(value, (np.ndarray, np.generic)):
        return np.asarray(value).tolist()
    if isinstance(value, (tuple, list)):
        return [plain(v) for v in value]
    return value


def digest(items) -> str:
    """The cache key of JSON-ready ``items``: 20 hex digits of their SHA-256 (an object JSON
    cannot write enters by its ``repr``)."""
    return hashlib.sha256(json.dumps(items, sort_keys=True, default=repr).encode()).hexdigest()[:20]


def store(path: Path, data: dict) -> None:
    """Write a cache entry (JSON), creating its folder."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(data, indent=1))


def cached_row(cache_dir, kind: str, settings) -> tuple[Path | None, dict | None]:
    """Where the row of ``settings`` is kept in ``cache_dir`` (None: no cache) and the row
    when it is there."""
    if cache_dir is None:
        return None, None
    path = Path(cache_dir) / f"{kind}-{digest(settings)}.json"
    if not path.exists():
        return path, None
    return path, json.loads(path.read_text())["row"]

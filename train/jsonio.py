"""JSON files that survive kills: NumPy/torch-aware encoding and whole-or-nothing writes.

Kept free of heavy imports so that light modules (the sweep driver) can use it too.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np


def json_default(value: Any) -> Any:
    """``json.dumps(default=...)`` for NumPy arrays and scalars and torch tensors."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    if isinstance(value, np.bool_):
        return bool(value)
    if hasattr(value, "detach") and hasattr(value, "tolist"):  # a torch tensor
        return value.detach().tolist()
    raise TypeError(f"not JSON serializable: {type(value).__name__}")


def write_atomic(path: Path, text: str) -> None:
    """Write ``path`` whole or not at all: a temporary file beside it, fsync, then rename."""
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "w") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)

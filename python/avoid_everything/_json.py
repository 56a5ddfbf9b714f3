"""JSON for the native module: dicts and lists of numbers, numpy arrays and
numpy scalars alike (the scene and problem constructors take any of them)."""

import json

import numpy as np


def _plain(value):
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"{type(value).__name__} is not a number, list or array")


def dumps(value) -> str:
    return json.dumps(value, default=_plain)

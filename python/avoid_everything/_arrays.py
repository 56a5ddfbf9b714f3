"""Array inputs for the native module: a numpy array, a torch tensor or
nested lists becomes a C-contiguous numpy array of the dtype a call takes,
copied only when it is not one already."""

from typing import Any

import numpy as np

from ._errors import InvalidTypeError


def is_torch(x: Any) -> bool:
    return type(x).__module__.startswith("torch")


def array(x: Any, name: str, dtype: Any) -> np.ndarray:
    """``x`` as a C-contiguous array of ``dtype``. Floating inputs of any
    precision are accepted; integers, booleans, strings and objects are not
    (a joint angle or a point given as an integer is almost always a bug)."""
    if is_torch(x):
        x = x.detach().cpu().numpy()
    a = np.asarray(x)
    if a.dtype.kind != "f":
        raise InvalidTypeError(f"{name} has dtype {a.dtype}; expected floating-point values (float32 or float64)")
    return np.ascontiguousarray(a, dtype=dtype)

"""Shared helpers of the Python package's tests: the repository's paths, the
`avoid` binary to compare against, and a minimal safetensors reader/writer
(numpy only, so the tests need no other package)."""

import json
import os
import struct
import subprocess
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[2]
FIXTURES = REPO / "assets" / "fixtures"
DEFAULT_WEIGHTS = REPO / "assets" / "weights" / "default.safetensors"

_DTYPES = {"F32": np.float32, "F64": np.float64, "I64": np.int64, "U32": np.uint32}
_NAMES = {np.dtype(v): k for k, v in _DTYPES.items()}


def read_safetensors(path):
    """(tensors by name, metadata) of a safetensors file."""
    data = Path(path).read_bytes()
    n = struct.unpack("<Q", data[:8])[0]
    header = json.loads(data[8 : 8 + n])
    meta = header.pop("__metadata__", {})
    base = 8 + n
    tensors = {}
    for name, t in header.items():
        a, b = t["data_offsets"]
        tensors[name] = np.frombuffer(data[base + a : base + b], dtype=_DTYPES[t["dtype"]]).reshape(t["shape"])
    return tensors, meta


def safetensors_bytes(tensors, metadata=None):
    header, blobs, offset = {}, [], 0
    for name in sorted(tensors):
        arr = np.ascontiguousarray(tensors[name])
        raw = arr.tobytes()
        header[name] = {"dtype": _NAMES[arr.dtype], "shape": list(arr.shape), "data_offsets": [offset, offset + len(raw)]}
        blobs.append(raw)
        offset += len(raw)
    if metadata:
        header["__metadata__"] = metadata
    text = json.dumps(header, separators=(",", ":")).encode()
    text += b" " * ((8 - len(text) % 8) % 8)
    return struct.pack("<Q", len(text)) + text + b"".join(blobs)


def fixture_weights(fixture, prefix):
    """A committed reference fixture's weights (its `w.*` tensors) as a weights file's bytes."""
    tensors, meta = read_safetensors(FIXTURES / fixture)
    weights = {prefix + k[2:]: v for k, v in tensors.items() if k.startswith("w.")}
    return tensors, safetensors_bytes(weights, {"config": meta["config"]})


@pytest.fixture(scope="session")
def avoid_bin():
    """The `avoid` binary built from this tree (python/test.sh sets AVOID_BIN)."""
    path = os.environ.get("AVOID_BIN")
    if path is None:
        candidate = REPO / "target" / "debug" / "avoid"
        if not candidate.exists():
            pytest.skip("no avoid binary: set AVOID_BIN or run python/test.sh")
        path = str(candidate)
    assert Path(path).exists(), f"AVOID_BIN={path} does not exist"

    def run(*args):
        out = subprocess.run([path, "--adapter", "cpu", "-q", *map(str, args)], capture_output=True, text=True)
        assert out.returncode == 0, f"avoid {' '.join(map(str, args))} failed:\n{out.stderr}"
        return out.stdout

    return run

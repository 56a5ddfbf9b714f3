#!/usr/bin/env python3
"""Convert robofin's Franka point caches into avoid-everything's point-set file.

Official checkpoints learned a per-point embedding for the exact robot points
robofin ships (spec-world §2.1, Trap 5), so to run them use those points, in
that order, with their link indices:

    python3 tools/import_robofin_points.py --cache-dir .../robofin/cache/point_cloud/franka \
        --out assets/panda/points.safetensors

The cache files (franka_point_cloud_{1024,2048}_128.npy) are pickled dicts of
trimesh arrays; trimesh is not needed: its array class is read as a plain
numpy array. Needs numpy only. The output has the layout Rust's
`PointSets::from_safetensors` reads: `<set>.points` f32 [n, 3] and
`<set>.link` u32 [n] for the sets robot (2048 file), loss_source (1024 file)
and gripper (the 2048 file's eef points), link names per set in the metadata.

Points are converted from robofin's visual-mesh frames to link frames: the
right finger's visual frame is its link frame turned by Rz(pi), so its x and
y are negated; every other link's visual frame is its link frame.
"""

import argparse
import json
import os
import pickle
import sys

import numpy as np

from st_io import write_safetensors

ARM_LINKS = [
    "panda_link0", "panda_link1", "panda_link2", "panda_link3", "panda_link4", "panda_link5",
    "panda_link6", "panda_link7", "panda_hand", "panda_leftfinger", "panda_rightfinger",
]
EEF_LINKS = ["panda_hand", "panda_leftfinger", "panda_rightfinger"]
FLIPPED = {"panda_rightfinger"}


class _Unpickler(pickle.Unpickler):
    """Reads trimesh's TrackedArray (an ndarray subclass) as a plain ndarray."""

    def find_class(self, module, name):
        if module.startswith("trimesh"):
            return np.ndarray
        return super().find_class(module, name)


def load_cache(path):
    with open(path, "rb") as f:
        version = np.lib.format.read_magic(f)
        if version == (1, 0):
            np.lib.format.read_array_header_1_0(f)
        else:
            np.lib.format.read_array_header_2_0(f)
        obj = _Unpickler(f).load()
    table = obj.item() if isinstance(obj, np.ndarray) else obj
    if not isinstance(table, dict):
        sys.exit(f"{path}: expected a pickled dict, found {type(table).__name__}")
    return table


def point_set(table, keys, links, path):
    points, link_of = [], []
    for label, (key, link) in enumerate(zip(keys, links)):
        if key not in table or "pc" not in table[key]:
            sys.exit(f"{path}: missing key {key!r} (or its 'pc' array)")
        pc = np.asarray(table[key]["pc"], dtype=np.float64).reshape(-1, 3)
        if link in FLIPPED:
            pc = pc * np.array([-1.0, -1.0, 1.0])
        points.append(pc)
        link_of.append(np.full(len(pc), label, dtype=np.uint32))
    return np.concatenate(points).astype(np.float32), np.concatenate(link_of), list(links)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cache-dir", required=True, help="robofin/cache/point_cloud/franka")
    ap.add_argument("--out", required=True, help="output .safetensors")
    args = ap.parse_args()
    f2048 = os.path.join(args.cache_dir, "franka_point_cloud_2048_128.npy")
    f1024 = os.path.join(args.cache_dir, "franka_point_cloud_1024_128.npy")
    t2048, t1024 = load_cache(f2048), load_cache(f1024)
    sets = {
        "robot": point_set(t2048, ARM_LINKS, ARM_LINKS, f2048),
        "loss_source": point_set(t1024, ARM_LINKS, ARM_LINKS, f1024),
        "gripper": point_set(t2048, ["eef_" + l for l in EEF_LINKS], EEF_LINKS, f2048),
    }
    tensors, metadata = {}, {"source": "robofin 0.0.4.4 point cache (franka_point_cloud_2048_128 / _1024_128), imported by tools/import_robofin_points.py"}
    for name, (pts, link, links) in sets.items():
        tensors[f"{name}.points"] = pts
        tensors[f"{name}.link"] = link
        metadata[f"{name}.links"] = json.dumps(links)
        print(f"{name}: {len(pts)} points over {len(links)} links")
    write_safetensors(args.out, tensors, metadata)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()

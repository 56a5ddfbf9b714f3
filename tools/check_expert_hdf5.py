#!/usr/bin/env python3
"""Checks an expert-data file against the official layout (spec-world §5.3)
with h5py, i.e. with libhdf5 itself: keys, dtypes, shapes, the index, the
edge padding, the well_indexed attribute. Exit status 0 when it conforms.

    python3 tools/check_expert_hdf5.py FILE.hdf5 [--problems N]
"""
import argparse
import sys

import h5py
import numpy as np


def fail(message):
    print(f"check_expert_hdf5: {message}", file=sys.stderr)
    sys.exit(1)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("file")
    ap.add_argument("--problems", type=int, help="expected number of problems")
    args = ap.parse_args()
    with h5py.File(args.file, "r") as f:
        keys = ["global_solutions", "global_solutions_lengths", "global_solutions_index",
                "env_type", "cuboid_dims", "cuboid_centers", "cuboid_quaternions",
                "cylinder_radii", "cylinder_heights", "cylinder_centers", "cylinder_quaternions"]
        for k in keys:
            if k not in f:
                fail(f"missing key {k!r} (has {sorted(f.keys())})")
        sol = f["global_solutions"]
        n = sol.shape[0]
        if sol.shape[1:] != (60, 7) or sol.dtype != np.float32:
            fail(f"global_solutions is {sol.shape} {sol.dtype}, expected [N, 60, 7] float32")
        if sol.attrs.get("well_indexed") is not np.True_ and sol.attrs.get("well_indexed") is not True:
            fail(f"global_solutions.attrs['well_indexed'] is {sol.attrs.get('well_indexed')!r}")
        if args.problems is not None and n != args.problems:
            fail(f"{n} problems, expected {args.problems}")
        lengths = f["global_solutions_lengths"][:]
        if lengths.shape != (n,) or lengths.dtype != np.int64:
            fail(f"lengths are {lengths.shape} {lengths.dtype}")
        if n and (lengths.min() < 1 or lengths.max() > 60):
            fail(f"lengths outside 1..60: {lengths.min()}..{lengths.max()}")
        index = f["global_solutions_index"][:]
        want = np.array([(i, t) for i in range(n) for t in range(lengths[i])], dtype=np.int64).reshape(-1, 2)
        if index.dtype != np.int64 or not np.array_equal(index, want):
            fail("global_solutions_index is not (problem, t) for every valid state")
        s = sol[:]
        for i in range(n):
            t = lengths[i]
            if not np.all(s[i, t:] == s[i, t - 1]):
                fail(f"problem {i}: rows past its length {t} are not the last row repeated")
        env = f["env_type"][:]
        if env.shape != (n,) or env.dtype != np.int64 or not np.all(np.isin(env, [1, 2])):
            fail(f"env_type is {env.shape} {env.dtype} with values {np.unique(env)}")
        widths = {"cuboid_dims": 3, "cuboid_centers": 3, "cuboid_quaternions": 4,
                  "cylinder_radii": 1, "cylinder_heights": 1, "cylinder_centers": 3,
                  "cylinder_quaternions": 4}
        for k, w in widths.items():
            d = f[k]
            if d.ndim != 3 or d.shape[0] != n or d.shape[2] != w or d.dtype != np.float32:
                fail(f"{k} is {d.shape} {d.dtype}, expected [N, M, {w}] float32")
        print(f"{args.file}: {n} problems, {len(index)} states, "
              f"{f['cuboid_dims'].shape[1]} cuboid / {f['cylinder_radii'].shape[1]} cylinder slots: ok")


if __name__ == "__main__":
    main()

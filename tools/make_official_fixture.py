#!/usr/bin/env python3
"""Writes problems in the official HDF5 layout (spec-world §5.3), for tests.

From one of our problems.json files (with goal configurations) it writes
  --train OUT   the training/validation layout: global_solutions [N, 60, 7]
                (start → goal, linearly, over a per-problem length, rows past it
                repeating the last: "edge" padding), global_solutions_lengths,
                global_solutions_index, env_type, cuboid_* / cylinder_* padded
                with zero rows to the file's maximum count;
  --inference OUT  the for-inference layout: satisfiable_problems [N, 2, 7]
                (start, goal) with satisfiable_problems_lengths = 2, no
                cylinder keys when no problem has a cylinder.
Everything is float32 as h5py writes by default, integers int64. Needs h5py
and numpy. Used to make assets/fixtures/official_*.hdf5:

  python3 tools/make_official_fixture.py assets/fixtures/official_source.json \
      --train assets/fixtures/official_train.hdf5 \
      --inference assets/fixtures/official_inference.hdf5 --inference-first 2
  python3 tools/make_official_fixture.py assets/fixtures/official_source.json \
      --inference assets/fixtures/official_missing_key.hdf5 --inference-first 1 \
      --drop cuboid_quaternions
"""

import argparse
import json

import h5py
import numpy as np

ENV_TYPE = {"tabletop": 1, "cubby": 2}


def obstacle_arrays(problems):
    n = len(problems)
    mc = max(len(p["obstacles"]["cuboids"]) for p in problems)
    mk = max(len(p["obstacles"]["cylinders"]) for p in problems)
    arrays = {
        "cuboid_dims": np.zeros((n, mc, 3), np.float32),
        "cuboid_centers": np.zeros((n, mc, 3), np.float32),
        "cuboid_quaternions": np.zeros((n, mc, 4), np.float32),
        "cylinder_radii": np.zeros((n, mk, 1), np.float32),
        "cylinder_heights": np.zeros((n, mk, 1), np.float32),
        "cylinder_centers": np.zeros((n, mk, 3), np.float32),
        "cylinder_quaternions": np.zeros((n, mk, 4), np.float32),
    }
    for i, p in enumerate(problems):
        for m, c in enumerate(p["obstacles"]["cuboids"]):
            arrays["cuboid_dims"][i, m] = c["dims"]
            arrays["cuboid_centers"][i, m] = c["centre"]
            arrays["cuboid_quaternions"][i, m] = c["quaternion"]
        for m, c in enumerate(p["obstacles"]["cylinders"]):
            arrays["cylinder_radii"][i, m, 0] = c["radius"]
            arrays["cylinder_heights"][i, m, 0] = c["height"]
            arrays["cylinder_centers"][i, m] = c["centre"]
            arrays["cylinder_quaternions"][i, m] = c["quaternion"]
    return arrays, mk


def write_train(problems, path):
    n = len(problems)
    sol = np.zeros((n, 60, 7), np.float32)
    lengths = np.zeros((n,), np.int64)
    index = []
    for i, p in enumerate(problems):
        t_len = 20 + 7 * i  # varied true lengths, all < 60
        start, goal = np.array(p["start"]), np.array(p["goal"])
        for t in range(60):
            a = min(t, t_len - 1) / (t_len - 1)
            sol[i, t] = (1 - a) * start + a * goal
        lengths[i] = t_len
        index.extend((i, t) for t in range(t_len))
    arrays, _ = obstacle_arrays(problems)
    with h5py.File(path, "w") as f:
        d = f.create_dataset("global_solutions", data=sol)
        d.attrs["well_indexed"] = True
        f.create_dataset("global_solutions_lengths", data=lengths)
        f.create_dataset("global_solutions_index", data=np.array(index, np.int64))
        f.create_dataset(
            "env_type", data=np.array([ENV_TYPE[p["env"]] for p in problems], np.int64)
        )
        for k, v in arrays.items():
            f.create_dataset(k, data=v)


def write_inference(problems, path, drop=()):
    pairs = np.array([[p["start"], p["goal"]] for p in problems], np.float32)
    arrays, mk = obstacle_arrays(problems)
    with h5py.File(path, "w") as f:
        f.create_dataset("satisfiable_problems", data=pairs)
        f.create_dataset("satisfiable_problems_lengths", data=np.full((len(problems),), 2, np.int64))
        for k, v in arrays.items():
            if (k.startswith("cylinder") and mk == 0) or k in drop:
                continue
            f.create_dataset(k, data=v)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("problems")
    ap.add_argument("--train")
    ap.add_argument("--inference")
    ap.add_argument("--inference-first", type=int, default=None,
                    help="only the first K problems in the inference file")
    ap.add_argument("--drop", action="append", default=[],
                    help="leave this dataset out of the inference file (for error tests)")
    args = ap.parse_args()
    problems = json.load(open(args.problems))["problems"]
    if any(p.get("goal") is None for p in problems):
        raise SystemExit("every problem needs a goal configuration")
    if args.train:
        write_train(problems, args.train)
    if args.inference:
        write_inference(problems[: args.inference_first], args.inference, args.drop)


if __name__ == "__main__":
    main()

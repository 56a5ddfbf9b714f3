#!/usr/bin/env python3
"""Times the official robofin torch FK beside `avoid bench kinematics`, on this machine.

    pip install torch numpy && pip install --no-deps robofin
    python3 tools/bench_robofin_fk.py [--batches 1,1024,16384] [--reps 7] [--threads N]

Measures robofin 0.0.4.4's `franka_arm_link_fk` (all link frames, the work of
our fk_frames kernel) and, as the official TorchFrankaSampler does, the 2048
robot points placed by `franka_arm_visual_fk` frames (a per-link batched
transform of the cached points). The sampler class itself is not imported: it
pulls trimesh, urchin, geometrout and numba; the points come from the cache
file the sampler reads, via tools/import_robofin_points.py's loader.
Prints a markdown table (median ms of `reps` runs after one warm-up).
"""

import argparse
import os
import statistics
import sys
import time

import numpy as np
import torch

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from import_robofin_points import ARM_LINKS, load_cache  # noqa: E402

import robofin  # noqa: E402
from robofin.kinematics.torch import franka_arm_link_fk, franka_arm_visual_fk  # noqa: E402

# Real limits (robofin 0.0.4.4), for random configurations.
LOWER = [-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, 0.5, -2.8973]
UPPER = [2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.75, 2.8973]


def median_ms(fn, reps):
    fn()
    times = []
    for _ in range(reps):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return 1e3 * statistics.median(times)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--batches", default="1,1024,16384")
    ap.add_argument("--reps", type=int, default=7)
    ap.add_argument("--threads", type=int, default=0, help="torch threads (0: torch's default)")
    args = ap.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    cache = os.path.join(os.path.dirname(robofin.__file__), "cache", "point_cloud", "franka", "franka_point_cloud_2048_128.npy")
    table = load_cache(cache)
    # Points per visual link (robofin's order), as float32 tensors [n, 3].
    points = [torch.as_tensor(np.asarray(table[l]["pc"], dtype=np.float32).reshape(-1, 3)) for l in ARM_LINKS]
    lo, hi = torch.tensor(LOWER), torch.tensor(UPPER)
    print(f"robofin {getattr(robofin, '__version__', '0.0.4.4')} torch FK, torch {torch.__version__}, {torch.get_num_threads()} threads, median of {args.reps} runs\n")
    print("| work | B | robofin torch ms |")
    print("|---|---:|---:|")
    for b in [int(x) for x in args.batches.split(",")]:
        q = lo + (hi - lo) * torch.rand(b, 7)
        with torch.no_grad():
            fk = median_ms(lambda: franka_arm_link_fk(q, 0.04, torch.eye(4)), args.reps)

            def cloud():
                frames = franka_arm_visual_fk(q, 0.04, torch.eye(4))  # [B, 11, 4, 4]
                out = [p @ frames[:, i, :3, :3].transpose(1, 2) + frames[:, i, None, :3, 3] for i, p in enumerate(points)]
                return torch.cat(out, dim=1)

            pc = median_ms(cloud, args.reps)
        print(f"| FK (all link frames) | {b} | {fk:.3f} |")
        print(f"| visual FK + 2048 robot points | {b} | {pc:.3f} |")


if __name__ == "__main__":
    main()

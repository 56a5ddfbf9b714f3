"""The Python call overhead of Policy.step at batch 1: the same engine and
the same inputs timed from Python (`policy.step`, numpy in, a Step of numpy
arrays out) and inside the library with no Python in the loop
(`time_steps`), interleaved in pairs so that drift of the machine cancels.

    python examples/python/bench_step.py [--pairs 30] [--adapter cpu] [--weights W]

Goal (the Python issue): at most 5 % or 50 µs added, whichever is larger.
"""

import argparse
import time

import numpy as np

import avoid_everything as ae


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pairs", type=int, default=30)
    parser.add_argument("--adapter", default="cpu")
    parser.add_argument("--weights", default=None, help="default: the shipped model")
    args = parser.parse_args()

    policy = ae.Policy(args.weights, adapter=args.adapter)
    problem = ae.generate("cubby", seed=1)[0]
    points = problem.scene.surface_points(policy.obstacle_points)
    q, target = problem.start, problem.target
    native = policy._native
    # The inputs as the native call takes them, for the library-side timing.
    pts_b, q_b, t_b = points[None], q[None].copy(), target[None].copy()
    for _ in range(3):  # warm-up: the engine is built on the first call
        policy.step(points, q, target)

    python_s, rust_s = [], []
    for _ in range(args.pairs):
        t = time.perf_counter()
        policy.step(points, q, target)
        python_s.append(time.perf_counter() - t)
        rust_s.extend(native.time_steps(pts_b, q_b, t_b, 1))
    py_ms, rs_ms = 1e3 * np.median(python_s), 1e3 * np.median(rust_s)
    added = np.median(np.array(python_s) - np.array(rust_s)) * 1e6
    goal = max(0.05 * rs_ms * 1e3, 50.0)
    print(f"{policy!r}")
    print(f"| pairs | Python step (ms) | library step (ms) | added (µs, median of pairs) | goal (µs) | met |")
    print(f"|---|---|---|---|---|---|")
    print(f"| {args.pairs} | {py_ms:.3f} | {rs_ms:.3f} | {added:.1f} | {goal:.1f} | {'yes' if added <= goal else 'no'} |")


if __name__ == "__main__":
    main()

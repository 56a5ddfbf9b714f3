"""The Python call overhead of Policy.step at batch 1: each call's wall time
from Python (numpy in, a Step of numpy arrays out) less the time the
library's own `Policy::step` took inside that same call (timed in Rust,
`last_step_seconds`), so the machine's noise in the step itself cancels
exactly; the library step alone (`time_steps`, no Python in the loop) is
shown beside it.

    python examples/python/bench_step.py [--calls 50] [--adapter cpu] [--weights W]

Goal (the Python issue): at most 5 % or 50 µs added, whichever is larger.
"""

import argparse
import time

import numpy as np

import avoid_everything as ae


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=50)
    parser.add_argument("--adapter", default="cpu")
    parser.add_argument("--weights", default=None, help="default: the shipped model")
    args = parser.parse_args()

    policy = ae.Policy(args.weights, adapter=args.adapter)
    problem = ae.generate("cubby", seed=1)[0]
    points = problem.scene.surface_points(policy.obstacle_points)
    q, target = problem.start, problem.target
    for _ in range(3):  # warm-up: the engine is built on the first call
        policy.step(points, q, target)

    wall, inside = [], []
    for _ in range(args.calls):
        t = time.perf_counter()
        policy.step(points, q, target)
        wall.append(time.perf_counter() - t)
        inside.append(policy._native.last_step_seconds)
    added_us = 1e6 * (np.array(wall) - np.array(inside))
    alone = policy._native.time_steps(points[None], q[None].copy(), target[None].copy(), args.calls)
    step_ms = 1e3 * np.median(alone)
    goal = max(0.05 * step_ms * 1e3, 50.0)
    median = float(np.median(added_us))
    print(repr(policy))
    print("| calls | library step alone (ms, p50) | Python call (ms, p50) | added per call (µs: p50 / p90 / max) | goal (µs) | met |")
    print("|---|---|---|---|---|---|")
    print(
        f"| {args.calls} | {step_ms:.3f} | {1e3 * np.median(wall):.3f} | "
        f"{median:.1f} / {np.percentile(added_us, 90):.1f} / {added_us.max():.1f} | {goal:.1f} | "
        f"{'yes' if median <= goal else 'no'} |"
    )


if __name__ == "__main__":
    main()

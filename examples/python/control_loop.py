"""A fixed-rate control loop in Python, as a user embedding the policy would
write it: a cubby problem, then the policy stepped at a target rate from the
start configuration, each next q fed back; prints the achieved rate, the
step-time spread and how close the gripper got.

    python examples/python/control_loop.py [--hz 30] [--steps 70] [--adapter cpu]
"""

import argparse
import time

import numpy as np

import avoid_everything as ae


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--hz", type=float, default=30.0)
    parser.add_argument("--steps", type=int, default=70)
    parser.add_argument("--adapter", default=None, help="auto, gpu, software or cpu")
    parser.add_argument("--weights", default=None, help="default: the shipped model")
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()

    policy = ae.Policy(args.weights, adapter=args.adapter)
    robot = ae.Robot()
    problem = ae.generate("cubby", seed=args.seed)[0]
    # What a perception stack would hand over each tick; fixed here.
    points = problem.scene.surface_points(policy.obstacle_points, seed=args.seed)
    print(f"{policy!r}\n{args.steps} steps at {args.hz} Hz")

    period = 1.0 / args.hz
    q = problem.start
    step_times = []
    start = next_tick = time.perf_counter()
    for _ in range(args.steps):
        t = time.perf_counter()
        q = policy.step(points, q, problem.target).next_q
        step_times.append(time.perf_counter() - t)
        next_tick += period
        time.sleep(max(0.0, next_tick - time.perf_counter()))
    total = time.perf_counter() - start

    ms = 1e3 * np.array(step_times)
    print(
        f"achieved {args.steps / total:.1f} Hz (target {args.hz}); step time "
        f"p50 {np.median(ms):.2f} ms, p99 {np.percentile(ms, 99):.2f}, max {ms.max():.2f}"
    )
    reached = robot.target_pose(q)
    distance = np.linalg.norm(reached[:3, 3] - problem.target[:3, 3])
    hit = ae.collision_check(q, problem.scene)
    print(f"final distance to the target {100 * distance:.1f} cm; in collision: {bool(hit['scene_collision'])}")


if __name__ == "__main__":
    main()

"""Notebook-style evaluation: generate held-out problems in both
environments, evaluate a policy on each, print the paper's metrics per
environment, and plot them (with matplotlib, when it is installed).

    python examples/python/evaluate.py [--count 16] [--weights W] [--plot sr.png]
"""

import argparse

import avoid_everything as ae

METRICS = [
    ("success_rate", "SR"),
    ("reaching_success_rate", "RSR"),
    ("collision_rate", "collision"),
    ("mean_position_error_cm", "mean error (cm)"),
]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--count", type=int, default=16, help="problems per environment")
    parser.add_argument("--weights", default=None, help="default: the shipped model")
    parser.add_argument("--adapter", default=None)
    parser.add_argument("--seed", type=int, default=9000)
    parser.add_argument("--plot", default=None, help="write a bar chart here (needs matplotlib)")
    args = parser.parse_args()

    policy = ae.Policy(args.weights, adapter=args.adapter)
    rows = {}
    for i, env in enumerate(["tabletop", "cubby"]):
        problems = ae.generate(env, seed=args.seed + 100 * i, count=args.count)
        rows[env] = ae.evaluate(policy, problems)["summary"]

    print(f"{'':10}" + "".join(f"{label:>18}" for _, label in METRICS))
    for env, summary in rows.items():
        print(f"{env:10}" + "".join(f"{summary[key]:>18.1f}" for key, _ in METRICS))

    if args.plot:
        try:
            import matplotlib

            matplotlib.use("Agg")
            import matplotlib.pyplot as plt
        except ImportError:
            print("matplotlib is not installed: no plot")
            return
        fig, ax = plt.subplots(figsize=(6, 3.5))
        envs = list(rows)
        width = 0.35
        for k, (key, label) in enumerate(METRICS[:3]):
            ax.bar([e + (k - 1) * width / 1.5 for e in range(len(envs))], [rows[e][key] for e in envs], width / 1.5, label=label)
        ax.set_xticks(range(len(envs)), envs)
        ax.set_ylabel("% of problems")
        ax.set_title(f"{policy.source} on {args.count} problems per environment")
        ax.legend()
        fig.tight_layout()
        fig.savefig(args.plot, dpi=120)
        print(f"wrote {args.plot}")


if __name__ == "__main__":
    main()

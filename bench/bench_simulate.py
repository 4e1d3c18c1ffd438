"""Benchmark: the 300-s paper scenario in one process (issue 2's target: >= 30x real time).

Run:  python bench/bench_simulate.py [--repeat N] [--trigger self|periodic|event]
Prints wall time and real-time factor per repeat and the best, and the split between the loop's
parts (plant, controller, ECUs) measured by a profile-free timing of each node's step.
"""

from __future__ import annotations

import argparse
import time

from dphil.run.sim import build_loop, simulate
from dphil.scenario import load_scenario


def node_split(trigger: str) -> dict[str, float]:
    """Seconds spent in each node's step over a 60-s run (codec quantisation excluded)."""
    sc = load_scenario("paper")
    loop = build_loop(sc, trigger)  # type: ignore[arg-type]
    n = 6000
    spent = {node.name: 0.0 for node in loop.nodes}
    for node in loop.nodes:
        node.start(n)  # type: ignore[attr-defined]
    for k in range(n):
        for node in loop.nodes:
            t0 = time.perf_counter()
            out = node.step(k)
            spent[node.name] += time.perf_counter() - t0
            for msg in out:
                for other in loop.nodes:
                    if other is not node:
                        other.handle(msg)
    return {k: v / n * 1e6 for k, v in spent.items()}  # microseconds per step


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--trigger", default="self")
    args = ap.parse_args()
    sc = load_scenario("paper")
    best = float("inf")
    for i in range(args.repeat):
        res = simulate(sc, args.trigger)
        rtf = sc.run.duration_s / res.wall_s
        best = min(best, res.wall_s)
        print(f"run {i + 1}: {res.wall_s:.2f} s wall for {sc.run.duration_s:.0f} s simulated "
              f"= {rtf:.1f}x real time")
    print(f"best: {best:.2f} s = {sc.run.duration_s / best:.1f}x real time "
          f"({args.trigger}, {sc.run.n_steps} steps, {best / sc.run.n_steps * 1e6:.0f} us/step)")
    split = node_split(args.trigger)
    print("per-step cost by node (us): " + ", ".join(f"{k} {v:.1f}" for k, v in split.items()))


if __name__ == "__main__":
    main()

"""Benchmark: per-call cost of the parts on the simulation's hot path (codec encode / decode /
quantize, environment force).  Run: python bench/bench_codec.py"""

from __future__ import annotations

import time

from dphil.canbus.codec import Codec
from dphil.model.environment import Environment, EnvironmentParams
from dphil.protocol.messages import PositionMeasurement, ThrusterFeedback


def per_call_us(fn, n: int) -> float:
    """Best of three: microseconds per call."""
    best = float("inf")
    for _ in range(3):
        t0 = time.perf_counter()
        for i in range(n):
            fn(i)
        best = min(best, time.perf_counter() - t0)
    return best / n * 1e6


def main() -> None:
    tx, rx = Codec.from_dbc(), Codec.from_dbc()
    fb = ThrusterFeedback(3, 0.3, 12345.0, 45.0, 1)
    pos = PositionMeasurement(10.0, -3.2, 140.0)
    frames = [tx.encode(fb) for _ in range(5000)]
    env = Environment(EnvironmentParams(), 1, 60.0)
    print(f"codec encode   {per_call_us(lambda i: tx.encode(fb), 5000):6.1f} us")
    print(f"codec decode   {per_call_us(lambda i: rx.decode(frames[i]), 5000):6.1f} us")
    print(f"codec quantize {per_call_us(lambda i: tx.quantize(pos), 5000):6.1f} us")
    print(f"env.force      {per_call_us(lambda i: env.force(i, 2.44, 0.1, -0.05), 5000):6.1f} us")


if __name__ == "__main__":
    main()

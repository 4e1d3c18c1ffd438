"""Benchmark: analyse a 1,000,000-frame candump log with exact stuffing (not a test).

Generates the log in a temporary directory (dphil's IDs and lengths, random payloads, so the
per-content bit cache rarely helps), times ``dphil.busload.meter.analyse_log`` + ``report()``, and
python-can's plain CanutilsLogReader over the same file in the same run.

    python bench/bench_busload.py [--frames N] [--stuffing exact|worst|none]
"""

from __future__ import annotations

import argparse
import os
import random
import tempfile
import time
from pathlib import Path

import can

from dphil.busload.meter import analyse_log

#: (CAN ID, data length) mix: commands, position, feedback, heartbeats, sync/acks.
MIX = (
    [(0x101 + i, 4) for i in range(7)]
    + [(0x120, 8)] * 3
    + [(0x181 + i, 8) for i in range(6)] * 3
    + [(0x701, 1), (0x702, 1), (0x010, 4), (0x681, 4), (0x682, 4)]
)


def write_log(path: Path, frames: int, seed: int = 1) -> None:
    """A candump -L log of ``frames`` frames, 1 ms apart on average."""
    rnd = random.Random(seed)
    t = 1_700_000_000.0
    with path.open("w") as fh:
        chunk = []
        for _ in range(frames):
            can_id, n = MIX[rnd.randrange(len(MIX))]
            t += rnd.uniform(0.0002, 0.0018)
            chunk.append(f"({t:.6f}) vcan0 {can_id:03X}#{os.urandom(n).hex().upper()}\n")
            if len(chunk) >= 10_000:
                fh.writelines(chunk)
                chunk.clear()
        fh.writelines(chunk)


def main() -> int:
    """Run the benchmark and print frames/s of dphil and of python-can's reader."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=1_000_000)
    parser.add_argument("--stuffing", default="exact", choices=["exact", "worst", "none"])
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        log = Path(tmp) / "bench.log"
        t0 = time.perf_counter()
        write_log(log, args.frames)
        print(f"generated {args.frames} frames in {time.perf_counter() - t0:.1f} s ({log})")

        t0 = time.perf_counter()
        n_ref = sum(1 for _ in can.CanutilsLogReader(str(log)))
        t_ref = time.perf_counter() - t0

        t0 = time.perf_counter()
        meter = analyse_log(log, stuffing=args.stuffing)
        t_parse = time.perf_counter() - t0
        report = meter.report()
        t_all = time.perf_counter() - t0

        assert report.data["total"]["frames"] == n_ref == args.frames
        fps = args.frames / t_all
        ref = n_ref / t_ref
        print(f"python-can CanutilsLogReader alone: {ref:,.0f} frames/s ({t_ref:.2f} s)")
        print(
            f"dphil busload ({args.stuffing} stuffing, parse + account + report): "
            f"{fps:,.0f} frames/s ({t_all:.2f} s; parse+account {t_parse:.2f} s)"
        )
        print(f"ratio to python-can's reader: {fps / ref:.2f}")
        print(
            f"total load {report.data['total']['load_pct']:.1f} % at 250 kbit/s, "
            f"bit cache hits {meter.counter.hits:,} / misses {meter.counter.misses:,}"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

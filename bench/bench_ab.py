"""A/B benchmark: this checkout against an earlier commit, interleaved, on a noisy machine.

Run:  python bench/bench_ab.py REV [--rounds N] [--only NAME ...]

A virtual machine's speed can change by half within minutes (another guest on the host), so a
figure from one run and a figure from a run an hour earlier cannot be compared.  This script
checks REV out into a temporary git worktree and runs each measurement alternately there and
here, in fresh interpreters, N rounds (default 3).  Each measurement is the minimum of a few
repeats (the least disturbed); each round gives a ratio here / REV; the median ratio is printed.

Measurements (each a short workload of the paper scenario):

* ``loop``: the in-process simulation loop of a 60-s run (``simulate().wall_s``), min of 5;
* ``hil``: HIL lockstep on the in-process bus, 60 s, the loop only (``run.wall_s``), min of 4;
* ``hil-setup``: HIL of 0.1 s, the whole ``run_hil`` call (bus, codecs, monitor), min of 5;
* ``tap``: the bus.log tap per frame (four messages of the paper's mix), min of 15;
* ``command``: the whole ``dphil simulate`` of the 300-s paper scenario (bus.log,
  timeseries.npz, figures, report.html: a fresh interpreter's start to its exit), min of 3.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

CHILD = r'''
import pathlib, sys, tempfile, time, timeit
from dphil.scenario import load_scenario
what = sys.argv[1]
if what == "loop":
    from dphil.run.sim import simulate
    sc = load_scenario("paper", ["run.duration_s=60"])
    print(min(simulate(sc, "self").wall_s for _ in range(5)))
elif what == "command":
    import subprocess
    best = float("inf")
    for _ in range(3):
        with tempfile.TemporaryDirectory() as out:
            t = time.perf_counter()
            subprocess.run([sys.executable, "-m", "dphil", "simulate", "--out", out, "-q"],
                           check=True)
            best = min(best, time.perf_counter() - t)
    print(best)
elif what in ("hil", "hil-setup"):
    from dphil.run.hil import HilOptions, run_hil
    sc = load_scenario("paper", ["run.duration_s=" + ("60" if what == "hil" else "0.1")])
    best = float("inf")
    for _ in range(4 if what == "hil" else 5):
        t = time.perf_counter()
        res = run_hil(sc, HilOptions(), pathlib.Path(tempfile.mkdtemp()))
        best = min(best, res.run.wall_s if what == "hil" else time.perf_counter() - t)
    print(best)
else:
    from dphil.canbus.buslog import FrameTap
    from dphil.protocol.messages import Command, Heartbeat, PositionMeasurement, ThrusterFeedback
    msgs = [("plant", PositionMeasurement(1.0, 2.0, 30.0)),
            ("ecu1", ThrusterFeedback(1, 0.2, 1000.0, 10.0, 1)),
            ("controller", Command("p1", 0.3)), ("ecu2", Heartbeat(0x12, 5))]
    tap = FrameTap(pathlib.Path(tempfile.mkdtemp()) / "bus.log", 0.01)
    k = [0]
    def run():
        for _ in range(1000):
            k[0] += 1
            for sender, msg in msgs:
                tap(k[0], sender, msg)
    print(min(timeit.repeat(run, number=1, repeat=15)) / 4000)
'''

NAMES = ("loop", "hil", "hil-setup", "tap", "command")


def measure(tree: Path, what: str) -> float:
    """One measurement in a fresh interpreter importing dphil from ``tree``."""
    out = subprocess.run([sys.executable, "-c", CHILD, what], cwd=tree, check=True,
                         capture_output=True, text=True, env={"PYTHONPATH": str(tree),
                                                              "PATH": "/usr/bin:/bin"})
    return float(out.stdout.split()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("rev", help="the commit to compare with (e.g. HEAD~3, a hash)")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--only", nargs="+", choices=NAMES, default=list(NAMES))
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="dphil-ab-") as tmp:
        old = Path(tmp) / "old"
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "-q", "--detach", str(old),
                        args.rev], check=True)
        try:
            for what in args.only:
                pairs = [(measure(old, what), measure(ROOT, what)) for _ in range(args.rounds)]
                ratios = [b / a for a, b in pairs]
                unit, scale = ("us", 1e6) if what == "tap" else ("s", 1.0)
                print(f"{what:10s} {args.rev}: "
                      + " ".join(f"{a * scale:.3g}" for a, _ in pairs)
                      + f" {unit}; here: " + " ".join(f"{b * scale:.3g}" for _, b in pairs)
                      + f" {unit}; here / {args.rev}: median {statistics.median(ratios):.3f}"
                      f" (rounds {' '.join(f'{r:.3f}' for r in ratios)})", flush=True)
        finally:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(old)],
                           check=False)


if __name__ == "__main__":
    main()

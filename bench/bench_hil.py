"""Benchmark: `dphil hil` with every node in one process, against `dphil simulate`, in ONE run
(the machine is shared: compare ratios from one run, not figures from different runs).

Run:  python bench/bench_hil.py [--repeat N] [--duration S] [--rt-duration S] [--no-fifo]
      (--repeat 0: the real-time part only)

1. The 300-s paper scenario in lockstep on dphil's in-process bus (inproc), on python-can's
   VirtualBus (virtual, the anchor) and in one process (`dphil simulate`), interleaved, N times
   each (default 3); prints every run, the medians, real-time factors and ratios.  HIL runs
   write bus.log (to a temporary directory) as `dphil hil` does; the figure is the loop's
   wall_s, as `dphil hil` prints it.  Targets (issue "Speed near the floor", item 3): HIL
   lockstep on the embedded bus >= 60x real time.
2. A real-time run (default 60 s) on inproc: lateness of each node's sends against its
   scheduled instant, p50 / p99 / max, and how the pacing loop was scheduled.  Targets: p99
   < 1 ms, max < 5 ms on an idle machine.  The garbage collections the pacing loop ran between
   steps are counted (none runs inside a step).
3. The platform's floor, the anchor of 2: the same pacing (sleep to the spin before each 10-ms
   deadline, 1 ms unless --spin-ms says otherwise, then spin; SCHED_FIFO where permitted; the
   GC collected and frozen) around a fixed numpy workload and no dphil code, as long as the
   real-time run.  Whatever lateness this loop
   shows (a virtual machine whose vCPU the host resumes late, the timer tick) no pacing in dphil
   can remove.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

from dphil.run.hil import HilOptions, run_hil
from dphil.run.sim import simulate
from dphil.scenario import load_scenario


def load() -> str:
    one, five, _ = os.getloadavg()
    return f"load average {one:.2f} (1 min), {five:.2f} (5 min) on {os.cpu_count()} CPUs"


def lockstep(duration: float, repeat: int) -> None:
    sc = load_scenario("paper", [f"run.duration_s={duration}"])
    kinds = ("inproc", "virtual", "simulate")
    walls: dict[str, list[float]] = {k: [] for k in kinds}
    tx: dict[str, object] = {}
    print(f"lockstep, paper scenario, {duration:g} s, {sc.run.n_steps} steps; {load()}")
    for i in range(repeat):
        for kind in kinds:
            if kind == "simulate":
                res = simulate(sc, "self")
            else:
                with tempfile.TemporaryDirectory() as d:
                    res = run_hil(sc, HilOptions(interface=kind), Path(d)).run
            walls[kind].append(res.wall_s)
            tx.setdefault(kind, res.tx)
            print(f"  run {i + 1} {kind:8} {res.wall_s:6.2f} s wall = "
                  f"{duration / res.wall_s:5.1f}x real time", flush=True)
    med = {k: statistics.median(v) for k, v in walls.items()}
    print(f"median of {repeat}:")
    for k in kinds:
        print(f"  {k:8} {med[k]:6.2f} s = {duration / med[k]:5.1f}x real time "
              f"({med[k] / sc.run.n_steps * 1e6:.0f} us/step)")
    print(f"ratios: inproc / simulate {med['inproc'] / med['simulate']:.2f}, "
          f"virtual / simulate {med['virtual'] / med['simulate']:.2f}, "
          f"virtual / inproc {med['virtual'] / med['inproc']:.2f}")
    same = tx["inproc"] == tx["virtual"] == tx["simulate"]
    print(f"same command frames at the same instants in all three: {'yes' if same else 'NO'}")
    print(f"target >= 60x on the embedded bus: "
          f"{'met' if duration / med['inproc'] >= 60 else 'not met'} "
          f"({duration / med['inproc']:.1f}x); {load()}")


def realtime(duration: float, fifo: bool, spin_s: float) -> None:
    sc = load_scenario("paper", [f"run.duration_s={duration}"])
    print(f"\nreal time on inproc, paper scenario, {duration:g} s, dt {sc.run.dt_s * 1e3:g} ms; "
          f"spin {spin_s * 1e3:g} ms; {load()}", flush=True)
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as d:
        res = run_hil(sc, HilOptions(mode="realtime", sched_fifo=fifo, spin_s=spin_s), Path(d))
    rt = res.realtime or {}
    print(f"  {time.perf_counter() - t0:.1f} s; {rt.get('describe', '')}; "
          f"{rt.get('gc_collections', 0)} collections between steps, longest "
          f"{rt.get('gc_longest_ms', 0.0):.2f} ms")
    print(f"  {'node':11} {'steps':>6} {'p50 ms':>8} {'p99 ms':>8} {'max ms':>8}")
    worst_p99 = worst_max = 0.0
    for role, node in res.nodes.items():
        lat = node["lateness"]
        worst_p99, worst_max = max(worst_p99, lat["p99_ms"]), max(worst_max, lat["max_ms"])
        print(f"  {role:11} {lat['steps']:>6} {lat['p50_ms']:>8.3f} {lat['p99_ms']:>8.3f} "
              f"{lat['max_ms']:>8.3f}")
    print(f"  worst node: p99 {worst_p99:.3f} ms (target < 1), max {worst_max:.3f} ms "
          f"(target < 5); {load()}")


def platform_floor(duration: float, fifo: bool, spin_s: float, work: int = 150) -> None:
    """Part 3: lateness of a paced loop with no dphil code (the anchor of the real-time run)."""
    import gc

    import numpy as np

    policy = "SCHED_OTHER"
    if fifo and hasattr(os, "sched_setscheduler"):
        try:
            old = os.sched_getscheduler(0), os.sched_getparam(0)
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))
            policy = "SCHED_FIFO 10"
        except OSError:
            old = None
    gc.collect()
    gc.freeze()
    mono, dt, n = time.monotonic, 0.01, round(duration / 0.01)
    x = np.random.default_rng(0).standard_normal((6, 6))
    late = np.zeros(n)
    t0 = mono() + 0.2
    try:
        for k in range(n):
            due = t0 + k * dt
            left = due - mono() - spin_s
            if left > 0:
                time.sleep(left)
            while mono() < due:
                pass
            y = x
            for _ in range(work):  # about the work of the paper loop's step
                y = np.tanh(y @ x) * 0.5
            late[k] = mono() - due
    finally:
        gc.unfreeze()
        if policy != "SCHED_OTHER" and old is not None:
            os.sched_setscheduler(0, old[0], old[1])
    p50, p99, top = np.percentile(late * 1e3, [50, 99, 100])
    print(f"\nplatform floor: the same pacing, {policy}, spin {spin_s * 1e3:g} ms, fixed numpy "
          f"work ({work} small products per step), no dphil code, {duration:g} s")
    print(f"  lateness after the work: p50 {p50:.3f} ms, p99 {p99:.3f} ms, max {top:.3f} ms; "
          f"{int((late > 0.005).sum())} steps over 5 ms; {load()}")


def main() -> None:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3,
                    help="lockstep runs of each kind (median; 3; 0: skip the lockstep part)")
    ap.add_argument("--duration", type=float, default=300.0, help="lockstep scenario, s")
    ap.add_argument("--rt-duration", type=float, default=60.0,
                    help="real-time run, s (0: skip)")
    ap.add_argument("--no-fifo", action="store_true",
                    help="real time: do not try SCHED_FIFO for the pacing thread")
    ap.add_argument("--spin-ms", default="1",
                    help="real time: the spin before each deadline, ms; a comma list runs the "
                         "real-time part and its floor once per value (default 1, as dphil hil)")
    args = ap.parse_args()
    print(f"{' '.join([os.path.basename(sys.executable), *sys.argv])}")
    if args.repeat > 0:
        lockstep(args.duration, args.repeat)
    if args.rt_duration > 0:
        for spin_ms in (float(v) for v in args.spin_ms.split(",")):
            realtime(args.rt_duration, not args.no_fifo, spin_ms / 1e3)
            platform_floor(args.rt_duration, not args.no_fifo, spin_ms / 1e3)


if __name__ == "__main__":
    main()

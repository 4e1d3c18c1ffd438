"""Run a scenario in one process and read the results: positioning error, station keeping and
how often each self-triggered channel sent (the paper's Tables 2 and 3).

    python examples/run_scenario.py [DURATION_S]
"""

import sys

from dphil import load_scenario, simulate

duration = sys.argv[1] if len(sys.argv) > 1 else "60"
sc = load_scenario("paper", [f"run.duration_s={duration}"])
res = simulate(sc, "self")  # or "periodic", "periodic-matched" (with period_s=), "event"
summary = res.summary()
mae = summary["metrics"]["mae"]
print(f"{sc.name}, {summary['duration_s']:g} s: MAE x {mae['x_m']:.3f} m, y {mae['y_m']:.3f} m, "
      f"heading {mae['psi_deg']:.3f} deg")
for ch in summary["channels"]:
    print(f"  {ch['name']:6} TC {ch['tc']:4}  TTI min {ch['tti_min_s']} s")
eta = res.traces["plant.eta"]  # numpy arrays, one row per 10-ms step: x, y, heading (rad)
print(f"final position {eta[-1, 0]:.2f} m, {eta[-1, 1]:.2f} m; "
      f"{summary['total_transmissions']} command frames in all")

"""Write the bus log of a run (candump format) and measure its bus load per channel, bit-exact
as can-utils' canbusload -e.

    python examples/analyse_log.py [OUT_DIR]
"""

import sys
from pathlib import Path

from dphil import analyse_log, load_scenario, simulate
from dphil.busload.meter import BusLoadMeter, Names
from dphil.canbus.buslog import FrameTap
from dphil.resources import dbc_path

out = Path(sys.argv[1] if len(sys.argv) > 1 else "out/example")
out.mkdir(parents=True, exist_ok=True)
sc = load_scenario("paper", ["run.duration_s=20"])
tap = FrameTap(out / "bus.log", sc.run.dt_s)  # every frame of the run, encoded as on the wire
simulate(sc, "self", tap=tap)
tap.close()

meter = analyse_log(out / "bus.log", BusLoadMeter(bitrate=250_000, stuffing="exact",
                                                  names=Names.from_dbc(dbc_path())))
data = meter.report().data
print(f"{data['total']['frames']} frames, {data['total']['load_pct']:.3f} % of 250 kbit/s")
for ch in data["channels"]:
    print(f"  {ch['channel']:16} {ch['frames']:6} frames  {ch['load_pct']:.4f} %")

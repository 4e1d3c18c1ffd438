"""dphil: hardware-in-the-loop bridge over CAN for dynamically positioned ships.

The library in five names (imported on first use, so that ``import dphil`` stays cheap)::

    from dphil import load_scenario, simulate, run_hil, HilOptions, analyse_log

    sc = load_scenario("paper", ["run.duration_s=60"])
    res = simulate(sc, "self")                  # the closed loop in one process
    print(res.summary()["metrics"]["mae"])
    meter = analyse_log("out/hil/bus.log")      # bit-exact bus load of a log
    print(meter.report().data["total"]["load_pct"])

``examples/`` has one script per use; docs/architecture.md maps the packages.
"""

from __future__ import annotations

from typing import Any

__version__ = "0.1.0"

#: public name -> the module that defines it
_EXPORTS = {
    "load_scenario": "dphil.scenario",
    "Scenario": "dphil.scenario",
    "simulate": "dphil.run.sim",
    "RunResult": "dphil.run.sim",
    "run_hil": "dphil.run.hil",
    "HilOptions": "dphil.run.hil",
    "HilResult": "dphil.run.hil",
    "analyse_log": "dphil.busload.meter",
    "BusLoadMeter": "dphil.busload.meter",
    "measure_live": "dphil.busload.live",
    "DphilError": "dphil.errors",
}
__all__ = ["__version__", *_EXPORTS]


def __getattr__(name: str) -> Any:  # PEP 562: import on first use
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'dphil' has no attribute {name!r}")
    import importlib

    return getattr(importlib.import_module(module), name)

"""Parameter sweeps of the self-triggered scheme: a grid over the trigger parameters delta,
epsilon and D of eq. (24) (the same value on all 7 channels) x seeds x optional sea states.

Why: delta, epsilon and D trade bus load against station keeping; the paper shows one point
(delta 1, epsilon 0.1, D 0.1).  A sweep shows the whole trade-off and its Pareto front.

Each point is one :func:`dphil.run.sim.simulate` run, executed by
:func:`dphil.run.study_runs.run_point`, a top-level function taking plain data (policy, scenario
name or path, override strings, seed, duration) so that it pickles to a local process pool or to
Dask workers (the executor is :func:`dphil.run.study_runs.run_jobs`, shared with ``dphil
study``).  Results are sorted by the parameters, so the
same inputs give the same table whatever the executor and the completion order.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import asdict, dataclass
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np

from dphil.jsonio import write_text
from dphil.protocol.messages import CHANNELS
from dphil.run.study_runs import RunFigures, resolve_scenario, run_jobs, run_point

#: Nominal bit rate for the bus-load estimate, bit/s.
BITRATE = 250_000.0
#: Stuffing model of the estimate: worst case, an upper bound of the real frame length.
STUFFING = "worst"
#: The grid parameters, in sort order after the sea state.
PARAMS = ("delta", "epsilon", "d")


@dataclass(frozen=True, order=True)
class Point:
    """One grid point; ``hs_m`` None keeps the scenario's sea state.  Sorts by the fields."""

    hs_m: float | None
    delta: float
    epsilon: float
    d: float
    seed: int

    def overrides(self) -> list[str]:
        """Scenario overrides for this point (trigger values on all 7 channels)."""
        out = [f"trigger.{name}=[{', '.join([repr(getattr(self, name))] * len(CHANNELS))}]"
               for name in PARAMS]
        if self.hs_m is not None:
            out.append(f"environment.waves.hs_m={self.hs_m!r}")
        return out


def grid(deltas: Iterable[float], epsilons: Iterable[float], ds: Iterable[float],
         seeds: Iterable[int], hs: Iterable[float] | None = None) -> list[Point]:
    """The full grid, sorted, without duplicates."""
    hs_values: list[float | None] = [*sorted(set(hs))] if hs else [None]
    pts = {Point(h, float(de), float(ep), float(d), int(s))
           for h in hs_values for de in deltas for ep in epsilons for d in ds for s in seeds}
    return sorted(pts, key=_sort_key)


def _sort_key(p: Point) -> tuple:
    return (-math.inf if p.hs_m is None else p.hs_m, p.delta, p.epsilon, p.d, p.seed)


@cache
def command_frame_bits() -> int:
    """Bits on the wire of one command frame (DBC Cmd_p1: 11-bit ID, 4 data bytes), worst-case
    stuffing."""
    from dphil.canbus.codec import Codec
    from dphil.canbus.framebits import frame_bits

    cmsg = Codec.from_dbc().db.get_message_by_name("Cmd_p1")
    return frame_bits(cmsg.frame_id, bytes(cmsg.length), is_extended=cmsg.is_extended_frame,
                      stuffing=STUFFING)


def busload_pct(frames: int, duration_s: float, bits_per_frame: int | None = None,
                bitrate: float = BITRATE) -> float:
    """Mean load in % of ``frames`` command frames over ``duration_s``: bits / (rate x T)."""
    bits = command_frame_bits() if bits_per_frame is None else bits_per_frame
    return 100.0 * frames * bits / (bitrate * duration_s)


def flat_row(fig: RunFigures) -> dict[str, Any]:
    """A run's figures as one flat sweep.csv row (per-channel figures as tc_p1, ...)."""
    row: dict[str, Any] = {k: v for k, v in fig.items()
                           if k not in ("tc", "tti_min_s", "tti_max_s", "events")}
    row["busload_pct"] = busload_pct(fig["total_tx"], fig["duration_s"])
    for c in CHANNELS:
        row[f"tc_{c}"] = fig["tc"][c]
    for c in CHANNELS:
        row[f"tti_min_{c}_s"] = fig["tti_min_s"][c]
    return row


def run_sweep(scenario: str, points: Sequence[Point], base_overrides: Sequence[str] = (),
              duration_s: float | None = None, workers: int | None = None,
              scheduler: str | None = None,
              on_done: Callable[[], None] | None = None) -> list[dict[str, Any]]:
    """Run every point (process pool, or the Dask cluster at ``scheduler``); rows sorted."""
    scenario = resolve_scenario(scenario)
    jobs = [("self", scenario, [*base_overrides, *p.overrides()], p.seed, duration_s)
            for p in points]
    results = run_jobs(run_point, jobs, workers, scheduler, on_done)
    # the run's hs_m replaces the point's None
    return sort_rows([{**asdict(p), **flat_row(r)} for p, r in zip(points, results)])


def sort_rows(rows: Iterable[dict[str, Any]]) -> list[dict[str, Any]]:
    """Rows in parameter order: sea state, delta, epsilon, D, seed."""
    return sorted(rows, key=lambda r: (r["hs_m"], r["delta"], r["epsilon"], r["d"], r["seed"]))


def aggregate(rows: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per (sea state, delta, epsilon, D): mean and standard deviation over the seeds."""
    groups: dict[tuple, list[dict[str, Any]]] = {}
    for r in rows:
        groups.setdefault((r["hs_m"], r["delta"], r["epsilon"], r["d"]), []).append(r)
    out = []
    for (hs, de, ep, d), rs in sorted(groups.items()):
        agg: dict[str, Any] = {"hs_m": hs, "delta": de, "epsilon": ep, "d": d, "n_seeds": len(rs)}
        for key in ("total_tx", "busload_pct", "rms_position_m", "rms_heading_deg"):
            v = np.array([r[key] for r in rs], dtype=float)
            agg[f"{key}_mean"] = float(v.mean())
            agg[f"{key}_std"] = float(v.std(ddof=1)) if len(v) > 1 else 0.0
        out.append(agg)
    mark_pareto(out)
    return out


def pareto_front(points: Sequence[tuple[float, float]]) -> list[int]:
    """Indices of the non-dominated points (both coordinates minimised), by increasing x.

    A point is dominated if another is no worse in both coordinates and better in one; equal
    points do not dominate each other, so duplicates stay on the front together.
    """
    order = sorted(range(len(points)), key=lambda i: (points[i][0], points[i][1]))
    front: list[int] = []
    best_y = math.inf
    for i in order:
        if points[i][1] < best_y or (front and points[i] == points[front[-1]]):
            front.append(i)
            best_y = points[i][1]
    return front


def mark_pareto(agg: list[dict[str, Any]]) -> None:
    """Set ``pareto`` on each aggregated row: on the front of its sea state (load vs RMS)."""
    for hs in sorted({a["hs_m"] for a in agg}):
        rows = [a for a in agg if a["hs_m"] == hs]
        front = set(pareto_front([(a["total_tx_mean"], a["rms_position_m_mean"]) for a in rows]))
        for i, a in enumerate(rows):
            a["pareto"] = i in front


# --- outputs ----------------------------------------------------------------------------------


def columns() -> list[str]:
    """Column order of sweep.csv."""
    return (["hs_m", "delta", "epsilon", "d", "seed", "duration_s", "total_tx", "busload_pct",
             "mae_x_m", "mae_y_m", "mae_psi_deg", "rms_position_m", "rms_heading_deg",
             "mai_tau_u_N", "mai_tau_v_N", "mai_tau_r_Nm", "finite", "outside_paper_condition"]
            + [f"tc_{c}" for c in CHANNELS] + [f"tti_min_{c}_s" for c in CHANNELS])


def write_csv(path: Path, rows: Sequence[dict[str, Any]]) -> Path:
    """One row per point, full precision."""
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=columns(), extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow({k: ("" if v is None else v) for k, v in r.items()})
    return path


def _g(x: float | None, digits: int = 3) -> str:
    return "-" if x is None else f"{x:.{digits}g}" if abs(x) < 1e4 else f"{x:.0f}"


def markdown(doc: dict[str, Any]) -> str:
    """sweep.md: set-up, the Pareto front, the per-parameter means and the per-point table."""
    bus = doc["bus"]
    lines = [
        f"# Sweep of the self-triggered parameters on `{doc['scenario']}`",
        "",
        f"{len(doc['points'])} runs of {_g(doc['duration_s'], 4)} s: delta "
        f"{doc['grid']['delta']}, epsilon {doc['grid']['epsilon']}, D {doc['grid']['d']} (each on "
        f"all 7 channels), seeds {doc['grid']['seeds']}, Hs {doc['grid']['hs_m'] or 'scenario'}.",
        "",
        f"Bus load of the command channels: frames x {bus['bits_per_frame']} bits / "
        f"({bus['bitrate']:.0f} bit/s x duration); {bus['bits_per_frame']} bits is a command "
        f"frame (11-bit ID, 4 data bytes) with worst-case stuffing, so the load is an upper "
        f"bound. Sending all 7 channels every {doc['bus']['period_ref_s']:g} s would be "
        f"{bus['periodic_ref_pct']:.1f} %. RMS: last 100 s (or the whole run if shorter).",
        "",
        "## Pareto front (fewest frames vs smallest RMS position error, mean over seeds)",
        "",
        "| # | Hs m | delta | epsilon | D | frames | load % | RMS pos m | RMS heading deg |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for i, a in enumerate(doc["pareto"], 1):
        lines.append(f"| {i} | {_g(a['hs_m'])} | {a['delta']:g} | {a['epsilon']:g} | {a['d']:g} | "
                     f"{a['total_tx_mean']:.0f} | {a['busload_pct_mean']:.3f} | "
                     f"{a['rms_position_m_mean']:.3f} | {a['rms_heading_deg_mean']:.3f} |")
    lines += ["", "## Mean over seeds (* on the Pareto front)", "",
              "| Hs m | delta | epsilon | D | seeds | frames | sd | load % | RMS pos m | sd | "
              "RMS heading deg |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    for a in doc["aggregate"]:
        star = " *" if a["pareto"] else ""
        lines.append(f"| {_g(a['hs_m'])} | {a['delta']:g} | {a['epsilon']:g} | {a['d']:g}{star} | "
                     f"{a['n_seeds']} | {a['total_tx_mean']:.0f} | {a['total_tx_std']:.0f} | "
                     f"{a['busload_pct_mean']:.3f} | {a['rms_position_m_mean']:.3f} | "
                     f"{a['rms_position_m_std']:.3f} | {a['rms_heading_deg_mean']:.3f} |")
    lines += ["", "## Every run", "",
              "| Hs m | delta | epsilon | D | seed | frames | load % | MAE x m | MAE y m | "
              "MAE psi deg | RMS pos m | RMS psi deg | MAI u N | MAI v N | MAI r N m | "
              + " | ".join(f"TC {c}" for c in CHANNELS) + " | "
              + " | ".join(f"TTI_min {c} s" for c in CHANNELS) + " |",
              "|" + "---|" * (15 + 2 * len(CHANNELS))]
    for r in doc["points"]:
        cells = [_g(r["hs_m"]), f"{r['delta']:g}", f"{r['epsilon']:g}", f"{r['d']:g}",
                 str(r["seed"]), str(r["total_tx"]), f"{r['busload_pct']:.3f}",
                 *(f"{r[k]:.3f}" for k in ("mae_x_m", "mae_y_m", "mae_psi_deg",
                                           "rms_position_m", "rms_heading_deg")),
                 *(_g(r[k], 4) for k in ("mai_tau_u_N", "mai_tau_v_N", "mai_tau_r_Nm")),
                 *(str(r[f"tc_{c}"]) for c in CHANNELS),
                 *(_g(r[f"tti_min_{c}_s"]) for c in CHANNELS)]
        lines.append("| " + " | ".join(cells) + " |")
    lines.append("")
    return "\n".join(lines)


@dataclass(frozen=True)
class _Style:
    """How pareto.png draws a point: colour by ``color_by``, marker by ``other``, size by D."""

    color_by: str
    other: str
    colours: dict[float, Any]
    markers: dict[float, str]
    sizes: dict[float, float]

    @classmethod
    def of(cls, agg: Sequence[dict[str, Any]], color_by: str, cmap: Any) -> _Style:
        other = "epsilon" if color_by == "delta" else "delta"
        cvals = sorted({a[color_by] for a in agg})
        mvals = sorted({a[other] for a in agg})
        dvals = sorted({a["d"] for a in agg})
        shapes = "os^Dv<>pX*"
        return cls(color_by, other,
                   {v: cmap(i / max(1, len(cvals) - 1)) for i, v in enumerate(cvals)},
                   {v: shapes[i % len(shapes)] for i, v in enumerate(mvals)},
                   {v: 5.0 + 7.0 * i / max(1, len(dvals) - 1) for i, v in enumerate(dvals)})

    def legend(self, ax: Any) -> None:
        """Proxy artists naming the colours, the marker shapes and the sizes."""
        for v, c in self.colours.items():
            ax.plot([], [], "o", color=c, label=f"{self.color_by} {v:g}")
        for v, m in self.markers.items():
            ax.plot([], [], m, color="0.4", label=f"{self.other} {v:g}")
        for v, size in self.sizes.items():
            ax.plot([], [], "o", mfc="none", mec="k", ms=size, label=f"D {v:g}")


def _pareto_panel(ax: Any, rows: Sequence[dict[str, Any]], style: _Style) -> None:
    """One sea state: every point with its error bars, the front as a numbered step line."""
    for a in rows:
        ax.errorbar(a["total_tx_mean"], a["rms_position_m_mean"],
                    xerr=a["total_tx_std"], yerr=a["rms_position_m_std"],
                    fmt=style.markers[a[style.other]], ms=style.sizes[a["d"]],
                    color=style.colours[a[style.color_by]], mec="k", mew=0.4, ecolor="0.6",
                    elinewidth=0.8, capsize=2, alpha=0.9)
    front = sorted((a for a in rows if a["pareto"]), key=lambda a: a["total_tx_mean"])
    if front:
        xs = [a["total_tx_mean"] for a in front]
        ys = [a["rms_position_m_mean"] for a in front]
        ax.step(xs, ys, where="post", color="crimson", lw=1.2, label="Pareto front")
        for i, (x, y) in enumerate(zip(xs, ys), 1):
            ax.annotate(str(i), (x, y), textcoords="offset points",
                        xytext=(0, -13 if i % 2 else 7), ha="center", fontsize=7,
                        color="crimson")
    style.legend(ax)


def pareto_plot(path: Path, agg: Sequence[dict[str, Any]], duration_s: float,
                color_by: str = "delta") -> Path:
    """Frames (bus load) against last-100-s RMS position error, one panel per sea state.

    Points are means over seeds with one-standard-deviation error bars, coloured by ``color_by``
    (delta or epsilon); the marker shape gives the other one and the marker size D.  The front
    is a step line, its points numbered as in sweep.md.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import FuncFormatter

    plain = FuncFormatter(lambda v, _: f"{v:g}")
    hs_values = sorted({a["hs_m"] for a in agg})
    style = _Style.of(agg, color_by, plt.get_cmap("viridis"))
    k = busload_pct(1, duration_s)  # % per frame
    fig, axes = plt.subplots(1, len(hs_values), figsize=(7.5 * len(hs_values), 5.5),
                             squeeze=False)
    for ax, hs in zip(axes[0], hs_values):
        _pareto_panel(ax, [a for a in agg if a["hs_m"] == hs], style)
        ax.set_yscale("log")
        ax.yaxis.set_major_formatter(plain)
        ax.yaxis.set_minor_formatter(plain)
        ax.tick_params(axis="y", which="minor", labelsize=7)
        ax.set_xlabel("command frames in the run (bus load)")
        ax.set_ylabel("RMS position error, last 100 s [m]")
        title = "Bus load vs station keeping (mean over seeds)"
        ax.set_title(f"{title}, Hs {hs:g} m" if len(hs_values) > 1 else title, fontsize=10)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7, loc="best", ncol=2)
        sec = ax.secondary_xaxis("top", functions=(lambda f, k=k: f * k, lambda p, k=k: p / k))
        sec.set_xlabel(f"command-channel load at {BITRATE / 1e3:.0f} kbit/s [%] (worst-case "
                       f"stuffing)")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def sweep_document(scenario: str, rows: Sequence[dict[str, Any]], grid_spec: dict[str, Any],
                   duration_s: float, period_ref_s: float = 0.01) -> dict[str, Any]:
    """The sweep.json content: set-up, bus-load model, every run, means and the Pareto front."""
    agg = aggregate(rows)
    bits = command_frame_bits()
    per_s = len(CHANNELS) / period_ref_s
    return {
        "scenario": scenario,
        "trigger": "self",
        "duration_s": duration_s,
        "grid": grid_spec,
        "bus": {
            "bitrate": BITRATE,
            "stuffing": STUFFING,
            "bits_per_frame": bits,
            "frame": "Cmd_p1..Cmd_beta6: 11-bit ID, 4 data bytes",
            "period_ref_s": period_ref_s,
            "periodic_ref_pct": 100.0 * per_s * bits / BITRATE,
        },
        "points": list(rows),
        "aggregate": agg,
        "pareto": sorted((a for a in agg if a["pareto"]),
                         key=lambda a: (a["hs_m"], a["total_tx_mean"])),
    }


def write_outputs(out: Path, doc: dict[str, Any], color_by: str = "delta") -> list[Path]:
    """DIR/sweep.csv, sweep.json, sweep.md and pareto.png."""
    from dphil.jsonio import write_json

    out.mkdir(parents=True, exist_ok=True)
    return [write_csv(out / "sweep.csv", doc["points"]),
            write_json(out / "sweep.json", doc),
            _write_text(out / "sweep.md", markdown(doc)),
            pareto_plot(out / "pareto.png", doc["aggregate"], doc["duration_s"], color_by)]


def _write_text(path: Path, text: str) -> Path:
    write_text(path, text)
    return path

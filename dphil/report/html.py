"""A self-contained HTML report of a run directory: header, key results beside the paper's Tables 2
and 3, the figures (Fig. 1, 4a-c, 5, 6, 7) and, when present, the bus load and the comparison.

Why: a run directory holds JSON, NumPy and PNG files; a reviewer wants one page that opens
anywhere (no network, no extra files), so the images are base64 data URIs and the CSS is inline.
The bus-load section reuses :mod:`dphil.busload.report`'s page body and plot helpers.
"""

from __future__ import annotations

import base64
import html
import json
import logging
import re
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from dphil.busload.report import CSS, _f, _html_table, _png
from dphil.errors import ReportInputError, naming
from dphil.jsonio import write_text
from dphil.report.faults import faults_section
from dphil.report.paper import PAPER_TABLE2, PAPER_TABLE3, RUNS, fmt_number
from dphil.report.timing import timing_section
from dphil.run.schema import RunSummary

log = logging.getLogger(__name__)

#: Figure file stem prefix -> caption naming the paper's figure.
CAPTIONS: dict[str, str] = {
    "fig1": "Fig. 1 - backlash-like hysteresis loops of eq. (5) for v = gamma sin(2.3 t) "
            "(paper's Figure 1 parameters)",
    "fig4a": "Fig. 4a - trajectory of the ship in the horizontal plane towards the set point",
    "fig4b": "Fig. 4b - position and heading eta against the set point eta_d",
    "fig4c": "Fig. 4c - control forces tau and the environmental load",
    "fig5": "Fig. 5 - inter-transmission times of the self-triggered channels p1..p6, beta6",
    "fig6": "Fig. 6 - adaptive parameters lambda-hat",
    "fig7": "Fig. 7 - hysteresis input, self-triggered input and actual input of thruster 6",
}



def _b64(png: bytes) -> str:
    return base64.b64encode(png).decode("ascii")


def _figure(b64: str, caption: str) -> str:
    """A PNG (base64) as an inline data URI with its caption."""
    cap = html.escape(caption)
    return (f"<figure><img alt='{cap}' src='data:image/png;base64,{b64}'>"
            f"<figcaption>{cap}</figcaption></figure>")


def _caption(stem: str) -> str:
    for prefix in sorted(CAPTIONS, key=len, reverse=True):
        if stem.startswith(prefix):
            return CAPTIONS[prefix]
    return stem.replace("_", " ")


def _load_json(path: Path) -> Any:
    """A JSON file dphil wrote (an object), or None if there is none."""
    if not path.exists():
        return None
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError, RecursionError) as exc:
        raise ReportInputError(f"{path}: not a JSON file dphil wrote ({exc})") from None
    if not isinstance(data, dict):
        raise ReportInputError(f"{path}: not a JSON object as dphil writes it")
    return data


def _figure1_png(fig_dir: Path) -> bytes:
    """The run's Fig. 1 if it has one, else drawn by :func:`dphil.report.plots.figure1`."""
    existing = sorted(fig_dir.glob("fig1*.png"))
    if existing:
        return existing[0].read_bytes()
    from dphil.report.plots import figure1

    with tempfile.TemporaryDirectory() as tmp:
        return figure1(Path(tmp) / "fig1.png").read_bytes()


def header_section(s: dict[str, Any], description: str | None) -> str:
    """Scenario, trigger, seed, duration, wall time and real-time factor."""
    rtf = s.get("realtime_factor")
    rows = [
        ["scenario", s["scenario"]],
        ["trigger", s["trigger"] + (f" (period {s['period_s']:g} s)" if s.get("period_s") else "")],
        ["seed", s["seed"]],
        ["simulated", f"{s['duration_s']:.1f} s at dt {s['dt_s']:g} s"],
        ["wall time", f"{s['wall_s']:.2f} s"],
        ["real-time factor", "-" if rtf is None else f"{rtf:.0f}x"],
        ["transmissions", f"{s['total_transmissions']} command frames"],
    ]
    if description:
        rows.insert(1, ["description", description])
    if s.get("interrupted"):  # Ctrl-C or SIGTERM: the figures cover the steps done
        rows.insert(1, ["interrupted", f"stopped by a signal after {s['duration_s']:.2f} s; "
                                       "every figure here covers only the steps done"])
    for note in s.get("outside_paper_condition") or []:
        rows.append(["note", note])
    body = "".join(f"<tr><th>{html.escape(k)}</th><td>{html.escape(str(v))}</td></tr>"
                   for k, v in rows)
    return f"<table class='meta'>{body}</table>"


#: Table 2's rows as a reader names them (the machine keys stay in summary.json)
INDEX_LABELS = {"mae": "MAE, mean absolute error", "mai": "MAI, mean absolute input",
                "mtv": "MTV, mean total variation"}
ITEM_LABELS = {"x_m": "x, m", "y_m": "y, m", "psi_deg": "psi, deg", "tau_u_N": "tau_u (surge), N",
               "tau_v_N": "tau_v (sway), N", "tau_r_Nm": "tau_r (yaw), N m"}


def sig4(x: float | None) -> str:
    """4 significant digits, with thousands separators from 1,000 up (no exponents)."""
    if x is None:
        return "-"
    if abs(x) >= 1000.0:
        return f"{x:,.0f}"
    return f"{x:#.4g}".rstrip(".")


def results_section(s: dict[str, Any]) -> str:
    """Station keeping, Table 2 (MAE, MAI, MTV) with the paper's values, boundedness."""
    m = s["metrics"]
    sk = m["station_keeping"]
    parts = [
        "<h2>Key results</h2>",
        f"<h3>Station keeping over the last {sk['window_s']:.0f} s</h3>",
        _html_table(["", "RMS", "max"], [
            ["position error m", f"{sk['rms_position_m']:.3f}", f"{sk['max_position_m']:.3f}"],
            ["heading error deg", f"{sk['rms_heading_deg']:.3f}", f"{sk['max_heading_deg']:.3f}"],
        ]),
        "<h3>Table 2: performance (paper: proposed algorithm)</h3>",
        _html_table(["index", "item", "paper", "this run"], [
            [INDEX_LABELS[idx], ITEM_LABELS[item], sig4(pv), sig4(m[idx][item])]
            for idx in ("mae", "mai", "mtv") for item, pv in PAPER_TABLE2[idx].items()
        ]),
    ]
    b = s.get("bounded")
    if b:
        parts.append(
            f"<p class='note'>All signals finite: {b['finite']}; lambda-hat in "
            f"[{b['lambda_hat_min']:.3f}, {b['lambda_hat_max']:.3f}]; max |W-hat| "
            f"{b['w_hat_norm_max']:.4f}. The paper's values are for its own (unpublished) "
            f"thruster layout and gains.</p>")
    return "\n".join(parts)


def channel_section(s: dict[str, Any]) -> str:
    """Table 3: TC, TTI_min, TTI_max per channel, the paper's beside ours."""
    ours = {c["name"]: c for c in s["channels"]}
    rows = []
    for ch, (tc, tmax, tmin) in PAPER_TABLE3.items():
        c = ours.get(ch, {})
        rows.append([ch, tc, f"{tmin:.2f}", f"{tmax:.2f}", c.get("tc", "-"),
                     _f(c.get("tti_min_s")), _f(c.get("tti_max_s"))])
    rows.append(["total", sum(v[0] for v in PAPER_TABLE3.values()), "", "",
                 s["total_transmissions"], "", ""])
    parts = ["<h2>Communication (Table 3)</h2>",
             _html_table(["channel", "paper TC", "paper TTI_min s", "paper TTI_max s", "TC",
                          "TTI_min s", "TTI_max s"], rows)]
    if s.get("frames"):
        parts.append("<p class='note'>Messages published per node: " + html.escape(
            ", ".join(f"{k} {v}" for k, v in sorted(s["frames"].items()))) + ".</p>")
    return "\n".join(parts)


def figures_section(fig_dir: Path) -> str:
    """Fig. 1 and the run's fig*.png, each with a caption naming the paper's figure."""
    parts = ["<h2>Figures</h2>", _figure(_b64(_figure1_png(fig_dir)), CAPTIONS["fig1"])]
    for p in sorted(fig_dir.glob("fig*.png")):
        if not p.stem.startswith("fig1"):
            parts.append(_figure(_b64(p.read_bytes()), _caption(p.stem)))
    return "\n".join(parts)


def busload_table(data: dict[str, Any]) -> str:
    """The bus load as the terminal table (a report without figures)."""
    from dphil.busload.report import format_table

    return f"<h2>Bus load</h2><pre>{html.escape(format_table(data))}</pre>"


def busload_section(data: dict[str, Any]) -> str:
    """The bus-load report's page body (tables, load per channel) plus the load over time."""
    from dphil.busload.meter import BusLoadReport
    from dphil.busload.report import render_html

    page = render_html(BusLoadReport(data), title="Bus load")
    body = page.split("<body>", 1)[1].rsplit("</body>", 1)[0]
    body = re.sub(r"^\s*<h1>[^<]*</h1>", "", body)  # its title: the section's heading says it
    body = re.sub(r"<(/?)h[12]>", r"<\1h3>", body)
    parts = ["<h2>Bus load</h2>", body]
    tl = data.get("timeline")
    if tl and tl.get("load_pct"):
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(8, 3))
        ax.plot([i * tl["bin_s"] for i in range(len(tl["load_pct"]))], tl["load_pct"], lw=0.8)
        ax.set_xlabel("time since start [s]")
        ax.set_ylabel(f"load % per {tl['bin_s']:g} s bin")
        ax.set_title("Load over time")
        parts.append(_figure(_png(fig), "Bus load over time (all traffic)"))
    return "\n".join(parts)


def _position_error(run_dir: Path, s: RunSummary) -> tuple[Any, Any] | None:
    """(t, horizontal distance from the set point in m) of a run directory, decimated."""
    import zipfile
    import zlib

    import numpy as np

    from dphil.report.plots import envelope

    path = run_dir / "timeseries.npz"
    try:
        # the file is ours to close: numpy leaves it open when the archive is damaged
        with open(path, "rb") as fh, np.load(fh) as z:
            t, eta = z["t_s"], z["plant__eta"]
            ref = z["eta_d"] if "eta_d" in z.files else None  # a moving set point
        x_d, y_d = (ref[:, 0], ref[:, 1]) if ref is not None else s.get("eta_d",
                                                                         [0.0, 0.0])[:2]
        return envelope(t, np.hypot(eta[:, 0] - x_d, eta[:, 1] - y_d))
    except (OSError, KeyError, ValueError, IndexError, EOFError, TypeError,  # (a bare .npy)
            zipfile.BadZipFile, zlib.error) as exc:
        # the figure goes without this run's line, and says so
        log.warning("%s: cannot read the run's position (%s): its line is left out of the "
                    "comparison figure", path, exc if str(exc) else type(exc).__name__)
        return None


def compare_figure(out_dir: Path, summaries: Mapping[str, RunSummary]) -> str:
    """The runs overlaid: distance from the set point, and command frames sent over time."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax0, ax1) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    for r in [r for r in RUNS if r in summaries]:
        err = _position_error(out_dir / r, summaries[r])
        if err is not None:
            ax0.plot(*err, lw=0.9, label=r)
        times = _tx_times(out_dir / r / "transmissions.csv")
        if times:  # held flat from the last frame to the end of the run
            end = max(times[-1], float(summaries[r]["duration_s"]))
            ax1.step([*times, end], [*range(1, len(times) + 1), len(times)], where="post",
                     lw=1.0, label=r)
    ax0.set_ylabel("distance from set point, m")
    ax0.legend(fontsize=8)
    ax1.set_yscale("log")
    ax1.set_ylabel("command frames sent")
    ax1.set_xlabel("t, s")
    for ax in (ax0, ax1):
        ax.grid(True, alpha=0.3)
    ax0.set_title("Self-triggered against the baselines")
    fig.tight_layout()
    return _figure(_png(fig), "The runs of the comparison overlaid: distance from the set "
                   "point (top) and cumulative command frames, log scale (bottom)")


def _tx_times(path: Path) -> list[float]:
    """The send times of transmissions.csv (empty if the file is missing)."""
    try:
        with open(path, encoding="utf-8") as fh:
            next(fh, None)
            return [float(line.split(",", 1)[0]) for line in fh if line.strip()]
    except (OSError, ValueError):
        return []


def faithful_section(faithful: RunSummary, tuned: RunSummary | None) -> str:
    """The paper-faithful loop's Tables 2 and 3 beside the paper's and the tuned loop's."""
    from dphil.report.paper import faithful_rows

    rows = [[r.table, r.item, r.paper, r.tuned, r.faithful]
            for r in faithful_rows(faithful, tuned)]
    return "\n".join([
        "<h2>Paper-faithful loop: chi_1 = 0.01 s of eq. (39) behind a DGNSS and the DP "
        "filter</h2>",
        f"<p>Scenario <code>{html.escape(faithful['scenario'])}</code>, self-triggered, seed "
        f"{faithful['seed']}, {faithful['duration_s']:.0f} s. The tuned loop (scenario "
        "<code>paper</code>) feeds the exact position every 10 ms to the observer with "
        "chi_1 = 2 s; see docs/paper-notes.md.</p>",
        _html_table(["table", "item", "paper", "tuned loop", "paper-faithful"], rows),
    ])


def compare_section(summaries: Mapping[str, RunSummary]) -> str:
    """The self-triggered scheme against the baselines of ``dphil compare``."""
    rows = []
    for r in [r for r in RUNS if r in summaries]:
        s = summaries[r]
        m = s["metrics"]
        sk = m["station_keeping"]
        rows.append([r, s["total_transmissions"], f"{sk['rms_position_m']:.3f}",
                     f"{sk['rms_heading_deg']:.3f}", *(fmt_number(m["mae"][k]) for k in
                                                       ("x_m", "y_m", "psi_deg")),
                     *(fmt_number(m["mtv"][k]) for k in ("tau_u_N", "tau_v_N", "tau_r_Nm")),
                     fmt_number(s.get("period_s"))])
    return "\n".join([
        "<h2>Self-triggered against baselines</h2>",
        _html_table(["run", "frames", "RMS pos m", "RMS heading deg", "MAE x m", "MAE y m",
                     "MAE psi deg", "MTV u N", "MTV v N", "MTV r N m", "period s"], rows),
    ])


def _description(name: str) -> str | None:
    from dphil.config import ConfigError
    from dphil.scenario import load_scenario

    try:
        return load_scenario(name).description or None
    except ConfigError:
        return None


def render(out_dir: Path, title: str | None = None, plots: bool | None = None) -> str:
    """The report page for run directory ``out_dir`` as HTML text; ``plots`` False (default:
    whether the run drew its figures) leaves out every figure, so no matplotlib is needed."""
    out_dir = Path(out_dir)
    summary = _load_json(out_dir / "summary.json")
    comparison = _load_json(out_dir / "compare.json")
    fig_dir = out_dir
    if summary is None and comparison:  # a `dphil compare` directory: the self run leads
        summary = comparison.get("self") or next(iter(comparison.values()))
        fig_dir = out_dir / summary["trigger"]
    if summary is None:
        raise FileNotFoundError(f"{out_dir}: no summary.json or compare.json to report on")
    if plots is None:
        plots = any(fig_dir.glob("fig*.png"))
    if comparison:
        others = ", ".join(r for r in comparison if r != "self")
        title = title or (f"dphil compare: {summary['scenario']}, seed {summary['seed']}: "
                          f"self-triggered against {others}")
    title = title or (f"dphil run: {summary['scenario']}, {summary['trigger']}-triggered, "
                      f"seed {summary['seed']}")
    parts = [
        "<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>",
        f"<title>{html.escape(title)}</title><style>{CSS}</style></head><body>",
        f"<h1>{html.escape(title)}</h1>",
        header_section(summary, _description(summary["scenario"])),
        results_section(summary),
        channel_section(summary),
    ]
    if comparison:
        parts.append(compare_section(comparison))
        if plots:
            parts.append(compare_figure(out_dir, comparison))
        tuned = _load_json(out_dir / "tuned-paper" / "summary.json")
        if tuned is not None and "self" in comparison:
            parts.append(faithful_section(comparison["self"], tuned))
    parts.append(timing_section(summary))
    parts.append(faults_section(summary))
    busload = _load_json(out_dir / "busload.json")
    if busload:
        parts.append(busload_section(busload) if plots else busload_table(busload))
    parts.append(figures_section(fig_dir) if plots else
                 "<h2>Figures</h2><p class='note'>Run without figures (--no-plots).</p>")
    parts.append("</body></html>")
    return "\n".join(parts)


def write_report(out_dir: Path, title: str | None = None, plots: bool | None = None) -> Path:
    """Write ``out_dir/report.html`` (self-contained) from what the directory holds."""
    path = Path(out_dir) / "report.html"
    try:
        page = render(out_dir, title, plots)
    except ReportInputError:
        raise
    except (KeyError, TypeError, AttributeError, IndexError, ValueError) as exc:  # other shape
        raise ReportInputError(f"{out_dir}: its summary.json / compare.json / busload.json "
                               f"are not what dphil writes (missing or wrong {exc})") from None
    with naming(path):  # a full disk names the page
        write_text(path, page)
    return path

"""Bus-load reports: terminal table, JSON, self-contained HTML with plots, and the comparison
of two runs (computed in :mod:`dphil.busload.comparison`).

Why: the figures of :mod:`dphil.busload.meter` are read by people (table, HTML with load per
channel, load over time and inter-arrival histograms) and by scripts (JSON); comparing a
self-triggered run against a periodic one is the point of the exercise, so it has its own table.
"""

from __future__ import annotations

import base64
import html
import io
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from dphil.busload import jsonout
from dphil.busload.results import BusLoadReport, ComparisonRow
from dphil.jsonio import write_text

#: bars in the load-per-channel chart (the busiest; the others as one bar)
MAX_CHART_CHANNELS = 30
#: inter-arrival histograms (of the channels with the most frames); the tables list every ID
MAX_HISTOGRAMS = 16


def _f(value: float | None, fmt: str = "{:.2f}") -> str:
    return "-" if value is None else fmt.format(value)


def _ms(value: float | None) -> str:
    return "-" if value is None else f"{value * 1e3:.2f}"


def _r(value: float | None) -> str:
    """A ratio with 3 significant digits (14 / 3000 is 0.00467, not 0.00)."""
    if value is None:
        return "-"
    return f"{value:.3g}" if value < 1000 else f"{value:,.0f}"


def format_table(data: Mapping[str, Any]) -> str:
    """Terminal table: one row per CAN ID, then totals with and without sim-only traffic."""
    w = data["windows_s"][0]
    lines = [
        f"bitrate {data['bitrate']:.0f} bit/s, stuffing {data['stuffing']}, "
        f"duration {data['duration_s']:.3f} s, peak over {w:g} s windows",
        f"{'ID':>10} {'name':<20} {'chan':<16} {'frames':>8} {'bits':>10} {'fr/s':>8} "
        f"{'load%':>7} {'peak%':>7} {'min ms':>8} {'mean ms':>8} {'max ms':>8} {'jit ms':>7}",
    ]
    for r in data["ids"]:
        iv = r["interval_s"]
        mark = "*" if r["sim_only"] else ""
        lines.append(
            f"{r['id_hex']:>10} {r['name'][:20]:<20} {(r['channel'] + mark)[:16]:<16} "
            f"{r['frames']:>8} {r['bits']:>10} {_f(r['frames_per_s'], '{:.1f}'):>8} "
            f"{_f(r['load_pct']):>7} {_f(r['peak_load_pct']):>7} {_ms(iv['min']):>8} "
            f"{_ms(iv['mean']):>8} {_ms(iv['max']):>8} {_ms(iv['jitter_s']):>7}"
        )
    for label, key in (
        ("total", "total"),
        ("operational", "operational"),
        ("sim only*", "sim_only"),
    ):
        t = data[key]
        peaks = ", ".join(f"{k} {_f(v['load_pct'])}%" for k, v in t["peak"].items())
        lines.append(
            f"{label:>12}: {t['frames']} frames, {t['bits']} bits, "
            f"load {_f(t['load_pct'])}%, peak {peaks}"
        )
    lines.append(
        f"error frames: {data['error_frames']}, bad lines: {data['bad_lines']}, "
        f"listener errors: {data['listener_errors']}"
    )
    if "rx_dropped" in data:
        lines.append(_rx_line(data["rx_dropped"]))
    return "\n".join(lines)


def _rx_line(dropped: int | None) -> str:
    """What the listening socket's receive queue lost (live on SocketCAN)."""
    if dropped is None:
        return "receive queue: drops not counted (this kernel cannot say)"
    if dropped:
        return (f"DROPPED: {dropped} frames lost in the receive queue (the reader fell "
                "behind): not in any figure")
    return "receive queue: no frame dropped"


def to_json(data: Mapping[str, Any]) -> str:
    """The report as JSON text: ``json.dumps(data, indent=2, allow_nan=False)``, written a
    column at a time (:mod:`dphil.busload.jsonout`)."""
    return jsonout.dumps(data)


def format_comparison(rows: Sequence[ComparisonRow], label_a: str, label_b: str) -> str:
    """Terminal table of :func:`compare`."""
    lines = [
        f"A = {label_a}",
        f"B = {label_b}",
        f"{'channel':<16} {'frames A':>9} {'frames B':>9} {'A/B':>7} "
        f"{'load% A':>8} {'load% B':>8} {'A/B':>7}",
    ]
    for r in rows:
        lines.append(
            f"{r['channel'][:16]:<16} {r['frames_a']:>9} {r['frames_b']:>9} "
            f"{_r(r['frames_ratio']):>7} {_f(r['load_pct_a']):>8} {_f(r['load_pct_b']):>8} "
            f"{_r(r['load_ratio']):>7}"
        )
    return "\n".join(lines)


# --- HTML -------------------------------------------------------------------------------------


def _png(fig: Any) -> str:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90, bbox_inches="tight")
    import matplotlib.pyplot as plt

    plt.close(fig)
    return base64.b64encode(buf.getvalue()).decode("ascii")


def top_channels(chans: Sequence[Mapping[str, Any]], limit: int,
                 key: str = "load_pct") -> tuple[list[Mapping[str, Any]], list[Mapping[str, Any]]]:
    """(the ``limit`` channels with the highest ``key``, in their table order; the others)."""
    if len(chans) <= limit:
        return list(chans), []
    ranked = sorted(range(len(chans)), key=lambda i: -(chans[i][key] or 0.0))
    shown = set(ranked[:limit])
    return ([c for i, c in enumerate(chans) if i in shown],
            [c for i, c in enumerate(chans) if i not in shown])


def _channel_chart(plt: Any, chans: list[dict[str, Any]], bitrate: float) -> Any:
    """Mean load per channel on a log scale, so that the self-triggered command channels
    (hundredths of a percent) are as readable as the 100-Hz position frames; each bar labelled.
    Beyond :data:`MAX_CHART_CHANNELS` channels, the busiest and one bar for the others."""
    shown, rest = top_channels(chans, MAX_CHART_CHANNELS)
    names = [c["channel"] for c in shown]
    loads = [c["load_pct"] or 0.0 for c in shown]
    colors = ["tab:gray" if c["sim_only"] else "tab:blue" for c in shown]
    if rest:
        names.append(f"{len(rest)} others")
        loads.append(sum(c["load_pct"] or 0.0 for c in rest))
        colors.append("tab:orange")
    fig, ax = plt.subplots(figsize=(max(6.0, 0.42 * len(names) + 2), 3.8))
    ax.bar(names, [v if v > 0 else float("nan") for v in loads], color=colors)
    if any(v > 0 for v in loads):
        ax.set_yscale("log")
    for x, v in enumerate(loads):
        if v > 0:
            ax.annotate(f"{v:.3g}", (x, v), ha="center", va="bottom", fontsize=6,
                        xytext=(0, 1), textcoords="offset points", rotation=90)
    ax.set_ylabel("mean load % (log scale)")
    title = f"Load per channel at {bitrate:.0f} bit/s (grey: simulation only)"
    if rest:
        title += f"\nthe {len(shown)} busiest of {len(chans)} channels; orange: the others together"
    ax.set_title(title)
    ax.tick_params(axis="x", rotation=90)
    ax.margins(y=0.25)
    return fig


def _histogram(ax: Any, gaps_ms: np.ndarray) -> None:
    """Inter-arrival histogram with plain millisecond ticks; intervals that are all equal (a
    cyclic message) are said in words instead of an empty-looking bar."""
    lo, hi = float(gaps_ms.min()), float(gaps_ms.max())
    if hi - lo <= 1e-6 * max(1.0, abs(hi)):
        ax.text(0.5, 0.5, f"all {len(gaps_ms)} intervals\n{lo:.2f} ms", ha="center",
                va="center", transform=ax.transAxes, fontsize=9)
        ax.set_xticks([])
        ax.set_yticks([])
        return
    ax.hist(gaps_ms, bins=40)
    ax.ticklabel_format(axis="both", style="plain", useOffset=False)
    ax.tick_params(labelsize=7)
    ax.set_xlabel("ms", fontsize=7)


def _plots(report: BusLoadReport) -> list[tuple[str, str]]:
    """(title, base64 PNG) for load per channel, load over time, inter-arrival histograms."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    data = report.data
    out = []
    chans = data["channels"]
    out.append(("Load per channel", _png(_channel_chart(plt, chans, data["bitrate"]))))

    if len(report.timeline_t):
        fig, ax = plt.subplots(figsize=(8, 3))
        ax.plot(report.timeline_t, report.timeline_load, lw=0.8, label="total")
        ax.plot(report.timeline_t, report.timeline_operational, lw=0.8, label="operational")
        bin_s = data.get("timeline", {}).get("bin_s", data["windows_s"][0])
        ax.set_xlabel("time since start [s]")
        ax.set_ylabel(f"load % per {bin_s:g} s bin")
        ax.legend()
        ax.set_title("Load over time")
        out.append(("Load over time", _png(fig)))

    busiest, _ = top_channels(chans, MAX_HISTOGRAMS, key="frames")
    hist = [(c["channel"], report.intervals[c["channel"]]) for c in busiest
            if len(report.intervals.get(c["channel"], ())) > 0]
    if hist:
        ncol = 4
        nrow = (len(hist) + ncol - 1) // ncol
        fig, axes = plt.subplots(nrow, ncol, figsize=(12, 2.2 * nrow), squeeze=False)
        for ax, (name, gaps) in zip(axes.flat, hist, strict=False):
            _histogram(ax, np.asarray(gaps) * 1e3)
            ax.set_title(name, fontsize=9)
        for ax in list(axes.flat)[len(hist) :]:
            ax.axis("off")
        title = "Inter-arrival time histograms [ms]"
        if len(chans) > len(hist):
            title += f" of the {len(hist)} channels with the most frames (of {len(chans)})"
        fig.suptitle(title)
        fig.subplots_adjust(hspace=0.75, wspace=0.3)  # fixed: tight_layout costs a second
        out.append(("Inter-arrival histograms", _png(fig)))
    return out


def _html_table(headers: list[str], rows: list[list[Any]]) -> str:
    head = "".join(f"<th>{html.escape(h)}</th>" for h in headers)
    body = "".join(
        "<tr>" + "".join(f"<td>{html.escape(str(c))}</td>" for c in row) + "</tr>" for row in rows
    )
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


_ID_HEADERS = [
    "ID",
    "name",
    "channel",
    "frames",
    "bits",
    "frames/s",
    "load %",
    "peak %",
    "min ms",
    "mean ms",
    "max ms",
    "jitter ms",
    "TC",
]
#: what a report measured on a bus (not from a log) names as its source
LIVE_SOURCE = "the bus itself (measured live)"
#: the style of every dphil page (this one and dphil.report.html's run report)
CSS = (
    "body{font-family:sans-serif;margin:1.5em auto;max-width:70em;color:#222}"
    "h1{font-size:1.6em}h2{border-bottom:1px solid #ccc;padding-bottom:2px;margin-top:1.6em}"
    "table{border-collapse:collapse;font-size:0.85em;margin:0.5em 0}"
    "td,th{border:1px solid #ccc;padding:2px 6px;text-align:right}th{background:#eee}"
    "td:first-child,th:first-child{text-align:left}"
    "figure{margin:1em 0}figcaption{font-size:0.9em;color:#444}img{max-width:100%}"
    ".meta td{text-align:left}.note{font-size:0.85em;color:#555}"
)
_STYLE = f"<style>{CSS}</style></head><body>"


def _ids_table(d: Mapping[str, Any]) -> str:
    rows = [
        [
            r["id_hex"],
            r["name"],
            r["channel"] + (" (sim)" if r["sim_only"] else ""),
            r["frames"],
            r["bits"],
            _f(r["frames_per_s"], "{:.1f}"),
            _f(r["load_pct"], "{:.3f}"),
            _f(r["peak_load_pct"], "{:.3f}"),
            _ms(r["interval_s"]["min"]),
            _ms(r["interval_s"]["mean"]),
            _ms(r["interval_s"]["max"]),
            _ms(r["interval_s"]["jitter_s"]),
            r.get("TC", ""),
        ]
        for r in d["ids"]
    ]
    return _html_table(_ID_HEADERS, rows)


def _totals_table(d: Mapping[str, Any]) -> str:
    rows: list[list[Any]] = [
        [
            key,
            d[key]["frames"],
            d[key]["bits"],
            _f(d[key]["load_pct"], "{:.3f}"),
            ", ".join(f"{k}: {_f(v['load_pct'], '{:.3f}')}" for k, v in d[key]["peak"].items()),
        ]
        for key in ("total", "operational", "sim_only")
    ]
    return _html_table(["traffic", "frames", "bits", "load %", "peak load %"], rows)


def _comparison_html(rows: Sequence[ComparisonRow], label_a: str, label_b: str) -> list[str]:
    table = _html_table(
        ["channel", "frames A", "frames B", "A/B", "load % A", "load % B", "A/B"],
        [
            [
                r["channel"],
                r["frames_a"],
                r["frames_b"],
                _r(r["frames_ratio"]),
                _f(r["load_pct_a"], "{:.3f}"),
                _f(r["load_pct_b"], "{:.3f}"),
                _r(r["load_ratio"]),
            ]
            for r in rows
        ],
    )
    title = f"<h2>Comparison: A = {html.escape(label_a)}, B = {html.escape(label_b)}</h2>"
    return [title, table]


def _head_html(d: Mapping[str, Any], title: str) -> list[str]:
    rx = ""
    if "rx_dropped" in d:  # live on SocketCAN; a loss in bold red
        text = html.escape(_rx_line(d["rx_dropped"])) + "."
        rx = "<br>" + (f"<b style='color:#b00'>{text}</b>" if d["rx_dropped"] else text)
    return [
        "<!DOCTYPE html><html><head><meta charset='utf-8'>",
        f"<title>{html.escape(title)}</title>",
        _STYLE,
        f"<h1>{html.escape(title)}</h1>",
        f"<p>Sources: {html.escape(', '.join(d['sources']) or LIVE_SOURCE)}<br>"
        f"Nominal bitrate {d['bitrate']:.0f} bit/s; stuffing: {html.escape(d['stuffing_model'])}"
        f"<br>{html.escape(d['fd_model'])}<br>Duration {d['duration_s']:.3f} s; peak load over "
        f"sliding windows of {', '.join(f'{w:g} s' for w in d['windows_s'])}.<br>"
        f"Error frames {d['error_frames']}, bad log lines {d['bad_lines']}.{rx}</p>",
    ]


def render_html(
    report: BusLoadReport,
    title: str = "dphil bus load",
    comparison: tuple[Sequence[ComparisonRow], str, str] | None = None,
) -> str:
    """A self-contained HTML page (plots embedded as base64 PNG)."""
    d = report.data
    parts = _head_html(d, title)
    parts += ["<h2>Totals</h2>", _totals_table(d), "<h2>Per CAN ID</h2>", _ids_table(d)]
    if comparison is not None:
        parts += _comparison_html(*comparison)
    for name, png in _plots(report):
        parts.append(f"<h2>{html.escape(name)}</h2><img alt='{html.escape(name)}' ")
        parts.append(f"src='data:image/png;base64,{png}'>")
    if d["bad_line_examples"]:
        items = "".join(f"<li>{html.escape(x)}</li>" for x in d["bad_line_examples"])
        parts.append(f"<h2>Bad log lines</h2><ul>{items}</ul>")
    parts.append("</body></html>")
    return "\n".join(parts)


def write_html(path: str | Path, report: BusLoadReport, **kwargs: Any) -> None:
    """Write :func:`render_html` to ``path``."""
    write_text(path, render_html(report, **kwargs))  # whole or not at all, named

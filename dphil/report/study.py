"""study.html: the study of ``dphil study`` as one self-contained page in the style of
report.html (inline CSS, the fronts figure as a data URI): set-up, verdict per scenario, metric
and budget with the bootstrap intervals, and each policy's front with its spread across seeds.

It reads DIR/study.json and DIR/fronts.png; it never runs a simulation.
"""

from __future__ import annotations

import html
import json
from pathlib import Path
from typing import Any

from dphil.busload.report import _html_table
from dphil.jsonio import write_text
from dphil.report.html import CSS, _b64, _figure
from dphil.run.study_md import METRIC_NAMES, verdict_line


def _ci(iv: dict[str, Any]) -> str:
    if iv["value"] is None:
        return "-"
    return f"{iv['value']:.3f} [{iv['ci_low']:.3f}, {iv['ci_high']:.3f}]"


def setup_section(doc: dict[str, Any]) -> str:
    """Scenarios, seeds, grids, budgets and the method."""
    spec = doc["spec"]
    rows = [["scenarios", ", ".join(spec["scenarios"])],
            ["seeds", ", ".join(map(str, spec["seeds"]))],
            ["duration", "each scenario's" if spec["duration_s"] is None
             else f"{spec['duration_s']:g} s"],
            ["runs", str(len(doc["runs"]))],
            ["budgets (frames)", ", ".join(map(str, doc["budgets"]))]]
    rows += [[f"{pol} grid", f"{len(labels)} configs: " + "; ".join(labels)]
             for pol, labels in doc["grid"].items()]
    rows += [[k.replace("_", " "), v] for k, v in doc["method"].items()]
    body = "".join(f"<tr><th>{html.escape(k)}</th><td>{html.escape(v)}</td></tr>"
                   for k, v in rows)
    return f"<h2>Set-up</h2><table class='meta'>{body}</table>"


def verdict_section(doc: dict[str, Any]) -> str:
    """One table per scenario and metric: front values with intervals and the comparisons."""
    pols = list(doc["grid"])
    parts = ["<h2>Verdict at equal budget</h2>",
             "<p class='note'>Each cell: the policy's front value at the budget with its 95 % "
             "bootstrap interval (seeds resampled, paired across policies). A comparison is "
             "resolved when the interval of the difference excludes zero.</p>"]
    groups: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for v in doc["verdicts"]:
        groups.setdefault((v["scenario"], v["metric"]), []).append(v)
    for (scenario, metric), vs in groups.items():
        rows = [[v["budget"], *(_ci(v["values"][p]) for p in pols), v["lowest"] or "-",
                 "; ".join(verdict_line(c) for c in v["comparisons"])] for v in vs]
        parts += [f"<h3>{html.escape(scenario)}: "
                  f"{html.escape(METRIC_NAMES.get(metric, metric))}</h3>",
                  _html_table(["budget", *pols, "lowest", "comparisons"], rows)]
    return "\n".join(parts)


def fronts_section(doc: dict[str, Any], png: bytes | None) -> str:
    """The figure, then each front's configurations with their spread across seeds."""
    parts = ["<h2>Pareto fronts</h2>"]
    if png:
        parts.append(_figure(_b64(png), "Each policy's front of frames against error, mean "
                                        "over seeds, with its 95 % bootstrap band"))
    for f in doc["fronts"]:
        rows = [[p["config"], f"{p['frames_mean']:.0f}", f"{p['frames_sd']:.0f}",
                 f"{p['error_mean']:.3f}", f"{p['error_sd']:.3f}", f"{p['error_min']:.3f}",
                 f"{p['error_max']:.3f}"] for p in f["points"]]
        parts += [f"<h3>{html.escape(f['scenario'])}, {html.escape(f['policy'])}: "
                  f"{html.escape(METRIC_NAMES.get(f['metric'], f['metric']))} "
                  f"({len(f['points'])} of {f['configs']} configs on the front)</h3>",
                  _html_table(["config", "frames", "sd", "error", "sd", "min", "max"], rows)]
    return "\n".join(parts)


def render_study(doc: dict[str, Any], png: bytes | None = None,
                 title: str = "dphil study: does self-triggering pay?") -> str:
    """The study page as HTML text."""
    n_out = sum(r["outside_paper_condition"] for r in doc["runs"])
    return "\n".join([
        "<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>",
        f"<title>{html.escape(title)}</title><style>{CSS}</style></head><body>",
        f"<h1>{html.escape(title)}</h1>",
        setup_section(doc),
        verdict_section(doc),
        fronts_section(doc, png),
        f"<p class='note'>{n_out} of {len(doc['runs'])} runs use a delta outside the paper's "
        f"condition 0 &lt; delta &lt; 1 (flagged in study.json, not excluded).</p>",
        "</body></html>",
    ])


def write_study_html(out_dir: Path) -> Path:
    """Write ``out_dir/study.html`` from ``out_dir/study.json`` (and fronts.png if present)."""
    out_dir = Path(out_dir)
    src = out_dir / "study.json"
    if not src.exists():
        raise FileNotFoundError(f"{out_dir}: no study.json to report on")
    png = out_dir / "fronts.png"
    page = render_study(json.loads(src.read_text()), png.read_bytes() if png.exists() else None)
    path = out_dir / "study.html"
    write_text(path, page)
    return path

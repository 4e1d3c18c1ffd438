"""What a run's figures draw, taken from its traces once and decimated: :class:`FigureData`.

Time series are decimated (:func:`envelope`: the first, last, smallest and largest sample of
each of ``MAX_POINTS / 2`` equal slices, in time order), which look the same as the full series
at the figures' resolution (a 7-inch axis at 100 dpi is ~600 pixels; a 300-s run has 30,000
samples, a 24-h run 8.6 million); one trace is read at a time.  The result is small (at most
a few MB, whatever the run's length; what one figure draws, less) and plain (numpy arrays,
floats, strings), so figures can be drawn from it in other processes
(:mod:`dphil.report.figpool`).  numpy only: no matplotlib here.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field, replace

import numpy as np

from dphil.protocol.messages import CHANNELS
from dphil.run.sim import RunResult

__all__ = ["MAX_POINTS", "FigureData", "Line", "envelope", "figure_data", "stride",
           "wrap_gaps"]

#: At most this many points per plotted line (2 per slice: its minimum and maximum); a 7-inch
#: axis at 100 dpi has ~600 pixel columns, so each gets ~6 slices.
MAX_POINTS = 8000

Line = tuple[np.ndarray, np.ndarray]


def envelope(t: np.ndarray, y: np.ndarray, max_points: int = MAX_POINTS) -> Line:
    """``(t, y)`` decimated to at most ``max_points`` points that draw the same line: the
    series is cut into equal slices, each keeps its smallest and largest sample, in time order
    (so spikes and steps stay), and the first and last samples stay.  A NaN in a slice is
    kept (a gap, as in the full series)."""
    n = len(y)
    if n <= max_points:
        return t, y
    bins = max(1, max_points // 2 - 1)  # 2 points per slice, and room for the ends
    m = -(-n // bins)  # samples per slice
    full = n // m * m
    starts = np.arange(0, full, m)
    rows = y[:full].reshape(-1, m)
    picks = [np.array([0, n - 1]), starts + np.argmin(rows, axis=1),
             starts + np.argmax(rows, axis=1)]
    if full < n:  # the last, shorter slice
        rest = y[full:]
        picks.append(full + np.array([np.argmin(rest), np.argmax(rest)]))
    idx = np.unique(np.concatenate(picks))
    return t[idx], y[idx]


def stride(n: int, max_points: int = MAX_POINTS) -> np.ndarray:
    """Every k-th index of ``n`` (and the last) so that at most ``max_points`` remain: for
    curves that are not functions of time (the trajectory), which are smooth at 100 Hz."""
    step = max(1, -(-n // max_points))
    idx = np.arange(0, n, step)
    return idx if n == 0 or idx[-1] == n - 1 else np.append(idx, n - 1)


def wrap_gaps(t: np.ndarray, deg: np.ndarray, jump_deg: float = 180.0) -> Line:
    """An angle series in degrees with a NaN between samples that jump by more than
    ``jump_deg`` (a wrap at +-180 deg), so that the wrap is a gap, not a vertical line."""
    cut = np.flatnonzero(np.abs(np.diff(deg)) > jump_deg) + 1
    return (np.insert(t.astype(float), cut, np.nan), np.insert(deg.astype(float), cut, np.nan))


@dataclass(frozen=True)
class FigureData:
    """A run's figures' inputs: decimated lines by name, and the few scalars they show."""

    trigger: str
    #: the constant set point [x m, y m, psi deg]
    eta_d: tuple[float, float, float]
    #: the set points [x m, y m, psi deg], (m, 3): the first, then each move's target
    set_points: np.ndarray
    #: the ship's path, (n, 2) [x m, y m], every k-th sample
    path_xy: np.ndarray
    #: per channel: (instant s, time since the channel's previous transmission s) of each
    #: transmission but the first, decimated as the lines are
    intervals: dict[str, Line]
    #: decimated (t s, y) lines by name (see :func:`figure_data`)
    lines: dict[str, list[Line]] = field(default_factory=dict)
    #: whether the set point moves (then ``lines["eta_d"]`` holds it)
    moving: bool = False

    def only(self, names: Iterable[str]) -> FigureData:
        """The same data with only what one figure draws: the lines ``names``, and the path
        and the intervals only if ``names`` has "path_xy" or "intervals"."""
        keep = set(names)
        return replace(self, lines={k: v for k, v in self.lines.items() if k in keep},
                       path_xy=self.path_xy if "path_xy" in keep else self.path_xy[:1],
                       intervals=self.intervals if "intervals" in keep else {})


def _columns(traces: Mapping[str, np.ndarray], t: np.ndarray, key: str,
             cols: tuple[int, ...] | None = None, scale: float = 1.0) -> list[Line]:
    """Decimated (t, y) per column of trace ``key`` (all columns, or ``cols``), y x ``scale``."""
    arr = traces[key]
    if arr.ndim == 1:
        arr = arr[:, None]
    out = []
    for i in range(arr.shape[1]) if cols is None else cols:
        y = arr[:, i] * scale if scale != 1.0 else arr[:, i]
        out.append(envelope(t, y))
    return out


def _attitude_lines(res: RunResult, t: np.ndarray) -> dict[str, list[Line]]:
    """x, y, psi (deg) of the ship, and the moving set point drawn on the ship's heading
    branch (no 360-degree jumps), if it moves."""
    eta = res.traces["plant.eta"]
    psi = np.degrees(eta[:, 2])
    lines = {"eta": [envelope(t, eta[:, 0]), envelope(t, eta[:, 1]), envelope(t, psi)]}
    moving = res.moving_eta_d()
    if moving is not None:
        psi_d = psi + (moving[:, 2] - psi + 180.0) % 360.0 - 180.0
        lines["eta_d"] = [envelope(t, moving[:, 0]), envelope(t, moving[:, 1]),
                          envelope(t, psi_d)]
    return lines


def figure_data(res: RunResult) -> FigureData:
    """Everything the run figures of :mod:`dphil.report.plots` draw, decimated."""
    tr, t = res.traces, res.time_s
    deg = 180.0 / np.pi
    lines = _attitude_lines(res, t)
    lines["tau"] = _columns(tr, t, "plant.tau")
    lines["env"] = _columns(tr, t, "plant.d_w", scale=-1.0)
    lines["lambda_hat"] = _columns(tr, t, "controller.lambda_hat")
    lines["pitch6"] = [*_columns(tr, t, "controller.omega", (5,)),
                       *_columns(tr, t, "controller.held", (5,)), *_columns(tr, t, "ecu6.u_p")]
    lines["bearing6"] = [wrap_gaps(*line) for line in (
        *_columns(tr, t, "controller.omega", (6,), deg),
        *_columns(tr, t, "controller.held", (6,), deg),
        *_columns(tr, t, "ecu6.bearing", scale=deg))]
    eta = tr["plant.eta"]
    moves = res.scenario.schedule().moves
    eta_d = res.scenario.run.eta_d
    times = {ch: np.asarray(v, dtype=float) for ch, v in res.channel_times().items()}
    return FigureData(
        trigger=res.trigger,
        eta_d=(float(eta_d[0]), float(eta_d[1]), float(eta_d[2])),
        set_points=np.array([eta_d, *(m.end for m in moves)], dtype=float),
        path_xy=np.ascontiguousarray(eta[stride(len(eta))][:, :2]),
        intervals={ch: envelope(times[ch][1:], np.diff(times[ch])) for ch in CHANNELS},
        lines=lines, moving="eta_d" in lines)

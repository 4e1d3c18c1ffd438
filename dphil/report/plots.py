"""PNG figures in the spirit of the paper's Figures 1 and 4-7, from a run's traces.

What each figure draws is taken from the traces first, decimated (:mod:`dphil.report.figdata`);
the drawing functions here only draw it, so they can run in other processes
(:mod:`dphil.report.figpool`).  matplotlib is imported by the drawing functions only, so
importing this module (and ``dphil.report``) stays cheap.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from dphil.jsonio import whole_or_none
from dphil.model import hysteresis
from dphil.protocol.messages import CHANNELS
from dphil.report.figdata import (
    MAX_POINTS,
    FigureData,
    envelope,
    figure_data,
    stride,
    wrap_gaps,
)
from dphil.run.sim import RunResult

if TYPE_CHECKING:
    from matplotlib.figure import Figure


__all__ = ["FIGURES", "MAX_POINTS", "STATIC", "draw", "draw_all", "envelope", "figure1",
           "run_figures", "start_figures", "stride", "wrap_gaps"]


def _pyplot() -> Any:
    """matplotlib.pyplot on the Agg backend (no display needed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt

def figure1(path: Path, xi: float = 12.0, zeta: float = 0.105, k_p: float = 1.5) -> Path:
    """Figure 1: backlash-like hysteresis loops for v = gamma sin(2.3 t), u(0) = 0."""
    plt = _pyplot()
    t = np.linspace(0.0, 2 * np.pi / 2.3 * 3, 3000)
    # one panel per amplitude: the loops share their branches, so overlaid they hide each other
    fig, axs = plt.subplots(1, 3, figsize=(10, 3.8), sharex=True, sharey=True)
    for ax, gamma in zip(axs, (1.0, 2.0, 3.0)):
        v = gamma * np.sin(2.3 * t)
        ax.plot(v, hysteresis.response(v, 0.0, xi, zeta, k_p), lw=1.2)
        ax.set_title(f"gamma = {gamma:g}", fontsize=10)
        ax.set_xlabel("v_p")
        ax.grid(True, alpha=0.3)
    axs[0].set_ylabel("u_p")
    fig.suptitle(f"Backlash-like hysteresis, eq. (5) (xi={xi:g}, zeta={zeta:g}, k_p={k_p:g})")
    return _save(fig, path, dpi=110)


#: Fixed margins of the run figures (fractions of the figure; tight_layout's for the paper
#: run, with room for 6-character tick labels): laying out with tight_layout costs a third of
#: drawing a figure, and these figures' text does not change with the run.
MARGINS: dict[str, dict[str, float]] = {
    "fig4a_trajectory.png": {"left": 0.14, "right": 0.97, "bottom": 0.117, "top": 0.927},
    "fig4b_eta.png": {"left": 0.12, "right": 0.979, "bottom": 0.097, "top": 0.939,
                      "hspace": 0.15},
    "fig4c_tau.png": {"left": 0.157, "right": 0.979, "bottom": 0.097, "top": 0.939,
                      "hspace": 0.238},
    "fig5_trigger_intervals.png": {"left": 0.1, "right": 0.979, "bottom": 0.058, "top": 0.964,
                                   "hspace": 0.2},
    "fig6_lambda_hat.png": {"left": 0.09, "right": 0.979, "bottom": 0.145, "top": 0.909},
    "fig7_inputs.png": {"left": 0.119, "right": 0.979, "bottom": 0.151, "top": 0.939,
                        "hspace": 0.308},
}


def _save(fig: Figure, path: Path, dpi: int = 100) -> Path:
    """Lay out (:data:`MARGINS`, else tight_layout), write and close ``fig``: to a ``.part``
    file first, renamed when complete (a run stopped while drawing leaves no truncated PNG)."""
    margins = MARGINS.get(path.name)
    if margins is not None:
        fig.subplots_adjust(**margins)
    else:
        fig.tight_layout()
    try:
        with whole_or_none(path) as part:
            fig.savefig(part, dpi=dpi, format="png")
    finally:
        _pyplot().close(fig)
    return path


def _trajectory(plt: Any, d: FigureData, path: Path) -> Path:
    """Fig. 4a: the ship's path in the horizontal plane, the set point(s) and the start."""
    xy, targets = d.path_xy, d.set_points
    fig, ax = plt.subplots(figsize=(5.5, 5.0))
    ax.plot(xy[:, 1], xy[:, 0], lw=1.2, label="ship")
    ax.plot(targets[:, 1], targets[:, 0], "r*", ms=12,
            label="set point" if len(targets) == 1 else "set points")
    ax.plot([xy[0, 1]], [xy[0, 0]], "ko", label="start")
    ax.set_xlabel("y (east), m")
    ax.set_ylabel("x (north), m")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    ax.legend()
    ax.set_title(f"Trajectory ({d.trigger})")
    return _save(fig, path)


def _attitude(plt: Any, d: FigureData, path: Path) -> Path:
    """Fig. 4b: x, y, psi against time, with the set point (moving, if it moves)."""
    fig, axs = plt.subplots(3, 1, figsize=(7, 6), sharex=True)
    for i, (ax, label) in enumerate(zip(axs, ("x, m", "y, m", "psi, deg"))):
        ax.plot(*d.lines["eta"][i], lw=1.0, label="ship")
        if d.moving:
            ax.plot(*d.lines["eta_d"][i], color="r", ls="--", lw=0.8, label="set point")
        else:
            ax.axhline(d.eta_d[i], color="r", ls="--", lw=0.8, label="set point")
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    axs[0].legend(loc="upper right", fontsize=8)
    axs[-1].set_xlabel("t, s")
    axs[0].set_title("Attitude eta")
    return _save(fig, path)


def _forces(plt: Any, d: FigureData, path: Path) -> Path:
    """Fig. 4c: thrust tau against the environment's force, per degree of freedom."""
    fig, axs = plt.subplots(3, 1, figsize=(7, 6), sharex=True)
    tau, env = d.lines["tau"], d.lines["env"]
    for i, (ax, lab) in enumerate(zip(axs, ("tau_u, N", "tau_v, N", "tau_r, N m"))):
        ax.plot(*tau[i], lw=0.8, label="thrust")
        ax.plot(*env[i], lw=0.6, alpha=0.7, label="-environment")
        ax.set_ylabel(lab)
        ax.grid(True, alpha=0.3)
    axs[0].legend(loc="upper right", fontsize=8)
    axs[-1].set_xlabel("t, s")
    axs[0].set_title("Control forces tau")
    return _save(fig, path)


def _intervals(plt: Any, d: FigureData, path: Path) -> Path:
    """Fig. 5: the inter-transmission time of each channel at each of its instants."""
    fig, axs = plt.subplots(len(CHANNELS), 1, figsize=(7, 10), sharex=True)
    for ax, ch in zip(axs, CHANNELS):
        t, tti = d.intervals[ch]
        if len(t):
            ax.stem(t, tti, markerfmt=".", basefmt=" ")
        ax.set_ylabel(f"{ch}, s", fontsize=8)
        ax.grid(True, alpha=0.3)
    axs[-1].set_xlabel("t, s")
    axs[0].set_title("Inter-transmission time per channel (Fig. 5)")
    return _save(fig, path)


def _adaptive(plt: Any, d: FigureData, path: Path) -> Path:
    """Fig. 6: the adaptive parameters lambda-hat of eq. (33)."""
    fig, ax = plt.subplots(figsize=(7, 4))
    names = ["1", "2", "3", "4", "5", "6x", "6y"]
    for i, (t, lam) in enumerate(d.lines["lambda_hat"]):
        ax.plot(t, lam, lw=0.9, label=f"lambda-hat {names[i]}")
    ax.set_xlabel("t, s")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, ncol=4)
    ax.set_title("Adaptive parameters (Fig. 6)")
    return _save(fig, path)


def _inputs(plt: Any, d: FigureData, path: Path) -> Path:
    """Fig. 7: thruster 6's control law, self-triggered and actual (hysteresis) inputs."""
    fig, axs = plt.subplots(2, 1, figsize=(7, 6.0), sharex=True)
    for line, lw, label in zip(d.lines["pitch6"], (0.7, 1.0, 0.9),
                               ("omega_p6 (control law)", "v_p6 (self-triggered)",
                                "u_p6 (hysteresis output)")):
        axs[0].plot(*line, lw=lw, label=label)
    axs[0].set_ylabel("thruster 6 pitch ratio")
    for line, lw, label in zip(d.lines["bearing6"], (0.7, 1.0, 0.9),
                               ("beta6 (control law)", "beta6 (self-triggered)",
                                "beta6 (actual)")):
        axs[1].plot(*line, lw=lw, label=label)
    axs[1].set_ylabel("bearing, deg")
    axs[1].set_xlabel("t, s")
    for ax in axs:  # legends below each axis, off the data
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7, ncol=3, loc="upper center", bbox_to_anchor=(0.5, -0.12)
                  if ax is axs[0] else (0.5, -0.25), frameon=False)
    axs[0].set_title("Hysteresis input, self-triggered input and actual input (Fig. 7)")
    return _save(fig, path)


Draw = Callable[[Any, FigureData, Path], Path]

#: Each run figure: file name -> (drawing function, the parts of FigureData it draws: names of
#: its ``lines``, and "path_xy" or "intervals").
FIGURES: dict[str, tuple[Draw, tuple[str, ...]]] = {
    "fig1_hysteresis.png": (lambda plt, d, path: figure1(path), ()),
    "fig4a_trajectory.png": (_trajectory, ("path_xy",)),
    "fig4b_eta.png": (_attitude, ("eta", "eta_d")),
    "fig4c_tau.png": (_forces, ("tau", "env")),
    "fig5_trigger_intervals.png": (_intervals, ("intervals",)),
    "fig6_lambda_hat.png": (_adaptive, ("lambda_hat",)),
    "fig7_inputs.png": (_inputs, ("pitch6", "bearing6")),
}


#: The figures of FIGURES that draw no run data (drawn while a run goes on, see figpool).
STATIC = ("fig1_hysteresis.png",)


def draw(name: str, data: FigureData | None, out: Path) -> Path:
    """Draw run figure ``name`` (a key of :data:`FIGURES`) from ``data`` into ``out/name``
    (``data`` may be None for the STATIC ones)."""
    fn, _ = FIGURES[name]
    if data is None and name not in STATIC:
        raise ValueError(f"figure {name} draws a run: it needs the run's FigureData")
    return fn(_pyplot(), data, out / name)  # type: ignore[arg-type]


class Drawers(Protocol):
    """What draws figures elsewhere (dphil.report.figpool.FigurePool)."""

    def start(self, data: FigureData, out: Path) -> Callable[[], list[Path]]:
        """Start drawing every figure of FIGURES; the function returned waits for the files."""
        ...


def run_figures(res: RunResult, out: Path, pool: Drawers | None = None) -> list[Path]:
    """Figures 1 and 4-7 for one run: hysteresis, trajectory, eta, tau, trigger intervals,
    lambda-hat, inputs; drawn by ``pool``'s processes if given, else here."""
    return start_figures(res, out, pool)()


def start_figures(res: RunResult, out: Path,
                  pool: Drawers | None = None) -> Callable[[], list[Path]]:
    """Start drawing :func:`run_figures`: with a ``pool``, its workers draw while the caller
    goes on; the returned function waits and gives the files (without a pool, it draws)."""
    out.mkdir(parents=True, exist_ok=True)
    data = figure_data(res)
    if pool is not None:
        return pool.start(data, out)
    return lambda: draw_all(data, out)


def draw_all(data: FigureData, out: Path) -> list[Path]:
    """Every figure of :data:`FIGURES`, drawn here, in order."""
    return [draw(name, data, out) for name in FIGURES]

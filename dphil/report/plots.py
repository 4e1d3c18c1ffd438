"""PNG figures in the spirit of the paper's Figures 1 and 4-7, from a run's traces."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from dphil.model import hysteresis
from dphil.protocol.messages import CHANNELS
from dphil.run.sim import RunResult


def figure1(path: Path, xi: float = 12.0, zeta: float = 0.105, k_p: float = 1.5) -> Path:
    """Figure 1: backlash-like hysteresis loops for v = gamma sin(2.3 t), u(0) = 0."""
    t = np.linspace(0.0, 2 * np.pi / 2.3 * 3, 3000)
    fig, ax = plt.subplots(figsize=(5.5, 4.5))
    for gamma in (1.0, 2.0, 3.0):
        v = gamma * np.sin(2.3 * t)
        u = hysteresis.response(v, 0.0, xi, zeta, k_p)
        ax.plot(v, u, label=f"gamma = {gamma:g}")
    ax.set_xlabel("v_p")
    ax.set_ylabel("u_p")
    ax.set_title(f"Backlash-like hysteresis (xi={xi:g}, zeta={zeta:g}, k_p={k_p:g})")
    ax.grid(True, alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _save(fig: plt.Figure, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def run_figures(res: RunResult, out: Path) -> list[Path]:
    """Figures 4-7 for one run: trajectory, eta, tau, trigger intervals, lambda-hat, inputs."""
    out.mkdir(parents=True, exist_ok=True)
    tr = res.traces
    t = res.time_s
    eta = tr["plant.eta"]
    eta_d = res.scenario.run.eta_d
    files = []

    fig, ax = plt.subplots(figsize=(5.5, 5.0))
    ax.plot(eta[:, 1], eta[:, 0], lw=1.2, label="ship")
    ax.plot([eta_d[1]], [eta_d[0]], "r*", ms=12, label="set point")
    ax.plot([eta[0, 1]], [eta[0, 0]], "ko", label="start")
    ax.set_xlabel("y (east), m")
    ax.set_ylabel("x (north), m")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    ax.legend()
    ax.set_title(f"Trajectory ({res.trigger})")
    files.append(_save(fig, out / "fig4a_trajectory.png"))

    fig, axs = plt.subplots(3, 1, figsize=(7, 6), sharex=True)
    labels = ("x, m", "y, m", "psi, deg")
    for i, ax in enumerate(axs):
        y = np.degrees(eta[:, 2]) if i == 2 else eta[:, i]
        ax.plot(t, y, lw=1.0)
        ax.axhline(eta_d[i], color="r", ls="--", lw=0.8)
        ax.set_ylabel(labels[i])
        ax.grid(True, alpha=0.3)
    axs[-1].set_xlabel("t, s")
    axs[0].set_title("Attitude eta")
    files.append(_save(fig, out / "fig4b_eta.png"))

    fig, axs = plt.subplots(3, 1, figsize=(7, 6), sharex=True)
    tau = tr["plant.tau"]
    for i, (ax, lab) in enumerate(zip(axs, ("tau_u, N", "tau_v, N", "tau_r, N m"))):
        ax.plot(t, tau[:, i], lw=0.8, label="thrust")
        ax.plot(t, -tr["plant.d_w"][:, i], lw=0.6, alpha=0.7, label="-environment")
        ax.set_ylabel(lab)
        ax.grid(True, alpha=0.3)
    axs[0].legend(loc="upper right", fontsize=8)
    axs[-1].set_xlabel("t, s")
    axs[0].set_title("Control forces tau")
    files.append(_save(fig, out / "fig4c_tau.png"))

    fig, axs = plt.subplots(len(CHANNELS), 1, figsize=(7, 10), sharex=True)
    times = res.channel_times()
    for ax, ch in zip(axs, CHANNELS):
        ts = np.asarray(times[ch])
        if len(ts) > 1:
            ax.stem(ts[1:], np.diff(ts), markerfmt=".", basefmt=" ")
        ax.set_ylabel(f"{ch}, s", fontsize=8)
        ax.grid(True, alpha=0.3)
    axs[-1].set_xlabel("t, s")
    axs[0].set_title("Inter-transmission time per channel (Fig. 5)")
    files.append(_save(fig, out / "fig5_trigger_intervals.png"))

    fig, ax = plt.subplots(figsize=(7, 4))
    lam = tr["controller.lambda_hat"]
    names = ["1", "2", "3", "4", "5", "6x", "6y"]
    for i in range(lam.shape[1]):
        ax.plot(t, lam[:, i], lw=0.9, label=f"lambda-hat {names[i]}")
    ax.set_xlabel("t, s")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, ncol=4)
    ax.set_title("Adaptive parameters (Fig. 6)")
    files.append(_save(fig, out / "fig6_lambda_hat.png"))

    fig, axs = plt.subplots(2, 1, figsize=(7, 5.5), sharex=True)
    omega = tr["controller.omega"]
    held = tr["controller.held"]
    axs[0].plot(t, omega[:, 5], lw=0.7, label="omega_p6 (control law)")
    axs[0].plot(t, held[:, 5], lw=1.0, label="v_p6 (self-triggered)")
    axs[0].plot(t, tr["ecu6.u_p"], lw=0.9, label="u_p6 (hysteresis output)")
    axs[0].set_ylabel("thruster 6")
    axs[0].legend(fontsize=8)
    axs[0].grid(True, alpha=0.3)
    axs[1].plot(t, np.degrees(omega[:, 6]), lw=0.7, label="beta6 (control law)")
    axs[1].plot(t, np.degrees(held[:, 6]), lw=1.0, label="beta6 (self-triggered)")
    axs[1].plot(t, np.degrees(tr["ecu6.bearing"]), lw=0.9, label="beta6 (actual)")
    axs[1].set_ylabel("bearing, deg")
    axs[1].set_xlabel("t, s")
    axs[1].legend(fontsize=8)
    axs[1].grid(True, alpha=0.3)
    axs[0].set_title("Hysteresis input, self-triggered input and actual input (Fig. 7)")
    files.append(_save(fig, out / "fig7_inputs.png"))
    return files

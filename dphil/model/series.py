"""The environment's sums of harmonics on the whole time grid (wind gusts, wave elevation and
drift envelope), computed a block of instants at a time.

Two blocks run at once: numpy's cos, products and sums let go of the GIL, so the second core
works too.  Each block is computed exactly as it would be alone, so the series are the same,
bit for bit, with any number of threads.
"""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor

import numpy as np

__all__ = ["PRECOMPUTE_THREADS", "TIME_CHUNK", "sum_cos", "wave_series"]

#: Instants per block (bounds memory, not physics).
TIME_CHUNK = 4096
#: Threads of the precomputation (this machine class has 2 cores).
PRECOMPUTE_THREADS = 2


def _blocks(n: int, fill: Callable[[int, int], None]) -> None:
    """``fill(k0, k1)`` for each block [k0, k1) of ``n`` instants, PRECOMPUTE_THREADS at once."""
    starts = range(0, n, TIME_CHUNK)
    if len(starts) < 2 or PRECOMPUTE_THREADS < 2:
        for k0 in starts:
            fill(k0, min(n, k0 + TIME_CHUNK))
        return
    with ThreadPoolExecutor(max_workers=PRECOMPUTE_THREADS) as pool:
        for _ in pool.map(lambda k0: fill(k0, min(n, k0 + TIME_CHUNK)), starts):
            pass


def sum_cos(t_s: np.ndarray, omega: np.ndarray, phase: np.ndarray,
            amp: np.ndarray) -> np.ndarray:
    """sum_i amp_i cos(omega_i t + phase_i) at each instant of ``t_s``."""
    out = np.empty_like(t_s)

    def fill(k0: int, k1: int) -> None:
        out[k0:k1] = (np.cos(np.outer(t_s[k0:k1], omega) + phase) * amp).sum(axis=1)

    _blocks(t_s.size, fill)
    return out


def wave_series(t_s: np.ndarray, omega: np.ndarray, phase: np.ndarray, amp: np.ndarray,
                amp_r: np.ndarray | None, half_rho_g: float) -> tuple[np.ndarray, np.ndarray]:
    """(wave elevation at the origin, Newman slow-drift envelope) at each instant of ``t_s``;
    without reflected amplitudes ``amp_r`` the envelope is left unset (np.empty)."""
    eta = np.empty_like(t_s)
    env = np.empty_like(t_s)

    def fill(k0: int, k1: int) -> None:
        theta = np.outer(t_s[k0:k1], omega) + phase
        cos_t = np.cos(theta)
        eta[k0:k1] = (cos_t * amp).sum(axis=1)  # first-order elevation: sum a_i cos(theta_i)
        if amp_r is not None:
            # Newman's approximation T_ij = sqrt(T_ii T_jj):
            # F(t) = 0.5 rho g |sum a_i R_i exp(i theta_i)|^2
            re = (cos_t * amp_r).sum(axis=1)
            im = (np.sin(theta) * amp_r).sum(axis=1)
            env[k0:k1] = half_rho_g * (re * re + im * im)

    _blocks(t_s.size, fill)
    return eta, env

"""Convergence of the lumped N-DOF drill string's natural frequencies with N.

The lumped model (sim_c ``ss_dsn_chain``) discretises two uniform steel tubes in
series, drill pipe then BHA, driven at the top by the kinematic top drive (speed
drive: a fixed end for the modes) and free at the bit (the bit-rock friction is
not in the linear modes). The continuous version of that string has exact
frequencies: in each tube theta'' = (rho / G) d2theta/dt2, so with the wave
number kappa = omega sqrt(rho / G) and the common material of both tubes,

    pipe  (fixed at the top):  theta = A sin(kappa x)
    BHA   (free at the bit):   theta = B cos(kappa (L_bha - y))

and continuity of angle and of torque G Ip dtheta/dx at the joint give

    Ip_pipe cos(kappa L_pipe) cos(kappa L_bha) - Ip_bha sin(kappa L_pipe) sin(kappa L_bha) = 0,

i.e. tan(kappa L_pipe) tan(kappa L_bha) = Ip_pipe / Ip_bha. Its roots are the
reference the lumped frequencies are compared with (the largest N only when the
continuous reference does not apply, e.g. with the PI drive, where the top is
an inertia on the PI's spring).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq

from .sim import DSNParams, Model

__all__ = ["ConvergenceStudy", "continuous_freqs", "convergence_study", "settled_n"]


def _polar_moment(od: float, bore: float) -> float:
    """Polar second moment of area of a tube, m^4."""
    return math.pi / 32.0 * (od**4 - bore**4)


def continuous_freqs(p: DSNParams, n_modes: int = 3) -> np.ndarray:
    """The first ``n_modes`` natural frequencies (rad/s) of the continuous
    fixed-free pipe + BHA string of ``p`` (speed drive; see the module docstring)."""
    if p.drive != Model(p).lib.SS_DRIVE_SPEED:
        raise ValueError("the continuous reference needs the speed drive (a fixed top end)")
    ip1 = _polar_moment(p.od_pipe, p.id_pipe)
    ip2 = _polar_moment(p.od_bha, p.id_bha)
    c = math.sqrt(p.shear_modulus / p.density)  # torsional wave speed, m/s
    l1, l2 = p.L_pipe, p.L_bha

    def g(w: float) -> float:
        return ip1 * math.cos(w * l1 / c) * math.cos(w * l2 / c) \
            - ip2 * math.sin(w * l1 / c) * math.sin(w * l2 / c)

    # g has no poles; two roots are at least ~pi c / (2 (l1 + l2)) apart only in
    # the uniform case, so scan much finer than the shorter tube's quarter wave
    step = math.pi * c / (l1 + l2) / 400.0
    roots: list[float] = []
    a, ga = step * 1e-3, g(step * 1e-3)
    while len(roots) < n_modes:
        b = a + step
        gb = g(b)
        if ga == 0.0:
            roots.append(a)
        elif ga * gb < 0.0:
            roots.append(brentq(g, a, b, xtol=1e-12, rtol=1e-14))
        a, ga = b, gb
    return np.array(roots[:n_modes])


def settled_n(n: np.ndarray, rel_error: np.ndarray, tol: float) -> int | None:
    """Smallest N from which |rel_error| stays <= tol for every larger N of the
    study (None if it never does; nan errors count as not settled)."""
    bad = ~(np.abs(np.asarray(rel_error, dtype=np.float64)) <= tol)
    if bad[-1]:
        return None
    last_bad = np.flatnonzero(bad)
    return int(n[last_bad[-1] + 1]) if last_bad.size else int(n[0])


@dataclass(frozen=True)
class ConvergenceStudy:
    """Natural frequencies of the lumped string against N.

    Attributes:
        n: numbers of lumped inertias (n_dof) studied.
        freqs_rad_s: (len(n), n_modes) the lowest frequencies from the C model
            (Model.natural_freqs), rad/s; nan where N has fewer modes.
        reference_rad_s: (n_modes,) the reference frequencies, rad/s.
        reference: "continuous" (exact, module docstring) or "largest_n".
        rel_error: (len(n), n_modes) (freq - reference) / reference, -.
        tolerances: relative tolerances of ``settled``, -.
        settled: {mode number (1-based): {tol: N or None}} (see settled_n).
    """

    n: np.ndarray
    freqs_rad_s: np.ndarray
    reference_rad_s: np.ndarray
    reference: str
    rel_error: np.ndarray
    tolerances: tuple[float, ...]
    settled: dict[int, dict[float, int | None]]

    def to_dict(self) -> dict:
        """JSON-ready summary (frequencies also in Hz)."""
        return {
            "n_dof": self.n.tolist(),
            "reference": self.reference,
            "reference_rad_s": self.reference_rad_s.tolist(),
            "reference_hz": (self.reference_rad_s / (2 * np.pi)).tolist(),
            "freqs_rad_s": [[None if np.isnan(v) else float(v) for v in row]
                            for row in self.freqs_rad_s],
            "rel_error": [[None if np.isnan(v) else float(v) for v in row]
                          for row in self.rel_error],
            "settled_n": {f"mode_{m}": {f"{tol:g}": n for tol, n in d.items()}
                          for m, d in self.settled.items()},
        }


def convergence_study(
    params: DSNParams | None = None,
    n_min: int = 2,
    n_max: int = 40,
    n_modes: int = 3,
    tolerances: tuple[float, ...] = (0.01, 0.005),
) -> ConvergenceStudy:
    """Lowest ``n_modes`` natural frequencies of DSNParams(n_dof=N), N = n_min..n_max
    (everything else from ``params``, default DSNParams()), against the
    continuous string (speed drive) or else the largest N."""
    base = params if params is not None else DSNParams()
    if n_max <= n_min:
        raise ValueError(f"n_max ({n_max}) must exceed n_min ({n_min})")
    n = np.arange(int(n_min), int(n_max) + 1)
    freqs = np.full((n.size, n_modes), np.nan)
    for i, k in enumerate(n):
        p = DSNParams(**{**base.to_dict(), "n_dof": int(k)})
        w = Model(p).natural_freqs()[:n_modes]
        freqs[i, : w.size] = w
    try:
        ref, kind = continuous_freqs(base, n_modes), "continuous"
    except ValueError:
        ref, kind = freqs[-1].copy(), "largest_n"
    rel = (freqs - ref) / ref
    settled = {m + 1: {tol: settled_n(n, rel[:, m], tol) for tol in tolerances}
               for m in range(n_modes)}
    return ConvergenceStudy(n, freqs, ref, kind, rel, tuple(tolerances), settled)

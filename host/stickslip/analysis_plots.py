"""Figures of the analysis: one function per figure, arrays or analysis results
in, a PNG at ``path`` out (parent directories created; matplotlib Agg).

Sweep-derived figures take plain arrays so that any sweep runner can feed them:

* severity_curve:      param (P,), severity (P,) [+ a second curve (Q,), (Q,)]
* severity_map / severity_surface: x (nx,), y (ny,), severity (ny, nx), optional
  stick_fraction (ny, nx): rows follow y, columns follow x (numpy meshgrid's
  default "xy" indexing)
* bifurcation_diagram: param (P,) and a list of P 1-D arrays (the extrema or
  Poincare samples of each set-point, any length, possibly empty), per direction

Speeds are in rad/s unless the caller's labels say otherwise.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Sequence

import numpy as np

from .analysis import DEFAULT_SEVERITY_LIMIT, FrequencyResponse, Orbit, Spectrum
from .convergence import ConvergenceStudy

__all__ = [
    "bifurcation_diagram",
    "convergence_plot",
    "frf_plot",
    "phase_plane",
    "poincare_plot",
    "psd_plot",
    "run_overview",
    "severity_curve",
    "severity_map",
    "severity_surface",
]


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig: Any, path: Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    _plt().close(fig)
    return path


def severity_curve(
    param: np.ndarray,
    severity: np.ndarray,
    path: Path,
    *,
    limit: float = DEFAULT_SEVERITY_LIMIT,
    label: str = "simulation",
    second: tuple[np.ndarray, np.ndarray, str] | None = None,
    param_label: str = "motor speed [RPM]",
    title: str = "stick-slip severity",
) -> Path:
    """Severity against the swept parameter, with the acceptance limit; ``second``
    = (param, severity, label) overlays another curve (e.g. the experiment)."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7.5, 4.5))
    ax.plot(param, severity, "o-", color="C0", ms=4, label=label)
    if second is not None:
        ax.plot(second[0], second[1], "s--", color="C3", ms=4, label=second[2])
    ax.axhline(limit, color="k", ls=":", lw=1.2, label=f"acceptance limit {limit:g}")
    top = np.nanmax(np.concatenate([np.asarray(severity, float).ravel(),
                                    np.asarray(second[1], float).ravel() if second else []]
                                   + [[limit]]))
    ax.axhspan(limit, max(top, limit) * 1.05, color="C3", alpha=0.07, lw=0)
    ax.set_xlabel(param_label)
    ax.set_ylabel("severity (w_max - w_min) / (2 w_mean) [-]")
    ax.set_title(title)
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return _save(fig, path)


def _map_axes_labels(ax: Any, x_label: str, y_label: str, title: str) -> None:
    ax.set_xlabel(x_label)
    ax.set_ylabel(y_label)
    ax.set_title(title)


def severity_map(
    x: np.ndarray,
    y: np.ndarray,
    severity: np.ndarray,
    path: Path,
    *,
    stick_fraction: np.ndarray | None = None,
    limit: float = DEFAULT_SEVERITY_LIMIT,
    x_label: str = "surface speed [RPM]",
    y_label: str = "weight on bit [kN]",
    title: str = "torsional vibration map",
) -> Path:
    """Heat map of severity (ny, nx) over (x, y) with the acceptance-limit contour
    and, when stick_fraction (ny, nx) is given, the stick-slip boundary (where
    the bit starts to stick: stick fraction crossing 0)."""
    plt = _plt()
    sev = np.asarray(severity, dtype=np.float64)
    fig, ax = plt.subplots(figsize=(7.5, 5.5))
    mesh = ax.pcolormesh(x, y, sev, shading="nearest", cmap="viridis")
    fig.colorbar(mesh, ax=ax, label="severity [-]")
    handles = []
    if np.nanmin(sev) < limit < np.nanmax(sev):
        ax.contour(x, y, sev, levels=[limit], colors="w", linewidths=2.0, linestyles="--")
        handles.append(plt.Line2D([], [], color="w", ls="--", lw=2,
                                  label=f"acceptance limit {limit:g}"))
    if stick_fraction is not None:
        sf = np.asarray(stick_fraction, dtype=np.float64)
        sticks = (sf > 0).astype(float)
        if 0 < sticks.mean() < 1:
            ax.contour(x, y, sticks, levels=[0.5], colors="C3", linewidths=2.0)
            handles.append(plt.Line2D([], [], color="C3", lw=2, label="stick-slip boundary"))
    if handles:
        leg = ax.legend(handles=handles, loc="upper right", fontsize=8, facecolor="0.5")
        for txt in leg.get_texts():
            txt.set_color("w")
    _map_axes_labels(ax, x_label, y_label, title)
    return _save(fig, path)


def severity_surface(
    x: np.ndarray,
    y: np.ndarray,
    severity: np.ndarray,
    path: Path,
    *,
    limit: float = DEFAULT_SEVERITY_LIMIT,
    x_label: str = "surface speed [RPM]",
    y_label: str = "weight on bit [kN]",
    title: str = "torsional vibration map (3D)",
) -> Path:
    """3D surface of severity (ny, nx) over (x, y), with the limit as a plane."""
    plt = _plt()
    sev = np.asarray(severity, dtype=np.float64)
    xx, yy = np.meshgrid(x, y)
    fig = plt.figure(figsize=(8, 6))
    ax = fig.add_subplot(projection="3d")
    surf = ax.plot_surface(xx, yy, sev, cmap="viridis", linewidth=0, antialiased=True)
    ax.plot_surface(xx, yy, np.full_like(sev, limit), color="C3", alpha=0.2)
    fig.colorbar(surf, ax=ax, shrink=0.6, label="severity [-]")
    ax.set_zlabel("severity [-]")
    _map_axes_labels(ax, x_label, y_label, f"{title} (red plane: limit {limit:g})")
    ax.view_init(elev=28, azim=-130)
    return _save(fig, path)


def _scatter_points(ax: Any, param: np.ndarray, points: Sequence[np.ndarray],
                    **style: Any) -> None:
    xs = np.concatenate([np.full(np.asarray(p).size, v) for v, p in zip(param, points)]
                        + [np.empty(0)])
    ys = np.concatenate([np.asarray(p, float).ravel() for p in points] + [np.empty(0)])
    ax.plot(xs, ys, ls="none", **style)


def bifurcation_diagram(
    param_up: np.ndarray,
    points_up: Sequence[np.ndarray],
    path: Path,
    *,
    param_down: np.ndarray | None = None,
    points_down: Sequence[np.ndarray] | None = None,
    param_label: str = "motor speed [RPM]",
    y_label: str = "rotor-1 speed extrema [rad/s]",
    title: str = "bifurcation diagram",
) -> Path:
    """Points (extrema or Poincare samples) of each set-point against the swept
    parameter; sweep up in blue dots, sweep down in red crosses, so that jumps
    (hysteresis) show as parameter ranges where the two differ."""
    if len(points_up) != len(param_up):
        raise ValueError("points_up needs one array per parameter value")
    plt = _plt()
    fig, ax = plt.subplots(figsize=(8, 5))
    _scatter_points(ax, param_up, points_up, marker=".", color="C0", ms=5,
                    label="sweep up")
    if param_down is not None and points_down is not None:
        if len(points_down) != len(param_down):
            raise ValueError("points_down needs one array per parameter value")
        _scatter_points(ax, param_down, points_down, marker="x", color="C3", ms=5,
                        label="sweep down")
    ax.set_xlabel(param_label)
    ax.set_ylabel(y_label)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return _save(fig, path)


def phase_plane(
    x: np.ndarray,
    w: np.ndarray,
    path: Path,
    *,
    orbit: Orbit | None = None,
    poincare: np.ndarray | None = None,
    x_label: str = "shaft twist [rad]",
    w_label: str = "rotor-1 speed [rad/s]",
    title: str = "phase plane",
) -> Path:
    """Trajectory (x, w) in grey, the extracted limit cycle on top, and optionally
    the (k, 2) Poincare points in the same plane."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.5, 5))
    ax.plot(x, w, lw=0.4, color="0.7", label="trajectory")
    if orbit is not None and orbit.t_s.size:
        lab = (f"limit cycle, last {orbit.n_cycles} cycles (T = {orbit.period_s:.3g} s)"
               if orbit.n_cycles else "steady window")
        ax.plot(orbit.x, orbit.w, lw=1.4, color="C3", label=lab)
    if poincare is not None and len(poincare):
        ax.plot(poincare[:, 0], poincare[:, 1], "o", ms=4, mfc="none", color="k",
                label="Poincare points")
    ax.set_xlabel(x_label)
    ax.set_ylabel(w_label)
    ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    return _save(fig, path)


def poincare_plot(
    points: np.ndarray,
    path: Path,
    *,
    labels: tuple[str, str] = ("shaft twist [rad]", "motor speed [rad/s]"),
    relative_spread: float | None = None,
    title: str = "Poincare section",
) -> Path:
    """The (k, 2) Poincare points, coloured by their order (early to late)."""
    plt = _plt()
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    fig, ax = plt.subplots(figsize=(6, 5))
    if pts.shape[0]:
        sc = ax.scatter(pts[:, 0], pts[:, 1], c=np.arange(pts.shape[0]), s=14, cmap="plasma")
        fig.colorbar(sc, ax=ax, label="crossing number")
    else:
        ax.text(0.5, 0.5, "no crossings (steady rotation)", ha="center",
                transform=ax.transAxes)
    ax.set_xlabel(labels[0])
    ax.set_ylabel(labels[1])
    spread = f", relative spread {relative_spread:.2g}" if relative_spread is not None \
        and np.isfinite(relative_spread) else ""
    ax.set_title(f"{title}\n{pts.shape[0]} points{spread}", fontsize=10)
    ax.grid(alpha=0.3)
    return _save(fig, path)


def psd_plot(
    spectrum: Spectrum,
    path: Path,
    *,
    unit: str = "(rad/s)^2/Hz",
    f_max_hz: float | None = None,
    title: str = "power spectral density",
) -> Path:
    """PSD on a log scale with its peaks marked and labelled in Hz."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7.5, 4.5))
    f, p = spectrum.f_hz, spectrum.psd
    ax.semilogy(f, np.maximum(p, 1e-300), color="C0", lw=1.0, label="Welch PSD")
    for i, fp in enumerate(spectrum.peaks_hz):
        pv = float(np.interp(fp, f, p))
        ax.plot(fp, pv, "v", color="C3", ms=7, label="peaks" if i == 0 else None)
        ax.annotate(f"{fp:.3g} Hz", (fp, pv), xytext=(4, 6), textcoords="offset points",
                    fontsize=8, color="C3")
    hi = f_max_hz if f_max_hz is not None else (
        min(f[-1], 4 * float(spectrum.peaks_hz.max())) if spectrum.peaks_hz.size else f[-1])
    ax.set_xlim(0, hi)
    sel = (f > 0) & (f <= hi)
    if sel.any() and np.any(p[sel] > 0):
        ax.set_ylim(max(p[sel].max() * 1e-8, p[sel][p[sel] > 0].min()), p[sel].max() * 5)
    ax.set_xlabel("frequency [Hz]")
    ax.set_ylabel(f"PSD [{unit}]")
    ax.set_title(f"{title}\nresolution {spectrum.resolution_hz:.3g} Hz", fontsize=10)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    return _save(fig, path)


def frf_plot(
    response: FrequencyResponse,
    path: Path,
    *,
    natural_hz: np.ndarray | None = None,
    unit: str = "(rad/s)/(N m)",
    f_max_hz: float | None = None,
    title: str = "frequency response (H1)",
) -> Path:
    """|H1| (log) with its resonance peaks, and the coherence below; optional
    model natural frequencies as vertical lines."""
    plt = _plt()
    fig, (ax, axc) = plt.subplots(2, 1, figsize=(7.5, 6), sharex=True,
                                  gridspec_kw={"height_ratios": [3, 1]})
    f, mag = response.f_hz, np.abs(response.h)
    ax.semilogy(f, mag, color="C0", lw=1.0, label="|H1|")
    for i, fp in enumerate(response.peaks_hz):
        ax.axvline(fp, color="C3", lw=0.8, ls="--", label="estimated peaks" if i == 0 else None)
    if natural_hz is not None:
        for i, fn in enumerate(natural_hz):
            ax.axvline(fn, color="k", lw=0.8, ls=":", label="model natural freqs" if i == 0
                       else None)
    hi = f_max_hz if f_max_hz is not None else f[-1]
    ax.set_xlim(0, hi)
    ax.set_ylabel(f"|H| [{unit}]")
    ax.set_title(f"{title} (resolution {response.resolution_hz:.3g} Hz)")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    axc.plot(f, response.coherence, color="C2", lw=1.0)
    axc.set_ylim(0, 1.05)
    axc.set_xlabel("frequency [Hz]")
    axc.set_ylabel("coherence [-]")
    axc.grid(alpha=0.3)
    return _save(fig, path)


def convergence_plot(study: ConvergenceStudy, path: Path, *, title: str | None = None) -> Path:
    """Left: natural frequencies against N with the reference as dashed lines;
    right: |relative error| (log) against N with the tolerance lines and the
    N where each mode settles."""
    plt = _plt()
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(13, 4.8))
    n = study.n
    ref_name = "continuous string" if study.reference == "continuous" else f"N = {n[-1]}"
    for m in range(study.freqs_rad_s.shape[1]):
        col = f"C{m}"
        a1.plot(n, study.freqs_rad_s[:, m] / (2 * np.pi), "o-", ms=3, color=col,
                label=f"mode {m + 1}")
        a1.axhline(study.reference_rad_s[m] / (2 * np.pi), color=col, ls="--", lw=0.8)
        err = np.abs(study.rel_error[:, m]) * 100
        a2.semilogy(n, np.where(err > 0, err, np.nan), "o-", ms=3, color=col,
                    label=f"mode {m + 1}")
        n1 = study.settled[m + 1].get(study.tolerances[0])
        if n1 is not None:
            a2.plot(n1, err[n == n1], "*", ms=12, color=col)
    for tol in study.tolerances:
        a2.axhline(100 * tol, color="k", ls=":", lw=1.0)
        a2.annotate(f"{100 * tol:g} %", (n[-1], 100 * tol), xytext=(-30, 3),
                    textcoords="offset points", fontsize=8)
    a1.set_xlabel("lumped inertias N [-]")
    a1.set_ylabel("natural frequency [Hz]")
    a1.set_title(f"natural frequencies (dashed: {ref_name})")
    a1.set_ylim(0, 1.3 * np.nanmax(study.reference_rad_s) / (2 * np.pi))
    a1.grid(alpha=0.3)
    a1.legend(fontsize=8)
    a2.set_xlabel("lumped inertias N [-]")
    a2.set_ylabel(f"|relative error| vs {ref_name} [%]")
    settle = ", ".join(f"mode {m}: N = {d.get(study.tolerances[0])}"
                       for m, d in study.settled.items() if m > 1)
    a2.set_title(f"error (star: within {100 * study.tolerances[0]:g} % from there on; {settle})",
                 fontsize=9)
    a2.grid(alpha=0.3, which="both")
    a2.legend(fontsize=8)
    fig.suptitle(title or "N-DOF drill string (DSN): convergence of the natural frequencies")
    return _save(fig, path)


def run_overview(
    t: np.ndarray,
    w: np.ndarray,
    path: Path,
    *,
    t_start: float | None = None,
    stuck_intervals_s: np.ndarray | None = None,
    w_drive: np.ndarray | None = None,
    n_zoom_s: float | None = None,
    title: str = "run",
) -> Path:
    """Bit speed against time with the steady window shaded (left) and a zoom
    on its end with the stick phases shaded (right); ``w_drive``: the motor /
    top-drive speed, overlaid."""
    plt = _plt()
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(14, 4.5), gridspec_kw={"width_ratios": [2, 1]})
    for ax in (a1, a2):
        if w_drive is not None:
            ax.plot(t, w_drive, lw=0.6, color="C0", label="drive side")
        ax.plot(t, w, lw=0.6, color="C3", label="bit / rotor 1")
        ax.set_xlabel("time [s]")
        ax.set_ylabel("speed [rad/s]")
        ax.grid(alpha=0.3)
    if t_start is not None:
        a1.axvspan(t_start, t[-1], color="0.9", zorder=0, label="steady state")
    a1.set_title(title)
    a1.legend(fontsize=8, loc="lower right")
    span = n_zoom_s if n_zoom_s is not None else 0.1 * (t[-1] - t[0])
    lo = t[-1] - span
    a2.set_xlim(lo, t[-1])
    if stuck_intervals_s is not None:
        first = True
        for a, b in stuck_intervals_s:
            if b >= lo:
                a2.axvspan(a, b, color="C1", alpha=0.3, lw=0, label="stuck" if first else None)
                first = False
    a2.set_title("end of the run")
    a2.legend(fontsize=8, loc="upper right")
    return _save(fig, path)

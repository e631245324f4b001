"""The gap map: one figure of a :class:`stickslip.gap_where.WhereReport` (PNG,
matplotlib Agg, the style of :mod:`stickslip.analysis_plots`)."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Callable, Sequence, TypeVar

import numpy as np

from .analysis_plots import _plt, _save
from .gap_where import WhereReport, _run_label

__all__ = ["gap_map"]

T = TypeVar("T")


def _strongest(items: Sequence[T], n_in: int, score: Callable[[T], float]) -> list[T]:
    """Per signal (signal-major tuples of n_in inputs) the input with the highest
    finite score: all S x I curves in one panel would be unreadable."""
    out = []
    for i in range(0, len(items), max(n_in, 1)):
        group = [x for x in items[i:i + n_in] if np.isfinite(score(x))]
        if group:
            out.append(max(group, key=score))
    return out


def _regime_panel(fig: Any, ax: Any, report: WhereReport) -> None:
    """Residual share by signal x regime, the numbers in the cells; after a
    line, the directions and the stall (not exclusive with the regimes)."""
    parts = [g for g in (report.regimes, report.directions, report.stall) if g is not None]
    cells = 100 * np.hstack([g.cell_share for g in parts])
    names = [n for g in parts for n in g.regimes]
    times = [t for g in parts for t in g.time_share]
    im = ax.imshow(cells, cmap="Reds", vmin=0, aspect="auto")
    for (i, k), v in np.ndenumerate(cells):
        ax.text(k, i, f"{v:.0f} %", ha="center", va="center", fontsize=9,
                color="white" if v > 0.6 * max(cells.max(), 1e-9) else "black")
    if len(parts) > 1:
        ax.axvline(len(report.regimes.regimes) - 0.5, color="k", lw=2)
    ax.set_xticks(range(len(names)),
                  [f"{g}\n{100 * ts:.0f} %" for g, ts in zip(names, times)], fontsize=8)
    ax.set_xlabel("below each: its share of the time", fontsize=8)
    ax.set_yticks(range(len(report.signals)),
                  [f"{g.signal}\nfit {g.fit_percent:.0f} %" for g in report.gaps], fontsize=8)
    fig.colorbar(im, ax=ax, label="share of the normalized residual energy [%]")
    ax.set_title("residual by signal x regime (measured regimes) | direction, stall",
                 fontsize=10)


def gap_map(report: WhereReport, path: Path, *, title: str = "sim-to-real gap map") -> Path:
    """Six panels: residual share by signal x regime and direction / stall
    (numbers in the cells), band energy per signal, window RMS over time per
    run of the main signal, residual autocorrelation with its 95 % band, and
    per signal the cross-correlation and the coherence with its strongest
    input, with their bands."""
    plt = _plt()
    fig, axes = plt.subplots(2, 3, figsize=(16, 9))
    rg, bg = report.regimes, report.bands
    sig = list(report.signals)
    top = int(np.argmax([g.energy_share for g in report.gaps]))  # the window panel's signal
    n_in = len(report.inputs)

    ax = axes[0, 0]
    if rg.regimes:
        _regime_panel(fig, ax, report)
    else:   # a model without a regime signal
        ax.text(0.5, 0.5, "no regimes: the model has no regime signal", ha="center",
                va="center", transform=ax.transAxes)
        ax.set_axis_off()

    ax = axes[0, 1]
    labels = [f"{lo:g}-{hi:g}" for lo, hi in bg.bands_hz] + ["rest"]
    x = np.arange(len(labels))
    width = 0.8 / max(len(sig), 1)
    for s, name in enumerate(sig):
        ax.bar(x + (s - (len(sig) - 1) / 2) * width, 100 * np.append(bg.share[s], bg.rest_share[s]),
               width, label=name)
    ax.set_xticks(x, labels)
    ax.set_xlabel("band [Hz]")
    ax.set_ylabel("share of the residual mean square [%]")
    ax.set_title("residual energy by frequency band", fontsize=10)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3, axis="y")

    ax = axes[0, 2]
    for r in report.runs:
        ax.plot(r.window_t_s, r.window_rms[top], ".-", ms=3, lw=1, label=_run_label(r))
    tr = report.trends[top]
    ax.set_xlabel("time in run [s]")
    ax.set_ylabel(f"residual RMS of {sig[top]}")
    ax.set_title(f"{sig[top]}: residual RMS per window, per run\nwithin-run trend: Spearman "
                 f"rho {tr.rho:.2f}, p {tr.p_value:.2g}", fontsize=10)
    ax.legend(fontsize=7, ncol=2)
    ax.grid(alpha=0.3)

    ax = axes[1, 0]
    for wh in report.whiteness:
        ax.plot(1e3 * wh.lags_s, wh.acf, lw=1, label=f"{wh.signal}: {wh.verdict} "
                f"(LB p {wh.p_value:.2g})")
    band = report.whiteness[0].band
    ax.axhspan(-band, band, color="k", alpha=0.12, lw=0, label="95 % band (white)")
    ax.axhline(0, color="k", lw=0.6)
    ax.set_xlabel("lag [ms]")
    ax.set_ylabel("autocorrelation")
    ax.set_title(f"residual whiteness (at {report.test_rate_hz:g} Hz)", fontsize=10)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)

    ax = axes[1, 1]
    strongest = _strongest(report.xcorr, n_in, lambda x: abs(x.peak_value) / x.verdict_band)
    for k, xc in enumerate(strongest):
        ax.plot(1e3 * xc.lags_s, xc.xcorr, lw=1, color=f"C{k}",
                label=f"{xc.signal} x {xc.input}: {xc.verdict}")
        ax.axhline(xc.verdict_band, color=f"C{k}", ls="--", lw=0.8)
        ax.axhline(-xc.verdict_band, color=f"C{k}", ls="--", lw=0.8)
    if n_in:
        b = report.xcorr[0].band
        ax.axhspan(-b, b, color="k", alpha=0.12, lw=0, label="95 % band; dashed: verdict band")
    ax.axhline(0, color="k", lw=0.6)
    ax.set_xlabel("lag [ms] (positive: residual follows the input)")
    ax.set_ylabel("cross-correlation")
    ax.set_title("input x residual, per signal its strongest input", fontsize=10)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)

    ax = axes[1, 2]
    f_max = float(bg.bands_hz[-1, 1])
    for k, c in enumerate(_strongest(report.coherence, n_in, lambda c: c.peak / c.threshold)):
        sel = (c.f_hz > 0) & (c.f_hz <= f_max)
        kept = sel & np.isfinite(c.coherence)
        ax.semilogx(c.f_hz[sel], c.coherence[sel], lw=1, color=f"C{k}",
                    label=f"{c.signal} x {c.input}: peak {c.peak:.2f} at {c.peak_hz:.3g} Hz "
                          f"(~{np.median(c.averages[kept]):.0f} averages)")
        ax.semilogx(c.f_hz[sel], c.thresholds[sel], color=f"C{k}", ls="--", lw=0.8)
    ax.set_ylim(0, 1)
    ax.set_xlabel("frequency [Hz]")
    ax.set_ylabel("coherence input -> residual")
    ax.set_title("coherence, per signal its strongest input (dashed: significance;\n"
                 "gaps: no input power or too few averages)", fontsize=10)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3, which="both")
    fig.suptitle(title, fontsize=12)
    return _save(fig, path)

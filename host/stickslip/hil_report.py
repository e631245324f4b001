"""The HIL report: Markdown with PNG figures, plus the run's data.

``out/`` gets report.md (configuration, verdict table, what each comparison
means), overlay.png (board vs host float vs double reference), error.png
(errors against time, one-step errors), timing.png (cycles per step, link
round trips), frames.npz (every received frame) and verdicts.json.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .hil import Comparison, HilRun, verdict_rows  # noqa: E402


def _overlay(run: HilRun, c: Comparison, path: Path) -> None:
    fig, axes = plt.subplots(2, 1, figsize=(10, 7), constrained_layout=True)
    t = c.t
    # the last two limit cycles when there is one, else the last 3 s
    lc = c.summary.get("board")
    period = getattr(lc, "period", float("nan"))
    span = 2.0 * period if np.isfinite(period) and period > 0 else 3.0
    tail = t >= max(t[0], t[-1] - min(span, 0.5 * (t[-1] - t[0])))
    for ax, sel, title in ((axes[0], slice(None), "whole run"), (axes[1], tail, "last cycles")):
        ax.plot(t[sel], c.board["w_bit"][sel], lw=2.2, color="tab:blue", label="board (HIL)")
        ax.plot(t[sel], c.host["w_bit"][sel], lw=1.0, ls="--", color="tab:orange",
                label="host sim_c float (same inputs)")
        if c.ref:
            ax.plot(t[sel], c.ref["w_bit"][sel], lw=0.8, color="k", alpha=0.7,
                    label="double reference (scipy, exact events)")
        ax.set_xlabel("model time, s")
        ax.set_ylabel("bit / rotor-1 speed, rad/s")
        ax.set_title(f"{run.spec.model} at {run.spec.step_rate_hz} Hz: {title}")
        ax.grid(alpha=0.3)
    ax2 = axes[0].twinx()
    ax2.step(t, c.board["normal"], where="post", color="tab:green", alpha=0.5, lw=1)
    ax2.set_ylabel("normal force / WOB, N", color="tab:green")
    axes[0].legend(loc="upper left", fontsize=8)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _errors(c: Comparison, path: Path) -> None:
    fig, axes = plt.subplots(1, 2, figsize=(11, 4), constrained_layout=True,
                             gridspec_kw={"width_ratios": [3, 1]})
    ax = axes[0]
    floor = 1e-9
    ax.semilogy(c.t, np.maximum(c.err_host, floor), lw=1, label="board vs host float: state, relative")
    if c.ref:
        ax.semilogy(c.t, np.maximum(c.ref["err"], floor), lw=1,
                    label="board vs double reference: w_bit / max|w_bit|")
    ax.axhline(1e-5, color="tab:red", ls=":", lw=1, label="float replay tolerance")
    ax.set_xlabel("model time, s")
    ax.set_ylabel(f"error (values below {floor:g} drawn at {floor:g})")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3, which="both")
    ax = axes[1]
    if len(c.one_step_err):
        ax.semilogy(np.arange(len(c.one_step_err)), np.maximum(c.one_step_err, floor), "o")
    ax.axhline(1e-6, color="tab:red", ls=":", lw=1)
    ax.set_title(f"one step from the board's state\n{c.one_step_bitexact}/{len(c.one_step_err)} "
                 "bit-identical", fontsize=9)
    ax.set_xlabel("sample")
    ax.grid(alpha=0.3, which="both")
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _timing(run: HilRun, path: Path) -> None:
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.8), constrained_layout=True)
    budget = 16e6 / run.spec.step_rate_hz
    ax = axes[0]
    if len(run.frames):
        ax.plot(run.frames["step"] / run.spec.step_rate_hz, run.frames["step_cycles"], ".", ms=2)
    ax.axhline(budget, color="tab:red", ls=":", label=f"step period ({budget:.0f} cycles)")
    ax.set_ylim(0, budget * 1.1)
    ax.set_xlabel("model time, s")
    ax.set_ylabel("CPU cycles per step")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    ax = axes[1]
    if len(run.pings_s):
        ax.hist(run.pings_s * 1e3, bins=40)
    ax.set_xlabel("ping round trip, ms")
    ax.set_ylabel("count")
    ax.grid(alpha=0.3)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write(run: HilRun, c: Comparison, out: Path) -> Path:
    """Write the report and data into ``out``; return the report's path."""
    out.mkdir(parents=True, exist_ok=True)
    _overlay(run, c, out / "overlay.png")
    _errors(c, out / "error.png")
    _timing(run, out / "timing.png")
    np.savez_compressed(out / "frames.npz", frames=run.frames, rx_time=run.rx_time,
                        pings_s=run.pings_s)
    rows = verdict_rows(c)
    (out / "verdicts.json").write_text(json.dumps(
        {"passed": c.passed, "verdicts": rows, "config": run.config, "version": run.version,
         "losses": run.losses, "summary": _plain(c.summary)}, indent=2, default=str))
    v = run.version
    lines = [
        f"# HIL report: {run.spec.model} at {run.spec.step_rate_hz} Hz",
        "",
        f"**{'PASS' if c.passed else 'FAIL'}**: "
        f"{sum(r['passed'] is True for r in rows)} passed, "
        f"{sum(r['passed'] is False for r in rows)} failed, "
        f"{sum(r['passed'] is None for r in rows)} for information.",
        "",
        f"- board: protocol {v.get('protocol')}, firmware {v.get('fw_major')}.{v.get('fw_minor')}, "
        f"build {int(v.get('build_id', 0)):08x}, image HIL",
        f"- model: {run.spec.model}" + (f", {run.config.get('n_dof')} inertias"
                                        if run.spec.model == "dsn" else "")
        + f"; step {1e6 / run.spec.step_rate_hz:g} us; sim_c defaults compiled in",
        f"- scenario: {run.scenario.get('source') or '-'}; telemetry {run.scenario.get('rate_hz')} Hz; "
        f"{c.summary.get('frames', 0)} frames over {c.summary.get('duration_s', 0):.2f} s of model time",
        "",
        "| verdict | comparison | measured | tolerance |",
        "|---|---|---|---|",
    ]
    def cell(v: Any) -> str:
        return str(v).replace("|", "\\|")   # |x| inside a Markdown table cell

    lines += [f"| {r['mark']} | {cell(r['name'])} | {cell(r['value'])} | {cell(r['tolerance'])} |"
              for r in rows]
    lines += [
        "",
        "The host replays the inputs the board reports in its telemetry (each frame carries the",
        "inputs in use and the step they apply from), with sim_c compiled for float on the host",
        "and with the double-precision reference. One-step samples pause the board, read its",
        "whole state, step once and read it again; the host takes the same step from the same",
        "state. Relative state errors are per group (twists, speeds, drive state): max |diff| /",
        "max |value| within the group. Lost frames are counted, and the comparisons use only the",
        "frames that arrived.",
        "",
        "![board vs host](overlay.png)",
        "",
        "![errors](error.png)",
        "",
        "![timing](timing.png)",
        "",
    ]
    path = out / "report.md"
    path.write_text("\n".join(lines))
    return path


def _plain(d: dict[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in d.items():
        if hasattr(v, "__dataclass_fields__"):
            out[k] = {f: getattr(v, f) for f in ("period", "amplitude", "severity",
                                                 "stick_fraction", "w_mean", "n_cycles")}
        else:
            out[k] = v
    return out

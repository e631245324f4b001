"""``stickslip analyze`` and ``stickslip convergence``.

* ``analyze RECORDING_OR_NPZ``: per-run analysis of a recording directory
  (``stickslip run``) or of a ``stickslip simulate`` .npz: steady state,
  stick-slip regime, severity with its verdict, PSD peaks, limit cycle and
  Poincare section of the bit (rotor 1); figures and summary.json.
* ``convergence``: natural frequencies of the N-DOF drill string against N,
  against the continuous string; figure and convergence.json.

Exit codes: 0 done, 1 an output could not be written, 2 bad arguments or input.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from . import analysis, analysis_plots
from .cli_common import EXIT_FAIL, EXIT_OK, EXIT_USAGE, error
from .recorder import RecordingError

NPZ_KEYS = ("t", "w", "phi", "w_last")


def _err(cmd: str, msg: str) -> None:
    error(msg, cmd)


def add_parser(sub: argparse._SubParsersAction) -> None:
    a = sub.add_parser("analyze", help="analyse one run (steady state, stick-slip, PSD, ...)",
                       description="Analyse the bit (rotor-1) speed of a recording directory "
                                   "written by `stickslip run` or of a .npz written by "
                                   "`stickslip simulate`: steady-state detection, stick-slip "
                                   "regime and stick phases, severity against the acceptance "
                                   "limit, PSD peaks, the limit cycle in the phase plane and "
                                   "a Poincare section. Writes figures and summary.json.")
    a.add_argument("source", type=Path, metavar="RECORDING_OR_NPZ",
                   help="recording directory (header.json, data.csv) or simulate .npz")
    a.add_argument("--out", type=Path, default=None,
                   help="output directory (default RECORDING/analysis or <npz stem>_analysis)")
    a.add_argument("--limit", type=float, default=analysis.DEFAULT_SEVERITY_LIMIT,
                   help="severity acceptance limit (default %(default)s)")
    a.add_argument("--cycles", type=int, default=3,
                   help="limit-cycle cycles to draw (default %(default)s)")

    c = sub.add_parser("convergence", help="N-DOF drill string: natural frequencies against N",
                       description="Convergence study of the lumped N-DOF drill string (DSN "
                                   "defaults): the 1st-3rd natural frequencies from the C model "
                                   "for N = 2..N_MAX, their relative error against the "
                                   "continuous pipe + BHA string, and the N from which the "
                                   "error stays within 1 %% and 0.5 %%. Writes "
                                   "convergence.png and convergence.json.")
    c.add_argument("--n-max", type=int, default=40, help="largest N (default 40, at most 64)")
    c.add_argument("--out", type=Path, default=Path("out/convergence"),
                   help="output directory (default out/convergence)")


def command(args: argparse.Namespace) -> int:
    if args.command == "convergence":
        return _convergence(args)
    return _analyze(args)


# ---- convergence ------------------------------------------------------------------


def _convergence(args: argparse.Namespace) -> int:
    from .convergence import convergence_study
    from .sim import ParameterError

    if args.n_max < 3:
        _err("convergence", f"--n-max {args.n_max}: must be at least 3 (three modes)")
        return EXIT_USAGE
    try:
        study = convergence_study(n_max=args.n_max)
    except ParameterError as e:
        _err("convergence", f"--n-max {args.n_max}: {e}")
        return EXIT_USAGE
    out: Path = args.out
    try:
        analysis_plots.convergence_plot(study, out / "convergence.png")
        (out / "convergence.json").write_text(json.dumps(study.to_dict(), indent=2) + "\n")
    except OSError as e:
        _err("convergence", f"cannot write to {out}: {e}")
        return EXIT_FAIL
    hz = study.reference_rad_s / (2 * np.pi)
    print(f"reference ({study.reference}): " + ", ".join(f"{f:.4g} Hz" for f in hz))
    i15 = np.flatnonzero(study.n == 15)
    for m, d in study.settled.items():
        at15 = f", error at N=15 {100 * study.rel_error[i15[0], m - 1]:+.3f} %" if i15.size else ""
        tols = ", ".join(f"within {100 * tol:g} % from N = {n}" for tol, n in d.items())
        print(f"mode {m}: {tols}{at15}")
    print(f"wrote {out / 'convergence.png'}, convergence.json")
    return EXIT_OK


# ---- analyze -----------------------------------------------------------------------


@dataclass
class _Run:
    """The signals of one run, whatever the source."""

    kind: str                    # "recording" or "simulation"
    t: np.ndarray                # s
    w: np.ndarray                # bit / rotor-1 speed, rad/s
    twist: np.ndarray            # twist of the shaft next to the bit, rad
    other: np.ndarray            # second Poincare coordinate
    other_label: str
    w_drive: np.ndarray | None   # motor / top drive speed, rad/s
    stuck: np.ndarray | None     # stick mask (recordings), else None: |w| threshold
    t_from: float                # analysis from here (last set-point change), s
    setpoint: dict[str, Any]
    title: str
    frames_lost: int = 0         # recordings: by the gaps of the step counter


def _from_npz(path: Path) -> _Run:
    with np.load(path) as z:
        missing = [k for k in NPZ_KEYS if k not in z.files]
        if missing:
            raise ValueError(f"not a `stickslip simulate` .npz (missing {', '.join(missing)})")
        d = {k: np.asarray(z[k]) for k in z.files}
    meta_path = path.with_suffix(".json")
    meta = json.loads(meta_path.read_text()) if meta_path.is_file() else {}
    w_all = d["w"].reshape(d["t"].size, -1)
    phi = d["phi"].reshape(d["t"].size, -1)
    if w_all.shape[1] > 1:
        other, label = w_all[:, 0], "drive-side inertia speed [rad/s]"
    else:
        other, label = d.get("friction_torque", phi[:, -1]), "friction torque [N m]"
    sp = {k: meta[k] for k in ("model", "u", "normal") if k in meta}
    title = (f"{meta['model']}: u = {meta['u']:g}, normal = {meta['normal']:g} N"
             if len(sp) == 3 else path.stem)
    return _Run("simulation", d["t"].astype(float), d["w_last"].astype(float),
                phi[:, -1].astype(float), other.astype(float), label,
                w_all[:, 0].astype(float) if w_all.shape[1] > 1 else None, None,
                float(d["t"][0]), sp, title)


def _from_recording(path: Path) -> _Run:
    from . import recording_plot
    from .recorder import load

    rec = load(path)
    if len(rec.data) < 10:
        raise ValueError(f"only {len(rec.data)} rows")
    a = recording_plot.analyse(rec)  # board time, encoder twist and stick mask
    last = a["last"] or {}
    sp = {k: v for k, v in last.items() if k != "t"}
    drive = (f"{sp['speed_rpm']:g} RPM" if sp.get("speed_rpm") is not None
             else f"duty {sp.get('duty', float('nan')):g}")
    title = f"rig recording: {drive}, brake {sp.get('force_n', float('nan')):g} N" if sp \
        else f"rig recording {path.name}"
    w_m = rec["w_motor"].astype(float)
    return _Run("recording", a["t"], rec["w_rotor"].astype(float), a["twist"], w_m,
                "motor speed [rad/s]", w_m, a["stuck"], float(last.get("t", a["t"][0])),
                sp, title, rec.frames_lost)


def _load(src: Path) -> _Run:
    if src.is_dir():
        if not (src / "header.json").is_file() or not (src / "data.csv").is_file():
            raise ValueError("not a recording (needs header.json and data.csv, "
                             "from `stickslip run`)")
        return _from_recording(src)
    if src.suffix == ".npz":
        return _from_npz(src)
    raise ValueError("expected a recording directory or a .npz from `stickslip simulate`")


def _finite(x: float) -> float | None:
    return float(x) if np.isfinite(x) else None


def analyse_run(run: _Run, limit: float, n_cycles: int) -> tuple[dict[str, Any], dict[str, Any]]:
    """(summary for JSON, results for the figures) of one run."""
    seg = run.t >= run.t_from
    t, w = run.t[seg], run.w[seg]
    t0 = analysis.steady_state_start(t, w)
    detected = t0 is not None
    if t0 is None:  # not settled: the second half, flagged in the summary
        t0 = float(t[0] + 0.5 * (t[-1] - t[0]))
    stuck = run.stuck[seg] if run.stuck is not None else None
    ss = analysis.classify_stick_slip(t, w, t_start=t0, stuck=stuck)
    sev = analysis.assess_severity(t, w, t_start=t0, limit=limit)
    st = t >= t0
    spec = analysis.psd(t[st], w[st])
    orbit = analysis.limit_cycle_orbit(t, run.twist[seg], w, n_cycles=n_cycles, t_start=t0)
    pair = np.column_stack([run.twist[seg], run.other[seg]])
    ps = analysis.poincare_section(t, w, pair, t_start=t0)
    bif = analysis.bifurcation_points(t, w, t_start=t0, section=run.twist[seg])
    summary = {
        "source_kind": run.kind,
        "frames_lost": run.frames_lost,
        "setpoint": run.setpoint,
        "steady_state": {"detected": detected, "t_start_s": t0,
                         "analysed_s": float(t[-1] - t0)},
        "stick_slip": {
            "regime": ss.regime.value,
            "stick_fraction": _finite(ss.stick_fraction),
            "n_stick_phases": ss.n_stick_phases,
            "stick_phases_per_cycle": _finite(ss.stick_phases_per_cycle),
            "period_s": _finite(ss.period_s),
            "w_mean_rad_s": _finite(ss.w_mean_rad_s),
            "w_min_rad_s": _finite(ss.w_min_rad_s),
            "w_max_rad_s": _finite(ss.w_max_rad_s),
            "backward_fraction": _finite(ss.backward_fraction),
        },
        "severity": {"value": _finite(sev.severity), "limit": sev.limit,
                     "accepted": sev.accepted},
        "psd": {"resolution_hz": spec.resolution_hz, "peaks_hz": spec.peaks_hz.tolist(),
                "cycle_frequency_hz": _finite(1.0 / ss.period_s) if ss.period_s > 0 else None},
        "limit_cycle": {"n_cycles": orbit.n_cycles, "period_s": _finite(orbit.period_s)},
        "poincare": {"section": "bit speed upward through its mean",
                     "coordinates": ["twist_rad", run.other_label],
                     "n_points": int(ps.points.shape[0]),
                     "relative_spread": _finite(ps.relative_spread),
                     "mean": ps.points.mean(axis=0).tolist() if ps.points.size else None},
        "bifurcation_points": {"maxima_rad_s": bif.maxima_rad_s.tolist(),
                               "minima_rad_s": bif.minima_rad_s.tolist()},
    }
    return summary, {"t0": t0, "ss": ss, "spec": spec, "orbit": orbit, "ps": ps}


def _figures(run: _Run, r: dict[str, Any], summary: dict[str, Any], out: Path) -> list[Path]:
    ss, t0 = r["ss"], r["t0"]
    sev = summary["severity"]
    verdict = "accepted" if sev["accepted"] else "not accepted"
    head = (f"{run.title}: {ss.regime.value.replace('_', ' ')}, severity "
            f"{ss.severity:.2f} ({verdict}, limit {sev['limit']:g})")
    st = run.t >= t0
    period = ss.period_s if np.isfinite(ss.period_s) else None
    return [
        analysis_plots.run_overview(
            run.t, run.w, out / "overview.png", t_start=t0, stuck_intervals_s=ss.stuck_intervals_s,
            w_drive=run.w_drive, n_zoom_s=5 * period if period else None, title=head),
        analysis_plots.phase_plane(
            run.twist[st], run.w[st], out / "phase_plane.png", orbit=r["orbit"],
            x_label="twist of the shaft at the bit [rad]", w_label="bit / rotor-1 speed [rad/s]",
            title=f"{run.title}: phase plane (steady state)"),
        analysis_plots.poincare_plot(
            r["ps"].points, out / "poincare.png",
            labels=("twist of the shaft at the bit [rad]", run.other_label),
            relative_spread=r["ps"].relative_spread,
            title=f"{run.title}: Poincare section (bit speed up through its mean)"),
        analysis_plots.psd_plot(r["spec"], out / "psd.png",
                                title=f"{run.title}: PSD of the bit speed"),
    ]


def _analyze(args: argparse.Namespace) -> int:
    src: Path = args.source
    if not src.exists():
        _err("analyze", f"{src}: no such file or directory")
        return EXIT_USAGE
    if args.cycles < 1:
        _err("analyze", f"--cycles {args.cycles}: must be at least 1")
        return EXIT_USAGE
    try:
        run = _load(src)
    except RecordingError as e:          # it names the file, row and column
        _err("analyze", str(e))
        return EXIT_USAGE
    except (ValueError, KeyError, OSError) as e:
        _err("analyze", f"{src}: {e}")
        return EXIT_USAGE
    if int(np.sum(run.t >= run.t_from)) < 64:
        _err("analyze", f"{src}: fewer than 64 samples after the last set-point change")
        return EXIT_USAGE
    summary, results = analyse_run(run, args.limit, args.cycles)
    summary["source"] = str(src)
    out = args.out or (src / "analysis" if src.is_dir() else
                       src.with_name(src.stem + "_analysis"))
    try:
        figs = _figures(run, results, summary, out)
        (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    except OSError as e:
        _err("analyze", f"cannot write to {out}: {e}")
        return EXIT_FAIL
    ss, sev = summary["stick_slip"], summary["severity"]
    steady = summary["steady_state"]
    print(f"run                {run.title}")
    print(f"steady state from  {steady['t_start_s']:.3f} s"
          + ("" if steady["detected"] else " (not detected: second half used)"))
    print(f"regime             {ss['regime']}")
    print(f"stick fraction     {ss['stick_fraction']}")
    print(f"period_s           {ss['period_s']}")
    print(f"severity           {sev['value']} ({'accepted' if sev['accepted'] else 'not accepted'}"
          f", limit {sev['limit']:g})")
    print(f"psd peaks [Hz]     {', '.join(f'{f:.4g}' for f in summary['psd']['peaks_hz'])}")
    print(f"wrote {', '.join(p.name for p in figs)}, summary.json to {out}")
    return EXIT_OK

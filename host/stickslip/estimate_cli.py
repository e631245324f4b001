"""``stickslip estimate``: fit rig-model parameters to recordings.

Nonlinear least squares of the rig model over every training recording at
once (:func:`stickslip.estimate.fit`), confidence intervals, the fit index on
the training runs and on held-out runs, and a residual figure per run.

Exit codes: 0 done, 1 an output could not be written, 2 bad arguments or input.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any, Sequence

from . import estimate as E
from . import recorder
from .cli_common import EXIT_FAIL, EXIT_OK, EXIT_USAGE, error_for
from .sim import RigParams

_err = error_for("estimate")


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("estimate", help="fit rig-model parameters to recordings",
                       description="Fit parameters of the rig model (sim_c) to one or more "
                                   "recordings of `stickslip run` at once (nonlinear least "
                                   "squares with bounds on the motor and rotor-1 speeds the "
                                   "encoders measure), with confidence intervals and the fit "
                                   "index 100 (1 - NRMSE) on recordings not used for fitting. "
                                   "Writes estimate.json and residuals.png.")
    p.add_argument("recordings", nargs="+", type=Path, metavar="RECORDING",
                   help="training recordings (directories written by `stickslip run`)")
    p.add_argument("--holdout", nargs="*", type=Path, default=[], metavar="RECORDING",
                   help="recordings scored but not fitted")
    p.add_argument("--params", default=",".join(E.DEFAULT_PARAMS),
                   help="comma-separated RigParams fields to fit (default %(default)s)")
    p.add_argument("--bound", action="append", default=[], metavar="NAME=LO:HI",
                   help=f"bounds of a fitted parameter (default {E.BOUND_FACTORS[0]:g}x.."
                        f"{E.BOUND_FACTORS[1]:g}x its start); repeatable")
    p.add_argument("--start", action="append", default=[], metavar="NAME=VALUE",
                   help="start value of a parameter (default: sim_c's); repeatable")
    p.add_argument("--force", choices=("segments", "smoothed"), default="segments",
                   help="force input: each set-point's mean reading (segments, default) or "
                        "the readings smoothed over --force-smooth")
    p.add_argument("--force-smooth", type=float, default=0.05, metavar="S",
                   help="seconds the force is averaged over with --force smoothed "
                        "(default %(default)s)")
    p.add_argument("--confidence", type=float, default=0.95,
                   help="confidence level of the intervals (default %(default)s)")
    p.add_argument("--out", type=Path, default=Path("out/estimate"),
                   help="output directory (default out/estimate)")


def _pairs(items: Sequence[str], what: str) -> dict[str, str]:
    out = {}
    for it in items:
        if "=" not in it:
            form = "LO:HI" if what == "bound" else "VALUE"
            raise E.EstimateError(f"--{what} {it!r}: allowed NAME={form}")
        k, v = it.split("=", 1)
        out[k.strip()] = v.strip()
    return out


def _number(s: str, what: str) -> float:
    try:
        return float(s)
    except ValueError:
        raise E.EstimateError(f"{what} = {s!r}: allowed a number") from None


def _load(paths: Sequence[Path], force: str, force_smooth: float) -> list[E.FitRun]:
    runs = []
    for p in paths:
        try:
            rec = recorder.load(p)
        except recorder.RecordingError as e:     # it names the file, row and column
            raise E.EstimateError(str(e)) from None
        except (OSError, ValueError, KeyError) as e:
            raise E.EstimateError(f"recording {p}: cannot read it ({e})") from None
        runs.append(E.FitRun.from_recording(p.name, rec, force, force_smooth))
    return runs


def _figure(est: E.Estimate, runs: list[E.FitRun], holdout: list[E.FitRun], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    allr = [(r, "train") for r in runs] + [(r, "holdout") for r in holdout]
    fig, axes = plt.subplots(len(allr), 2, figsize=(12, 2.8 * len(allr)), squeeze=False,
                             constrained_layout=True)
    for row, (r, kind) in zip(axes, allr):
        m = E.measured_speeds(r, 10)
        s = E.simulated_speeds(est.params, r, 10, 1e-4)
        fi = E.evaluate(est.params, [r])[r.name]
        for ax, c, label in zip(row, E.CHANNELS, ("motor", "rotor 1")):
            ax.plot(r.t, m[c], lw=0.8, label="measured (encoder)")
            ax.plot(r.t, s[c], lw=0.8, ls="--", label="model, estimated parameters")
            ax.plot(r.t, m[c] - s[c], lw=0.6, color="0.4", label="residual")
            ax.set_title(f"{r.name} ({kind}): {label} speed, fit index {fi[c]:.1f}")
            ax.set_xlabel("time, s")
            ax.set_ylabel("rad/s")
            ax.grid(alpha=0.3)
        row[0].legend(fontsize=8, loc="best")
    fig.savefig(path, dpi=110)
    plt.close(fig)


def command(args: argparse.Namespace) -> int:
    try:
        names = [n.strip() for n in args.params.split(",") if n.strip()]
        base = RigParams()
        starts = {k: _number(v, f"--start {k}") for k, v in _pairs(args.start, "start").items()}
        for k in starts:
            E.get_param(base, k)
        base = E.with_params(base, starts)
        bounds: dict[str, tuple[float, float]] = {}
        for k, v in _pairs(args.bound, "bound").items():
            if ":" not in v:
                raise E.EstimateError(f"--bound {k}={v}: allowed NAME=LO:HI")
            lo, hi = v.split(":", 1)
            bounds[k] = (_number(lo, f"--bound {k} low"), _number(hi, f"--bound {k} high"))
        for n in names:
            E.get_param(base, n)
        runs = _load(args.recordings, args.force, args.force_smooth)
        holdout = _load(args.holdout, args.force, args.force_smooth)
        est = E.fit(base, runs, names, bounds, confidence=args.confidence)
    except E.EstimateError as e:
        _err(str(e))
        return EXIT_USAGE
    scores = E.evaluate(est.params, holdout) if holdout else {}
    print(f"{'parameter':12} {'start':>11} {'estimate':>11} {f'{est.confidence:.0%} interval':>25}")
    for row in est.table():
        print(f"{row['name']:12} {row['start']:11.5g} {row['value']:11.5g} "
              f"[{row['ci_low']:11.5g}, {row['ci_high']:11.5g}]")
    for kind, sc in (("train", est.fit_index_train), ("holdout", scores)):
        for name, fi in sc.items():
            print(f"fit index ({kind}) {name}: " + ", ".join(f"{c} {v:.1f}" for c, v in fi.items()))
    if est.at_bound:
        print(f"at a bound (widen it or fix the parameter): {', '.join(est.at_bound)}")
    doc: dict[str, Any] = {
        "parameters": est.table(), "confidence": est.confidence,
        "fit_index_train": est.fit_index_train, "fit_index_holdout": scores,
        "autocorr_factor": est.autocorr_factor, "n_obs": est.n_obs, "evaluations": est.n_evals,
        "success": est.success, "message": est.message, "at_bound": est.at_bound,
        "training": [str(p) for p in args.recordings], "holdout": [str(p) for p in args.holdout],
        "std_log_output": est.std_log_output.tolist(), "std_log_input": est.std_log_input.tolist(),
    }
    try:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "estimate.json").write_text(json.dumps(doc, indent=2, default=float) + "\n")
        _figure(est, runs, holdout, args.out / "residuals.png")
    except OSError as e:
        _err(f"cannot write {args.out}: {e}")
        return EXIT_FAIL
    print(f"wrote {args.out / 'estimate.json'}, {args.out / 'residuals.png'}")
    return EXIT_OK


__all__ = ["add_parser", "command"]

"""Command line.

* ``stickslip simulate``  runs the C model on the host and plots it;
* ``stickslip flash``     writes a firmware hex file to an Uno with avrdude;
* ``stickslip status``    version, status and parameters of a board (``--port`` or ``--sim``);
* ``stickslip run``       runs an experiment file (set-point schedule) and records it;
* ``stickslip plot``      plots a recording (speeds, last cycles, rotor-1 phase plane);
* ``stickslip hil``       runs a HIL scenario on an HIL-image board and checks it;
* ``stickslip sweep``     runs a set-point sweep on a board or on the host; ``sweep-plot``
  draws its bifurcation diagrams, severity curves and maps;
* ``stickslip analyze``   analyses one run; ``convergence`` the N-DOF string's frequencies;
* ``stickslip estimate``  fits rig-model parameters to recordings;
* ``stickslip diagnose``  the sim-to-real gap: where, which unmodelled effect, how much.

Exit codes: 0 done, 1 the board, the link or a tool failed, 2 bad arguments,
parameters or experiment file (nothing was run), 130 interrupted (Ctrl-C).
Errors go to stderr.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from . import metrics
from .cli_common import EXIT_USAGE, error, number_in
from .link import DEFAULT_RETRIES, DEFAULT_TIMEOUT_S
from .sim import DS2Params, DSNParams, Model, ParameterError, RigParams, SimSettings

RPM = np.pi / 30  # rad/s per RPM

MODELS = {
    "rig": (RigParams, "duty of the H-bridge, -1..1", "pad normal force, N", 0.38, 7.5),
    "ds2": (DS2Params, "surface speed, RPM", "weight on bit, N", 40.0, 120e3),
    "dsn": (DSNParams, "surface speed, RPM", "weight on bit, N", 40.0, 120e3),
}


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="stickslip", description="Stick-slip rig toolkit (host).")
    sub = ap.add_subparsers(dest="command", required=True)
    s = sub.add_parser("simulate", help="simulate a model at one set-point and plot it",
                       description="Simulate the rig or a drill string with the C model "
                                   "(sim_c through its binding) and write a figure, the "
                                   "time series (.npz) and the stick-slip metrics (.json).")
    s.add_argument("model", choices=sorted(MODELS), help="rig, ds2 (2-DOF string), dsn (N-DOF)")
    s.add_argument("--u", type=float, help="drive input: rig duty (-1..1) or surface RPM "
                                           "(default: a stick-slip set-point)")
    s.add_argument("--normal", type=float, help="rig pad force (N) or weight on bit (N)")
    s.add_argument("--duration", type=float, default=20.0, help="simulated seconds (default 20)")
    s.add_argument("--settle", type=float, default=None,
                   help="seconds discarded before the metrics (default: half the duration)")
    s.add_argument("--h", type=float, default=None, help="fixed step, s (default per model)")
    s.add_argument("--integrator", choices=["euler", "rk4"], default="euler")
    s.add_argument("--precision", choices=["float", "double"], default="double")
    s.add_argument("--n-dof", type=int, default=15, help="dsn: lumped inertias (default 15)")
    s.add_argument("--out", type=Path, default=Path("out/simulate"),
                   help="output prefix (default out/simulate)")
    _board_parsers(sub)
    from . import recording_plot

    recording_plot.add_parser(sub)
    from . import hil_cli

    hil_cli.add_parser(sub)
    from . import sweep_cli

    sweep_cli.add_parser(sub)
    from . import analysis_cli

    analysis_cli.add_parser(sub)
    from . import estimate_cli

    estimate_cli.add_parser(sub)
    from . import sweep_plot

    sweep_plot.add_parser(sub)
    from . import gap_cli

    gap_cli.add_parser(sub)
    from . import faultlink_cli

    faultlink_cli.add_parser(sub)
    return ap


def simulate(args: argparse.Namespace) -> dict:
    cls, u_help, n_help, u_def, n_def = MODELS[args.model]
    params = cls(n_dof=args.n_dof) if args.model == "dsn" else cls()
    h = args.h if args.h is not None else (5e-4 if args.model == "rig" else 2e-3)
    model = Model(params, SimSettings(h=h, integrator=args.integrator), precision=args.precision)
    u = args.u if args.u is not None else u_def
    normal = args.normal if args.normal is not None else n_def
    model.set_input(u * RPM if args.model != "rig" else u, normal)

    n_steps = int(round(args.duration / h))
    record_every = max(1, int(round(1e-3 / h)))
    rec = model.run(n_steps, record_every=record_every)
    settle = args.settle if args.settle is not None else 0.5 * args.duration
    lc = metrics.limit_cycle(rec["t"], rec["w_last"], t_start=settle)
    result = {
        "model": args.model, "u": u, "u_meaning": u_help, "normal": normal,
        "normal_meaning": n_help, "h_s": h, "integrator": args.integrator,
        "precision": args.precision, "duration_s": args.duration, "settle_s": settle,
        "mean_speed_rad_s": lc.w_mean, "severity": lc.severity,
        "stick_fraction": lc.stick_fraction, "period_s": lc.period,
        "amplitude_rad_s": lc.amplitude,
        "natural_freqs_rad_s": [float(w) for w in model.natural_freqs()[:4]],
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(args.out.with_suffix(".npz"), **rec)
    args.out.with_suffix(".json").write_text(json.dumps(result, indent=2) + "\n")
    _plot(rec, result, args.out.with_suffix(".png"))
    return result


def _plot(rec: dict, result: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t, w = rec["t"], rec["w"]
    names = {"rig": ["motor", "rotor 2", "rotor 1 (brake)"], "ds2": ["top drive", "bit"]}
    labels = names.get(result["model"], [f"inertia {j}" for j in range(w.shape[1])])
    if w.shape[1] != len(labels):  # ideal speed drive or N-DOF: label first and last
        labels = [f"inertia {j}" for j in range(w.shape[1])]
        labels[-1] = "bit"
    fig, (ax1, ax3, ax2) = plt.subplots(1, 3, figsize=(15, 4.5),
                                        gridspec_kw={"width_ratios": [2, 1.2, 1]})
    cols = range(w.shape[1]) if w.shape[1] <= 4 else [0, w.shape[1] // 2, w.shape[1] - 1]
    period = result["period_s"]
    t_zoom = t[-1] - (5 * period if np.isfinite(period) else 0.1 * t[-1])
    zoom = t >= t_zoom
    for j in cols:
        ax1.plot(t, w[:, j], lw=0.6, label=labels[j])
        ax3.plot(t[zoom], w[zoom, j], lw=1.0, label=labels[j])
    ax1.set_xlabel("time [s]")
    ax1.set_ylabel("speed [rad/s]")
    ax1.set_title(f"{result['model']}: u = {result['u']:g}, normal = {result['normal']:g} N  "
                  f"(severity {result['severity']:.2f}, stuck {100*result['stick_fraction']:.0f} %)")
    ax1.legend(loc="upper right", fontsize=8)
    ax1.grid(alpha=0.3)
    ax3.set_xlabel("time [s]")
    ax3.set_title(f"last cycles (period {period:.3g} s)")
    ax3.grid(alpha=0.3)
    steady = t >= result["settle_s"]
    ax2.plot(rec["phi"][steady, -1], w[steady, -1], lw=0.6, color="C3")
    ax2.set_xlabel("twist of the last shaft segment [rad]")
    ax2.set_ylabel(f"{labels[-1]} speed [rad/s]")
    ax2.set_title("phase plane (steady state)")
    ax2.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    if args.command == "plot":
        from . import recording_plot

        return recording_plot.command(args)
    if args.command == "hil":
        from . import hil_cli

        return hil_cli.run_command(args)
    if args.command == "sweep":
        from . import sweep_cli

        return sweep_cli.run_command(args)
    if args.command == "diagnose":
        from . import gap_cli

        return gap_cli.command(args)
    if args.command == "relay":
        from . import faultlink_cli

        return faultlink_cli.command(args)
    if args.command == "sweep-plot":
        from . import sweep_plot

        return sweep_plot.command(args)
    if args.command == "estimate":
        from . import estimate_cli

        return estimate_cli.command(args)
    if args.command in ("analyze", "convergence"):
        from . import analysis_cli

        return analysis_cli.command(args)
    if args.command != "simulate":
        from . import board_cli

        return board_cli.run_command(args)
    try:
        result = simulate(args)
    except ParameterError as e:
        error(str(e))
        return EXIT_USAGE
    for k in ("mean_speed_rad_s", "severity", "stick_fraction", "period_s", "amplitude_rad_s"):
        print(f"{k:18} {result[k]:.4g}")
    print(f"wrote {args.out.with_suffix('.png')}, .npz, .json")
    return 0


def _board_parsers(sub: argparse._SubParsersAction) -> None:
    f = sub.add_parser("flash", help="write a firmware hex file to an Uno (avrdude)",
                       description="Flash the rig firmware with avrdude "
                                   "(-p m328p -c arduino -b 115200 -D). The command is printed "
                                   "before it runs.")
    f.add_argument("--port", required=True, help="serial port of the Uno, e.g. /dev/ttyACM0")
    f.add_argument("--hex", type=Path, default=Path("out/firmware/rig.hex"),
                   help="Intel hex file (default out/firmware/rig.hex, from make firmware)")
    f.add_argument("--dry-run", action="store_true", help="print the command, do not run it")

    st = sub.add_parser("status", help="version, status and parameters of a board",
                        description="Connect to a board (real port or the simulated board), "
                                    "check the protocol version and print its version, "
                                    "status flags, counters and parameters.")
    _add_board_args(st)
    st.add_argument("--json", action="store_true", help="print one JSON object")

    r = sub.add_parser("run", help="run an experiment file and record the telemetry",
                       description="Run a set-point schedule (TOML or JSON: rate_hz, optional "
                                   "mode, flush_interval_s, [params], and [[steps]] with "
                                   "duration_s, speed_rpm or duty, force_n) and write a "
                                   "recording directory (header.json, data.csv, events.jsonl, "
                                   "footer.json). The file is validated completely before "
                                   "anything runs.")
    r.add_argument("experiment", type=Path, help="experiment file (.toml or .json)")
    _add_board_args(r)
    r.add_argument("--out", type=Path, default=None,
                   help="recording directory (default out/runs/<file stem>-<UTC time>)")
    r.add_argument("--check", action="store_true",
                   help="only validate the file (no board needed)")
    r.add_argument("--allow-defaults", action="store_true",
                   help="run even when the board reports its EEPROM defaults "
                        "(FW_F_EEPROM_DEFAULTS: calibration lost or never saved)")

    pa = sub.add_parser("params", help="read, set and save a board's parameters",
                        description="Print the board's parameters; --set NAME=VALUE (repeatable) "
                                    "sets several at once: the board applies all of them or "
                                    "none. --save writes them (and the calibration) to its "
                                    "EEPROM. Names, units and ranges come from protocol.h; "
                                    "some only change while the motor and loops are off.")
    _add_board_args(pa)
    pa.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                    help="a parameter to set (repeatable)")
    pa.add_argument("--save", action="store_true", help="save to the board's EEPROM")

    ca = sub.add_parser("calibrate", help="zero the force sensor or find its gain",
                        description="--tare: the force sensor's zero from the current reading "
                                    "(brake released, nothing on the sensor). --load N: its "
                                    "gain from N newtons now on the sensor. Only with the motor "
                                    "and loops off. --save writes the result to the EEPROM.")
    _add_board_args(ca)
    cg = ca.add_mutually_exclusive_group(required=True)
    cg.add_argument("--tare", action="store_true", help="zero the sensor")
    cg.add_argument("--load", type=float, metavar="N", help="known load on the sensor, N")
    ca.add_argument("--save", action="store_true", help="save to the board's EEPROM")


def _add_board_args(p: argparse.ArgumentParser) -> None:
    g = p.add_mutually_exclusive_group()
    g.add_argument("--port", help="serial port of the board, e.g. /dev/ttyACM0")
    g.add_argument("--sim", action="store_true",
                   help="start the simulated board (out/bin/simboard running out/firmware/rig.elf)")
    p.add_argument("--sim-effects", type=Path, default=None, metavar="INI",
                   help="--sim: the virtual rig's real-world effects (hil/plant/README.md)")
    p.add_argument("--timeout", type=number_in(0.001, 60.0), default=DEFAULT_TIMEOUT_S,
                   help="reply timeout per attempt, s, on the wall clock and (--sim) the board's "
                        "(default %(default)s)")
    p.add_argument("--retries", type=number_in(0, 100, integer=True), default=DEFAULT_RETRIES,
                   help="resend a command this often when its reply is lost (default "
                        "%(default)s)")


if __name__ == "__main__":
    sys.exit(main())

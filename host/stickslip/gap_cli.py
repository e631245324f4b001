"""``stickslip diagnose``: the sim-to-real gap diagnosis of rig recordings, or
its blind validation on the virtual rig.

* ``diagnose RECORDING... [--holdout NAME...] [--exclude EFFECT...]``: where the
  rig model and the recordings disagree, which candidate effect explains it,
  how much it shrinks on held-out recordings; report.md with figures.
* ``diagnose --csv RUN.csv... --map MAP.toml...``: the same on recordings from
  another rig (CSV files and a channel map, :mod:`stickslip.gap_io`; run names
  are the file stems); ``--export-csv RECORDING... --out DIR`` writes ours so.
* ``diagnose --blind [--generator G] [--short]``: cases with a known truth from
  the virtual rig and from an independently written generator, diagnosed
  without being told; top-1 accuracy, effects left within the noise, false
  attribution.

Exit codes: 0 done, 1 an output could not be written, 2 bad arguments or input.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from . import gap as G
from . import gap_blind as B
from . import gap_io
from . import gap_report
from . import gap_rig as GR
from . import recorder
from .cli_common import EXIT_FAIL, EXIT_OK, EXIT_USAGE, error_for

_err = error_for("diagnose")
#: the largest --shift, samples
SHIFT_MAX = 50


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("diagnose", help="sim-to-real gap: where, which effect, how much",
                       description="Diagnose the gap between the rig model and recordings of "
                                   "`stickslip run`: localise the residuals (signal, regime, "
                                   "band, time, set-point), fit each candidate effect on the "
                                   "training recordings and score it on the held-out ones, "
                                   "and say what explains the gap, or that nothing does. "
                                   "With --blind: the validation on withheld-effect cases of "
                                   "the virtual rig.")
    p.add_argument("recordings", nargs="*", type=Path, metavar="RECORDING",
                   help="recording directories (at least two)")
    p.add_argument("--csv", nargs="+", type=Path, default=None, metavar="RUN.csv",
                   help="runs from another rig: CSV files (with --map) instead of recordings")
    p.add_argument("--map", nargs="+", type=Path, default=None, metavar="MAP.toml",
                   help="--csv: the channel map, one for all files or one per file "
                        "(docs/examples/foreign_map.toml)")
    p.add_argument("--export-csv", nargs="+", type=Path, default=None, metavar="RECORDING",
                   help="write recordings as CSV files and channel maps to --out, and stop")
    p.add_argument("--holdout", nargs="*", default=None, metavar="NAME",
                   help="runs held out: recording directory names or CSV file stems "
                        "(default: every third)")
    names = [e.name for e in GR.library()]
    p.add_argument("--exclude", nargs="*", default=[], metavar="EFFECT", choices=names,
                   help="candidates left out of the library")
    p.add_argument("--shift", type=int, default=0, metavar="SAMPLES",
                   help="move the measurements this many samples later against the inputs "
                        "before diagnosing (the correction a 'misaligned' verdict gives; "
                        f"-{SHIFT_MAX}..{SHIFT_MAX}, default 0)")
    p.add_argument("--sequence", type=float, default=None, metavar="REST_S",
                   help="the runs were recorded one after the other on the rig, in the order "
                        "given, REST_S seconds apart: slow states (a pad's or a winding's "
                        "temperature, wear) carry from run to run (0..1e6; default: each run "
                        "starts afresh)")
    p.add_argument("--blind", action="store_true", help="run the blind validation instead")
    p.add_argument("--cases", type=int, default=None,
                   help="--blind, virtual rig: effect rounds x 8 + 14 (default: the standard "
                        "38 cases)")
    p.add_argument("--generator", choices=("virtual", "independent", "both"), default="both",
                   help="--blind: the truth: the virtual rig, the independently written "
                        "generator (stickslip.gap_truth, read as CSV), or both (default)")
    p.add_argument("--short", action="store_true",
                   help="--blind: a subset of each generator's cases (the test suite's)")
    p.add_argument("--draw", type=int, default=0, metavar="K",
                   help="--blind, independent generator: its cases drawn from other seeds "
                        "(0..1000; default 0, the standard draw)")
    p.add_argument("--jobs", type=int, default=None, help="--blind: processes (default all)")
    p.add_argument("--validation", type=Path, default=None,
                   help="a blind-validation score (validation.json) to quote in the report")
    p.add_argument("--out", type=Path, default=Path("out/diagnosis"),
                   help="output directory (default out/diagnosis)")


def _blind(args: argparse.Namespace) -> int:
    """The blind validation on each generator asked for: every case printed as
    it ends (stderr), the verdicts and the score (stdout), validation.json."""
    gens = B.GENERATORS if args.generator == "both" else (
        (B.GENERATORS[0],) if args.generator == "virtual" else (B.GENERATORS[1],))
    scores, cases = {}, []
    for gen in gens:
        if gen == B.GENERATORS[0]:
            rounds = 3 if args.cases is None else max(1, (args.cases - 14) // len(B.EFFECTS))
            specs = B.SHORT_CASES if args.short else B.standard_cases(rounds)
        else:
            specs = B.truth_specs(short=args.short, draw=args.draw)
        done = [0]

        def tick(r: B.CaseResult, n: int = len(specs), gen: str = gen) -> None:
            done[0] += 1
            print(f"  [{gen} {done[0]}/{n}] {r.kind} {r.effect}: {r.verdict}", file=sys.stderr)
        res = B.run_all(specs, args.jobs, gen, progress=tick)
        for r in res:
            print(f"{'ok  ' if r.correct else 'MISS'} {gen:11} {r.kind:7} {str(r.effect):32} -> "
                  f"{r.verdict}: {', '.join(r.explanation) or '-'}")
        scores[gen] = B.score(res)
        cases += [r.__dict__ for r in res]
    for gen, sc in scores.items():
        print(B.describe_score(sc, gen))
    try:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "validation.json").write_text(json.dumps(
            {"scores": scores, "cases": cases}, indent=1, default=str) + "\n")
    except OSError as e:
        _err(f"cannot write {args.out}: {e}")
        return EXIT_FAIL
    return EXIT_OK


def _export(args: argparse.Namespace) -> int:
    for p in args.export_csv:
        try:
            rec = recorder.load(p)
        except recorder.RecordingError as e:     # it names the file, row and column
            _err(str(e))
            return EXIT_USAGE
        except (OSError, ValueError, KeyError) as e:
            _err(f"recording {p}: cannot read it ({e})")
            return EXIT_USAGE
        try:
            args.out.mkdir(parents=True, exist_ok=True)
            m = gap_io.export_csv(rec, args.out / f"{p.name}.csv")
        except (ValueError, KeyError) as e:
            _err(f"recording {p}: cannot export it ({e})")
            return EXIT_USAGE
        except OSError as e:
            _err(f"cannot write {args.out}: {e}")
            return EXIT_FAIL
        print(f"wrote {m.with_suffix('.csv')} and {m}")
    return EXIT_OK


def _csv_runs(args: argparse.Namespace) -> list[G.GapRun] | None:
    """The --csv runs (None: an error was printed)."""
    if args.map is None:
        _err("--csv needs --map MAP.toml (the channel map)")
        return None
    if len(args.csv) < 2:
        _err("at least two CSV runs are needed (one to fit, one to check)")
        return None
    stems = [p.stem for p in args.csv]
    dup = next((s for s in stems if stems.count(s) > 1), None)
    if dup is not None:
        _err(f"--csv: two files named {dup!r}: run names (the file stems) must differ")
        return None
    try:
        return gap_io.read_runs(args.csv, args.map)
    except OSError as e:
        _err(f"cannot read {e.filename}: {e.strerror}")
    except ValueError as e:
        _err(str(e))
    return None


def _csv_conflict(args: argparse.Namespace) -> str | None:
    """Why --csv, --map or --export-csv do not go with the other arguments, or None."""
    for opt, given in (("--csv", args.csv), ("--export-csv", args.export_csv)):
        if given is not None and (args.recordings or args.blind):
            return f"{opt} takes no RECORDING arguments and no --blind"
    if args.csv is not None and args.export_csv is not None:
        return "--csv and --export-csv exclude each other"
    if args.map is not None and args.csv is None:
        return "--map goes with --csv"
    return None


def command(args: argparse.Namespace) -> int:
    conflict = _csv_conflict(args)
    if conflict:
        _err(conflict)
        return EXIT_USAGE
    if args.export_csv is not None:
        return _export(args)
    if not 0 <= args.draw <= 1000:
        _err(f"--draw {args.draw}: allowed 0..1000")
        return EXIT_USAGE
    if args.blind:
        if args.recordings:
            _err("--blind takes no recordings")
            return EXIT_USAGE
        return _blind(args)
    if args.csv is None and len(args.recordings) < 2:
        _err("at least two recordings are needed (one to fit, one to check)")
        return EXIT_USAGE
    runs = _csv_runs(args) if args.csv is not None else []
    if runs is None:
        return EXIT_USAGE
    for p in args.recordings:       # none with --csv
        try:
            runs.append(GR.run_from_recording(p.name, recorder.load(p)))
        except recorder.RecordingError as e:     # it names the file, row and column
            _err(str(e))
            return EXIT_USAGE
        except (OSError, ValueError, KeyError) as e:
            _err(f"recording {p}: cannot read it ({e})")
            return EXIT_USAGE
    for src, run in zip([*(args.csv or []), *args.recordings], runs):
        try:
            GR.check_run_length(run)
        except ValueError as e:
            _err(f"{src}: too short for the diagnosis: {e}")
            return EXIT_USAGE
    if not -SHIFT_MAX <= args.shift <= SHIFT_MAX:
        _err(f"--shift {args.shift}: allowed -{SHIFT_MAX}..{SHIFT_MAX} samples")
        return EXIT_USAGE
    runs = [G.shifted(r, args.shift) for r in runs]
    if args.sequence is not None:
        try:
            runs = G.in_sequence(runs, args.sequence)
        except ValueError as e:
            _err(f"--sequence: {e}")
            return EXIT_USAGE
    lib = [e for e in GR.library() if e.name not in set(args.exclude)]
    blind = None
    if args.validation is not None:
        try:
            scores = json.loads(args.validation.read_text())["scores"]
            blind = [B.describe_score(sc, gen) for gen, sc in scores.items()]
        except (OSError, ValueError, KeyError, TypeError) as e:
            _err(f"--validation {args.validation}: not a validation.json of "
                 f"`stickslip diagnose --blind` ({e})")
            return EXIT_USAGE
    try:
        d = G.diagnose(GR.RigGapModel(), runs, lib, holdout=args.holdout,
                       signatures=GR.signatures, progress=lambda s: print(f"  fitting {s}",
                                                                          file=sys.stderr))
    except ValueError as e:
        _err(str(e))
        return EXIT_USAGE
    print(d.summary())
    for m in d.messages:
        print(f"  {m}")
    try:
        path, localized = gap_report.write(d, GR.RigGapModel(), runs, lib, args.out,
                                           blind=blind)
    except OSError as e:
        _err(f"cannot write {args.out}: {e}")
        return EXIT_FAIL
    if localized:
        print(f"  localized: {localized}")
    print(f"wrote {path}")
    return EXIT_OK


__all__ = ["add_parser", "command"]

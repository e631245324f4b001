"""``stickslip sweep-plot RESULTS``: the figures of a finished (or partial) sweep.

Per line of the fixed axis (e.g. one pad force, one WOB): the bifurcation
diagram (bit-speed extrema against the swept parameter, sweep up and down
overlaid) and the severity curve(s) with the acceptance limit; when both axes
have several values: the 2D torsional-vibration map (severity, the stick-slip
boundary, the limit contour) and its 3D surface. ``summary.json`` lists, per
line, the stick-slip range of each direction and the hysteresis (where up and
down disagree: the jumps).

Exit codes: 0 done, 1 an output could not be written, 2 no sweep results there.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from . import analysis_plots as AP
from . import sweep as S
from .analysis import DEFAULT_SEVERITY_LIMIT
from .cli_common import EXIT_FAIL, EXIT_OK, EXIT_USAGE, error

#: Up and down in the same regime but this far apart in severity: reported too.
HYSTERESIS_SEVERITY = 0.25
LABELS = {"speed_rpm": ("motor speed [RPM]", "surface speed [RPM]"),
          "force_n": ("pad normal force [N]", "pad normal force [N]"),
          "wob_n": ("weight on bit [kN]", "weight on bit [kN]")}


@dataclass
class Branch:
    """One direction of one line: set-points in the order they ran."""

    direction: str
    param: np.ndarray              # swept values (RPM, N)
    severity: np.ndarray
    stick_fraction: np.ndarray
    extrema: list[np.ndarray] = field(default_factory=list)   # bit-speed maxima + minima


def _label(sw: dict[str, Any], axis: str) -> str:
    return LABELS[axis][0 if sw["model"] == "rig" else 1]


def _scale(axis: str) -> float:
    return 1e-3 if axis == "wob_n" else 1.0       # WOB in kN on the figures


def load_branches(out: Path) -> tuple[dict[str, Any], dict[int, list[Branch]]]:
    """The index's sweep description and, per line, its branches (first repeat)."""
    idx = S.load_index(out)
    sw = idx["sweep"]
    swept, load_axis = sw["swept"], S.AXES[sw["model"]][1]
    rows: dict[tuple[int, int], list[tuple[dict[str, Any], dict[str, np.ndarray]]]] = {}
    for entry in idx["points"]:
        path = out / S.POINTS_DIR / f"{entry['key']}.npz"
        meta, arrays = S.load_point(path)
        rows.setdefault((meta["line"], meta["branch"]), []).append((meta, arrays))
    lines: dict[int, list[Branch]] = {}
    for (line, _), pts in sorted(rows.items()):
        pts.sort(key=lambda p: p[0]["index"])
        key = "speed_rpm" if swept == "speed_rpm" else load_axis
        b = Branch(pts[0][0]["direction"],
                   np.array([p[0][key] for p in pts], float),
                   np.array([p[0]["severity"] for p in pts], float),
                   np.array([p[0]["stick_fraction"] for p in pts], float),
                   [np.concatenate([p[1]["maxima"], p[1]["minima"]]) for p in pts])
        have = [x.direction for x in lines.get(line, [])]
        if b.direction not in have:          # repeats: the first of each direction
            lines.setdefault(line, []).append(b)
    return sw, lines


def hysteresis(up: Branch, down: Branch) -> dict[str, Any]:
    """Where the two directions disagree: ``range`` where one sticks and slips
    and the other does not (the jumps' coexistence range, or None), and
    ``severity_differs`` where both agree on the regime but their severities
    differ by more than HYSTERESIS_SEVERITY (two coexisting oscillations)."""
    common = np.intersect1d(up.param, down.param)
    u = {p: (s, f > 0) for p, s, f in zip(up.param, up.severity, up.stick_fraction)}
    d = {p: (s, f > 0) for p, s, f in zip(down.param, down.severity, down.stick_fraction)}
    jumps = [float(p) for p in common if u[p][1] != d[p][1]]
    differ = [float(p) for p in common
              if u[p][1] == d[p][1] and abs(u[p][0] - d[p][0]) > HYSTERESIS_SEVERITY]
    return {"range": [min(jumps), max(jumps)] if jumps else None, "points": jumps,
            "severity_differs": differ}


def _stick_range(b: Branch) -> list[float] | None:
    p = b.param[b.stick_fraction > 0]
    return [float(p.min()), float(p.max())] if p.size else None


def plot(out: Path, fig_dir: Path, limit: float = DEFAULT_SEVERITY_LIMIT) -> dict[str, Any]:
    sw, lines = load_branches(out)
    swept = sw["swept"]
    fixed = "speed_rpm" if swept != "speed_rpm" else S.AXES[sw["model"]][1]
    fixed_vals = sw["speed_rpm"] if fixed == "speed_rpm" else sw["load"]
    xs, xl = _scale(swept), _label(sw, swept)
    summary: dict[str, Any] = {"sweep_file": sw["source"], "model": sw["model"], "lines": [],
                               "figures": []}
    # a grid swept one way is a map: its per-line figures would only repeat it
    per_line = len(lines) <= 4 or any(len(bs) > 1 for bs in lines.values())
    for line, branches in lines.items():
        level = fixed_vals[line]
        name, unit = _label(sw, fixed).rstrip("]").split(" [")
        what = f"{sw['model']}, {name} {level * _scale(fixed):g} {unit}"
        by = {b.direction: b for b in branches}
        up, down = by.get("up"), by.get("down")
        first = up or down
        assert first is not None
        ent: dict[str, Any] = {"fixed": {fixed: level}}
        for b in branches:
            ent[f"stick_slip_{b.direction}"] = _stick_range(b)
        if up is not None and down is not None:
            ent["hysteresis"] = hysteresis(up, down)
        summary["lines"].append(ent)
        if len(first.param) < 2 or not per_line:
            continue
        bif = fig_dir / f"bifurcation_L{line:03d}.png"
        AP.bifurcation_diagram(
            first.param * xs, first.extrema, bif,
            param_down=down.param * xs if (down is not None and up is not None) else None,
            points_down=down.extrema if (down is not None and up is not None) else None,
            param_label=xl, y_label="bit / rotor-1 speed extrema [rad/s]",
            title=f"bifurcation diagram: {what}")
        sev = fig_dir / f"severity_L{line:03d}.png"
        second = None
        if up is not None and down is not None:
            second = (down.param * xs, down.severity, "sweep down")
        AP.severity_curve(first.param * xs, first.severity, sev, limit=limit,
                          label=f"sweep {first.direction}", second=second, param_label=xl,
                          title=f"stick-slip severity: {what}")
        summary["figures"] += [str(bif), str(sev)]
    if len(lines) > 1 and all(len(bs[0].param) > 1 for bs in lines.values()):
        x = np.array(lines[0][0].param) * xs
        order = sorted(lines)
        y = np.array([fixed_vals[i] for i in order]) * _scale(fixed)
        if all(len(lines[i][0].param) == len(x) for i in order):
            sev = np.array([lines[i][0].severity for i in order])
            sf = np.array([lines[i][0].stick_fraction for i in order])
            m2 = fig_dir / "severity_map.png"
            m3 = fig_dir / "severity_surface.png"
            title = f"torsional vibration map: {sw['model']}"
            AP.severity_map(x, y, sev, m2, stick_fraction=sf, limit=limit, x_label=xl,
                            y_label=_label(sw, fixed), title=title)
            AP.severity_surface(x, y, sev, m3, limit=limit, x_label=xl,
                                y_label=_label(sw, fixed), title=title)
            summary["figures"] += [str(m2), str(m3)]
    return summary


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("sweep-plot", help="figures of sweep results (bifurcation, severity, maps)",
                       description="Draw the figures of a sweep's results directory (written "
                                   "by `stickslip sweep`): per line of the fixed axis the "
                                   "bifurcation diagram (sweep up and down overlaid) and the "
                                   "severity curves; for a 2D grid the severity map and its 3D "
                                   "surface. Writes PNGs and summary.json (stick-slip ranges, "
                                   "hysteresis).")
    p.add_argument("results", type=Path, help="results directory (with index.json)")
    p.add_argument("--out", type=Path, default=None,
                   help="figure directory (default RESULTS/figures)")
    p.add_argument("--limit", type=float, default=DEFAULT_SEVERITY_LIMIT,
                   help="severity acceptance limit (default %(default)s)")


def command(args: argparse.Namespace) -> int:
    if not (args.results / S.INDEX).exists():
        error(f"{args.results}: no {S.INDEX} (not a sweep's results directory; run "
              "`stickslip sweep` first)", "sweep-plot")
        return EXIT_USAGE
    fig_dir = args.out or args.results / "figures"
    try:
        summary = plot(args.results, fig_dir, args.limit)
        (fig_dir / "summary.json").parent.mkdir(parents=True, exist_ok=True)
        (fig_dir / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    except OSError as e:
        error(f"cannot write {fig_dir}: {e}", "sweep-plot")
        return EXIT_FAIL
    for ent in summary["lines"]:
        parts = [f"{k} {v}" for k, v in ent.items() if k != "fixed"]
        print(f"{ent['fixed']}: " + "; ".join(parts))
    print(f"wrote {len(summary['figures'])} figures and summary.json to {fig_dir}")
    return EXIT_OK


__all__ = ["Branch", "add_parser", "command", "hysteresis", "load_branches", "plot"]

"""The diagnosis report: where (the gap map of the base model on held-out
runs), which (the ranking with its evidence), how much (the gap before and
after, per output and for the stick-slip metrics, on held-out runs), the
residual tests before and after, and the blind-validation score when given.
Markdown with PNG figures, plus diagnosis.json.

Any model following :mod:`stickslip.gap`'s protocols: the regimes (stick,
slip, ...) and the stick-slip metrics are of the model's ``regime_signal``
(:func:`regime_signal`), and left out for a model without one."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from . import gap as G
from . import gap_plots, gap_where, metrics

#: The rig's bit speed: the regime signal of a model that names none.
RIG_BIT_SPEED = "w_rotor1"


def regime_signal(model: G.GapModel) -> str | None:
    """The measured output that defines stick and slip: the model's optional
    ``regime_signal`` attribute (None: no regimes, no stick-slip metrics); by
    default the rig's bit speed when the model has it among its outputs."""
    default = RIG_BIT_SPEED if RIG_BIT_SPEED in model.outputs else None
    return getattr(model, "regime_signal", default)


def _where_runs(model: G.GapModel, values: dict[str, float], runs: Sequence[G.GapRun],
                bit: str | None) -> list[gap_where.Comparison]:
    sim = G.compared_outputs(model)
    return [gap_where.Comparison(r.name, r.rate_hz, r.outputs, sim(values, r), r.inputs,
                                 r.setpoint, regime_signal=bit) for r in runs]


def _stick_metrics(w: np.ndarray, rate_hz: float) -> dict[str, float]:
    ok = np.isfinite(w)
    w = w[ok]
    return {"severity": metrics.severity(w), "stick_fraction": metrics.stick_fraction(w, 0.05)}


def free_runs(model: G.GapModel, values: dict[str, float], runs: Sequence[G.GapRun]
              ) -> dict[str, dict[str, np.ndarray]]:
    """Each run's outputs of a free run of the model, by run name."""
    return {r.name: model.simulate(values, r) for r in runs}


def metric_errors(free: dict[str, dict[str, np.ndarray]], runs: Sequence[G.GapRun],
                  bit: str | None) -> dict[str, float]:
    """Mean absolute error of the bit's stick-slip metrics (severity, stick
    fraction) of the free runs ``free`` (free_runs) against the measured, over
    ``runs``; empty without a ``bit`` (regime_signal) or when the runs do not
    measure it."""
    errs: dict[str, list[float]] = {}
    for r in runs:
        if bit is None or bit not in r.outputs:
            continue
        meas = _stick_metrics(r.outputs[bit], r.rate_hz)
        sim = _stick_metrics(free[r.name][bit], r.rate_hz)
        for k in meas:
            errs.setdefault(k, []).append(abs(sim[k] - meas[k]))
    return {k: float(np.mean(v)) for k, v in errs.items()}


def how_much(model: G.GapModel, base_values: dict[str, float], best: G.GapModel | None,
             best_values: dict[str, float] | None, runs: Sequence[G.GapRun],
             free_base: dict[str, dict[str, np.ndarray]],
             free_best: dict[str, dict[str, np.ndarray]] | None,
             bit: str | None) -> dict[str, Any]:
    """Per held-out run and output: NRMSE before and after (of the outputs the
    gap compares, G.compared_outputs); with a ``bit`` (regime_signal), the
    stick-slip metrics of its speed in the free runs given (free_runs):
    measured, base, best."""
    out: dict[str, Any] = {}
    for r in runs:
        sb = G.compared_outputs(model)(base_values, r)
        sa = G.compared_outputs(best)(best_values, r) if best is not None else None
        row: dict[str, Any] = {}
        for o in model.outputs:
            y = r.outputs[o]
            ok = np.isfinite(y) & np.isfinite(sb[o])
            den = float(np.std(y[ok])) or 1.0
            row[o] = {"before": float(np.sqrt(np.mean((y[ok] - sb[o][ok]) ** 2)) / den)}
            if sa is not None:
                ok2 = ok & np.isfinite(sa[o])
                row[o]["after"] = float(np.sqrt(np.mean((y[ok2] - sa[o][ok2]) ** 2)) / den)
        if bit is not None and bit in r.outputs:
            m = {"measured": _stick_metrics(r.outputs[bit], r.rate_hz),
                 "base": _stick_metrics(free_base[r.name][bit], r.rate_hz)}
            if free_best is not None:
                m["best"] = _stick_metrics(free_best[r.name][bit], r.rate_hz)
            row["stick_slip"] = m
        out[r.name] = row
    return out


def _overlay(model: G.GapModel, best: G.GapModel | None, run: G.GapRun,
             sb: dict[str, np.ndarray], sa: dict[str, np.ndarray] | None, path: Path) -> None:
    """The measured outputs of ``run`` against the free runs ``sb`` (base) and
    ``sa`` (best)."""
    plt = gap_plots._plt()
    outs = list(model.outputs)
    fig, axes = plt.subplots(len(outs), 1, figsize=(11, 2.6 * len(outs)), sharex=True,
                             squeeze=False)
    t = np.arange(run.n) / run.rate_hz
    for ax, o in zip(axes[:, 0], outs):
        ax.plot(t, run.outputs[o], lw=0.8, color="k", label="measured")
        ax.plot(t, sb[o], lw=0.8, color="C0", label="base model")
        if sa is not None:
            ax.plot(t, sa[o], lw=0.8, ls="--", color="C3", label=f"with {best.name.split(' + ', 1)[-1]}")
        ax.set_ylabel(o)
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=8, loc="upper right")
    axes[0, 0].set_title(f"held-out run {run.name}: measured against the models (free runs)")
    axes[-1, 0].set_xlabel("time [s]")
    gap_plots._save(fig, path)


def write(d: G.Diagnosis, base: G.GapModel, runs: Sequence[G.GapRun],
          candidates: Sequence[Any], out: Path, *, blind: Sequence[str] | None = None,
          title: str = "sim-to-real gap diagnosis") -> tuple[Path, str | None]:
    """report.md, figures and diagnosis.json into ``out``; returns the report's
    path and, for an unexplained gap, where it is localized."""
    out.mkdir(parents=True, exist_ok=True)
    hold = [r for r in runs if r.name in set(d.holdout)]
    bit = regime_signal(base)
    where = gap_where.localize(_where_runs(base, d.base.values, hold, bit))
    gap_plots.gap_map(where, out / "gap_map.png", title="gap map: base model, held-out runs")
    ranked = d.candidates + d.pairs
    # free runs of the base and of every ranked candidate, once each
    free = {"base": free_runs(base, d.base.values, hold)}
    free.update({c.name: free_runs(G.extended(base, candidates, c), c.fit.values, hold)
                 for c in ranked})
    best_model = best_values = free_best = None
    where_after = None
    chosen = d.chosen
    if chosen is not None:
        best_model, best_values = G.extended(base, candidates, chosen), chosen.fit.values
        free_best = free[chosen.name]
        where_after = gap_where.localize(_where_runs(best_model, best_values, hold, bit))
        gap_plots.gap_map(where_after, out / "gap_map_after.png",
                          title=f"gap map with {chosen.name}, held-out runs")
    _overlay(base, best_model, hold[0], free["base"][hold[0].name],
             None if free_best is None else free_best[hold[0].name], out / "overlay.png")
    hm = how_much(base, d.base.values, best_model, best_values, hold, free["base"], free_best,
                  bit)
    errors = {name: metric_errors(f, hold, bit) for name, f in free.items()}

    # where the gap is (or what the named effect leaves), next to the verdict
    localized = None
    if d.verdict == "unexplained":
        localized = _localized(where, d.above_floor)
    elif d.verdict == "partly explained" and where_after is not None:
        localized = "left: " + _localized(where_after, d.left_above)
    L = [f"# {title}", "", f"**{d.summary()}**", ""]
    if localized:
        L += [f"**localized: {localized}**", ""]
    L += [f"- training runs: {', '.join(d.train)}; held out: {', '.join(d.holdout)}",
          f"- base model: {d.base.model_name}; fitted {', '.join(f'{k} = {v:.4g}' for k, v in d.base.values.items() if k in {p.name for p in base.params()})}",
          f"- held-out gap (mean normalised RMS residual over the outputs, "
          f"{_compared_note(base)}): base {d.base_gap_holdout:.4f}; a perfect model would "
          f"leave {d.floor.describe()} ({_floor_note(d.floor)})"]
    L += [f"- {m}" for m in d.problems + d.messages]
    L += ["", "| output | base held-out gap | a perfect model's (floor) | limit | above |",
          "|---|---|---|---|---|"]
    for o, v in d.floors().items():
        L.append(f"| {o} | {v['gap']:.4f} | {v['floor']:.4f} +- {v['floor_sd']:.4f} | "
                 f"{v['limit']:.4f} | {'yes' if o in d.above_floor else 'no'} |")
    if d.alignment is not None:
        L += ["", f"Alignment (best measurement shift per output, samples): "
                  f"{d.alignment.describe()}"]
    L += ["", "## Where", ""] + [f"- {s}" for s in where.summary()] + ["", "![gap map](gap_map.png)", ""]
    L += ["## Which", "",
          "Each candidate is fitted on the training runs (its parameters and a bounded re-fit "
          "of the base's), then scored on the held-out runs; share = the part of the base's "
          "gap above the floor it removes (per output, averaged), shrink = 1 - held-out gap / "
          "base held-out gap, each with a bootstrap 95 % interval over held-out runs; dBIC on the "
          "training runs (negative favours the candidate)"
          + (f"; the errors of the stick-slip severity and stick fraction of {bit} in free runs "
             "against the measured, mean over held-out runs." if bit else "."), "",
          "| rank | effect | share above floor | 95 % CI | shrink | 95 % CI | dBIC | P(best) | "
          "significant | " + ("severity error | stick-fraction error | " if bit else "")
          + "fitted |",
          "|---|---|---|---|---|---|---|---|---|" + ("---|---|" if bit else "") + "---|"]

    def errs(name: str) -> str:
        """The stick-slip metric errors' cells (none without a regime signal)."""
        if not bit:
            return ""
        e = errors[name]
        return (f"{e.get('severity', math.nan):.3f} | "
                f"{e.get('stick_fraction', math.nan):.3f} | ")

    L.append(f"| - | base model | | | | | | | | {errs('base')}|")
    for i, c in enumerate(ranked, 1):
        vals = ", ".join(f"{k.split('.')[-1]} {v:.3g}" for k, v in c.effect_values.items())
        L.append(f"| {i} | {c.label} | {100 * c.share:.0f} % | {100 * c.share_ci[0]:.0f} .. "
                 f"{100 * c.share_ci[1]:.0f} % | {100 * c.shrink:.1f} % | "
                 f"{100 * c.shrink_ci[0]:.1f} .. "
                 f"{100 * c.shrink_ci[1]:.1f} % | {c.delta_bic:.0f} | {c.p_best:.2f} | "
                 f"{'yes' if c.significant else 'no'} | {errs(c.name)}{vals} |")
    ev = [c for c in d.candidates if c.evidence]
    if ev:
        L += ["", "Signatures in the base model's held-out residual:", ""]
        for c in ev:
            L.append(f"- {c.name}: " + "; ".join(
                f"{run}: " + (", ".join(f"{k} {v:.4g}" for k, v in e.items()) or "-")
                for run, e in c.evidence.items()))
    L += ["", "## How much", "", "| held-out run | output | NRMSE before | after |",
          "|---|---|---|---|"]
    for run, row in hm.items():
        for o in base.outputs:
            a = row[o].get("after")
            L.append(f"| {run} | {o} | {row[o]['before']:.4f} | "
                     f"{'' if a is None else f'{a:.4f}'} |")
    per_output = (G.output_shrinks(d.base_score, d.best_score)
                  if d.best_score is not None else {})
    if per_output:
        L += ["", "Per output over the held-out runs, with a 95 % bootstrap interval over them:",
              "", "| output | NRMSE before | after | shrink | 95 % CI |", "|---|---|---|---|---|"]
        for o, v in per_output.items():
            L.append(f"| {o} | {v['before']:.4f} | {v['after']:.4f} | {100 * v['shrink']:.1f} % "
                     f"| {100 * v['shrink_ci'][0]:.1f} .. {100 * v['shrink_ci'][1]:.1f} % |")
    if bit:
        L += _stick_slip_lines(hm, bit)
    L += ["", "Residual whiteness (Ljung-Box on the held-out residuals):", ""]
    for name, rep in (("before", where), ("after", where_after)):
        if rep is None:
            continue
        L.append(f"- {name}: " + "; ".join(
            f"{w.signal} {w.verdict} (p {w.p_value:.2g}, {100 * w.fraction_outside:.0f} % of "
            f"lags outside)" for w in rep.whiteness))
    L += ["", "![overlay](overlay.png)"]
    if where_after is not None:
        L += ["", "![gap map after](gap_map_after.png)"]
    if blind:
        L += ["", "## Validation (blind cases)", ""]
        L += [f"- {line}" for line in blind]
    (out / "report.md").write_text("\n".join(L) + "\n")
    doc = {"verdict": d.verdict, "explanation": d.explanation, "summary": d.summary(),
           "localized": localized, "problems": d.problems, "regime_signal": bit,
           "base_gap_holdout": d.base_gap_holdout, "noise_floor": d.noise_floor,
           "floor": {"method": d.floor.method, "per_output": d.floors(),
                     "above": d.above_floor, "left_above": d.left_above},
           "alignment": None if d.alignment is None else
           {"shift": d.alignment.shift, "per_output": d.alignment.per_output},
           "unidentified": d.unidentified,
           "ranking": [dict(c, stick_slip_errors=errors[c["effect"]]) for c in d.ranking()],
           "base_stick_slip_errors": errors["base"], "where": where.as_dict(), "how_much": hm,
           "per_output": per_output,
           "train": d.train, "holdout": d.holdout, "messages": d.messages, "blind": blind}
    (out / "diagnosis.json").write_text(json.dumps(doc, indent=1, default=_json) + "\n")
    return out / "report.md", localized


def _stick_slip_lines(hm: dict[str, Any], bit: str) -> list[str]:
    """The report's table of the stick-slip metrics of ``bit`` (how_much's)."""
    L = ["", f"Stick-slip of {bit}, measured and in free runs of the models:", "",
         "| held-out run | severity: measured | base | best | stick fraction: measured | base "
         "| best |", "|---|---|---|---|---|---|---|"]
    for run, row in hm.items():
        s = row.get("stick_slip")
        if not s:
            continue
        b = s.get("best", {})
        L.append(f"| {run} | {s['measured']['severity']:.3f} | {s['base']['severity']:.3f} | "
                 f"{b.get('severity', math.nan):.3f} | {s['measured']['stick_fraction']:.3f} | "
                 f"{s['base']['stick_fraction']:.3f} | {b.get('stick_fraction', math.nan):.3f} |")
    return L


def _localized(where: gap_where.WhereReport, above: Sequence[str]) -> str:
    """Where the gap is, for the outputs above their floor (the headline's),
    each with its regime, band and tests; the energy ranking when none is."""
    if not above:
        return "; ".join(where.summary()[:2])
    return (f"the gap above the floor is in {', '.join(above)}; "
            + "; ".join(where.signal_summary(o) for o in above))


def _floor_note(floor: G.Floor) -> str:
    if floor.method == "simulated":
        return (f"{len(floor.res)} simulated recordings of the held-out runs by the fitted "
                "model, measured and scored as the runs")
    return "the declared sensor noise; the model cannot simulate its measurement"


def _compared_note(model: G.GapModel) -> str:
    """How the compared outputs are made, for the report's reader."""
    if not hasattr(model, "predict"):
        return "of free runs"
    shoot = getattr(model, "shoot_s", None)
    return ("of the model restarted from the measured state" +
            (f" every {shoot:g} s" if shoot else ""))


def _json(o: Any) -> Any:
    if isinstance(o, (np.floating, np.integer)):
        v = o.item()
        return None if isinstance(v, float) and not math.isfinite(v) else v
    if isinstance(o, np.ndarray):
        return o.tolist()
    return str(o)


__all__ = ["RIG_BIT_SPEED", "free_runs", "how_much", "metric_errors", "regime_signal", "write"]

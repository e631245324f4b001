"""Sim-to-real gap diagnosis: which unmodelled effect explains where a model
and its rig disagree, and how far adding it shrinks the gap on runs not used
to fit it. Model-agnostic: the rig and the drill strings are instances
(:mod:`stickslip.gap_rig`); a user plugs in any model and candidate effects
that follow the two small protocols below.

* :class:`GapModel`: named, bounded parameters; ``simulate(values, run)``
  returns the model's outputs at the run's samples (same names as the run's
  measured outputs); optionally ``predict(values, run)``, the outputs
  restarted from measured states, which fits then minimise (self-excited
  oscillations drift in phase in a free run) and held-out runs are scored on
  (:func:`compared_outputs`).
* :class:`Effect`: a candidate; its own bounded parameters;
  ``extend(model)`` returns the model with the effect added (its parameters
  appended), and optionally ``signature(run, residual)`` evidence.

:func:`diagnose` fits the base (its parameters within their bounds) on the
training runs, then each candidate (its parameters plus a bounded re-fit of
the base's, so a flexible term cannot swallow the physics), scores everything
on the held-out runs (gap = mean normalised RMS residual over the outputs),
bootstraps the shrink over held-out runs, tries pairs when no single effect is
enough, and returns a :class:`Diagnosis` whose verdict is one of "explained",
"no significant gap" or "unexplained" (never a forced attribution).
"""

from __future__ import annotations

import concurrent.futures as cf
import math
import os
from dataclasses import dataclass, field
from typing import Any, Callable, Protocol, Sequence

import numpy as np
from scipy import optimize

#: A candidate counts when it shrinks the held-out gap by at least this much
#: (relative), with the bootstrap's lower bound above MIN_SHRINK_LOW.
MIN_SHRINK = 0.10
MIN_SHRINK_LOW = 0.03
#: The base's held-out gap is "significant" when it exceeds the noise floor by this
#: factor; only a significant gap is attributed to an effect.
GAP_OVER_NOISE = 1.5
#: An explanation must leave at most this many noise floors of gap, or halve it:
#: a candidate that trims a large gap a little is a partial fit, not the cause.
EXPLAINED_NOISE = 3.0
EXPLAINED_SHRINK = 0.5
#: Refit of the base parameters with a candidate: within this factor of the base fit.
BASE_REFIT_FACTOR = 1.25
BOOTSTRAP = 400


@dataclass(frozen=True)
class Param:
    """A named, bounded parameter (value within lo..hi, unit for reports)."""

    name: str
    value: float
    lo: float
    hi: float
    unit: str = ""

    def __post_init__(self) -> None:
        if not (self.lo <= self.value <= self.hi) or not self.lo < self.hi:
            raise ValueError(f"parameter {self.name}: value {self.value} outside "
                             f"{self.lo}..{self.hi} (or empty range)")


@dataclass
class GapRun:
    """One recording: uniform samples at ``rate_hz``; ``inputs`` and measured
    ``outputs`` by name (numpy arrays of one length); ``signals``: extra
    measured channels signatures may use (e.g. a rotor angle); ``setpoint``:
    labels for reports."""

    name: str
    rate_hz: float
    inputs: dict[str, np.ndarray]
    outputs: dict[str, np.ndarray]
    signals: dict[str, np.ndarray] = field(default_factory=dict)
    setpoint: dict[str, float] = field(default_factory=dict)
    noise: dict[str, float] = field(default_factory=dict)   # declared white noise sd per output

    @property
    def n(self) -> int:
        return len(next(iter(self.outputs.values())))


class GapModel(Protocol):
    name: str
    outputs: Sequence[str]

    def params(self) -> list[Param]: ...

    def simulate(self, values: dict[str, float], run: GapRun) -> dict[str, np.ndarray]: ...


class Effect(Protocol):
    name: str
    description: str

    def params(self) -> list[Param]: ...

    def extend(self, model: GapModel) -> GapModel: ...


class SimulationRefused(RuntimeError):
    """A model's simulate() could not run these values (fit treats it as a bad fit)."""


# ---- fitting ----------------------------------------------------------------------------


@dataclass
class Fit:
    """A model fitted to training runs."""

    model_name: str
    params: list[Param]
    values: dict[str, float]
    cost: float              # 0.5 sum of squared normalised residuals
    n_obs: int
    bic: float
    success: bool


def _scales(runs: Sequence[GapRun], outputs: Sequence[str]) -> dict[str, float]:
    """Per-output scale: the measured standard deviation over all runs."""
    out = {}
    for o in outputs:
        v = np.concatenate([r.outputs[o] for r in runs])
        s = float(np.nanstd(v))
        out[o] = s if s > 0 else 1.0
    return out


def compared_outputs(model: GapModel
                     ) -> Callable[[dict[str, float], GapRun], dict[str, np.ndarray]]:
    """What fits minimise and held-out runs are scored on: the model's
    ``predict`` (e.g. restarted from measured states, multiple shooting) when it
    has one, else its free run ``simulate``."""
    return getattr(model, "predict", model.simulate)


def residuals(model: GapModel, values: dict[str, float], runs: Sequence[GapRun],
              scales: dict[str, float]) -> np.ndarray:
    out = []
    sim_of = compared_outputs(model)
    for r in runs:
        sim = sim_of(values, r)
        for o in model.outputs:
            d = (r.outputs[o] - sim[o]) / scales[o]
            out.append(d[np.isfinite(d)])
    return np.concatenate(out)


def fit(model: GapModel, runs: Sequence[GapRun], *, fixed: dict[str, float] | None = None,
        bounds: dict[str, tuple[float, float]] | None = None, max_nfev: int = 60) -> Fit:
    """Least squares of the model's free parameters (those not in ``fixed``),
    each scaled to its bounds (``bounds`` narrows them), trust region."""
    fixed = fixed or {}
    ps = model.params()
    free = [p for p in ps if p.name not in fixed]
    lo = np.array([(bounds or {}).get(p.name, (p.lo, p.hi))[0] for p in free])
    hi = np.array([(bounds or {}).get(p.name, (p.lo, p.hi))[1] for p in free])
    x0 = np.clip(np.array([p.value for p in free]), lo, hi)
    scales = _scales(runs, model.outputs)
    span = np.where(hi > lo, hi - lo, 1.0)

    def values_of(z: np.ndarray) -> dict[str, float]:
        v = {p.name: p.value for p in ps}
        v.update(fixed)
        v.update({p.name: float(lo_i + zi * s) for p, zi, lo_i, s in zip(free, z, lo, span)})
        return v

    n_res = len(residuals(model, values_of((x0 - lo) / span), runs, scales))

    def fun(z: np.ndarray) -> np.ndarray:
        try:
            r = residuals(model, values_of(z), runs, scales)
        except SimulationRefused:
            return np.full(n_res, 1e3)
        return r if len(r) == n_res else np.resize(r, n_res)

    if free:
        # a start on a bound (an effect's "absent" value) stalls the trust region:
        # start just inside
        z0 = np.clip((x0 - lo) / span, 0.02, 0.98)
        # ftol: a candidate's worth is judged on held-out runs to a few per cent,
        # so the training optimum is needed to 1e-5 of its cost, not to 1e-8
        res = optimize.least_squares(fun, z0, bounds=(0.0, 1.0), method="trf",
                                     diff_step=1e-3, x_scale=1.0, ftol=1e-5, xtol=1e-6,
                                     max_nfev=max_nfev * len(free))
        z, cost, ok = res.x, float(res.cost), bool(res.success)
    else:
        z, ok = np.zeros(0), True
        cost = 0.5 * float(np.sum(fun(z) ** 2))
    vals = values_of(z)
    n = n_res
    k = len(free)
    bic = n * math.log(max(2.0 * cost / n, 1e-300)) + k * math.log(n)
    return Fit(model.name, ps, vals, cost, n, bic, ok)


# ---- scoring ----------------------------------------------------------------------------


@dataclass
class Score:
    """Held-out residuals of a fit: per run and output, the normalised RMS
    residual RMS(r) / std(measured) (1 - fit index / 100)."""

    per_run: dict[str, dict[str, float]]
    energy: dict[str, dict[str, float]]     # sum r^2 and sum (y - mean)^2 per run/output

    def outputs(self) -> list[str]:
        return sorted({k.split("|")[0] for k in next(iter(self.energy.values()))})

    def output_gap(self, output: str, runs: Sequence[str] | None = None) -> float:
        """sqrt(sum r^2 / sum (y - mean)^2) of one output over ``runs``."""
        names = list(self.per_run) if runs is None else list(runs)
        num = sum(self.energy[r][f"{output}|res"] for r in names)
        den = sum(self.energy[r][f"{output}|var"] for r in names)
        return math.sqrt(num / den) if den > 0 else 0.0

    def gap(self, runs: Sequence[str] | None = None) -> float:
        """Mean over outputs of output_gap over ``runs``."""
        return float(np.mean([self.output_gap(o, runs) for o in self.outputs()]))


def score(model: GapModel, values: dict[str, float], runs: Sequence[GapRun]) -> Score:
    per, en = {}, {}
    sim_of = compared_outputs(model)
    for r in runs:
        sim = sim_of(values, r)
        per[r.name], en[r.name] = {}, {}
        for o in model.outputs:
            y, e = r.outputs[o], r.outputs[o] - sim[o]
            ok = np.isfinite(e) & np.isfinite(y)
            res2 = float(np.sum(e[ok] ** 2))
            var = float(np.sum((y[ok] - y[ok].mean()) ** 2))
            per[r.name][o] = math.sqrt(res2 / var) if var > 0 else 0.0
            en[r.name][f"{o}|res"], en[r.name][f"{o}|var"] = res2, var
    return Score(per, en)


def noise_floor(runs: Sequence[GapRun], outputs: Sequence[str]) -> float:
    """The gap a perfect model would leave: each output's measurement noise
    over its spread; the noise as the run declares it (``GapRun.noise``, e.g.
    from the sensor's resolution), else estimated from successive differences
    (robustly; this underestimates noise that is smoothed over samples)."""
    g = []
    for o in outputs:
        num = den = 0.0
        for r in runs:
            y = r.outputs[o][np.isfinite(r.outputs[o])]
            if len(y) < 4:
                continue
            if o in r.noise:
                sd = r.noise[o]
            else:
                d = np.diff(y)
                sd = 1.4826 * float(np.median(np.abs(d - np.median(d)))) / math.sqrt(2.0)
            num += sd * sd * len(y)
            den += float(np.sum((y - y.mean()) ** 2))
        g.append(math.sqrt(num / den) if den > 0 else 0.0)
    return float(np.mean(g))


# ---- candidates -------------------------------------------------------------------------


@dataclass
class CandidateResult:
    name: str
    description: str
    fit: Fit
    effect_values: dict[str, float]
    gap_train: float
    gap_holdout: float
    shrink: float                  # 1 - gap_holdout / base gap_holdout
    shrink_ci: tuple[float, float]
    delta_bic: float               # against the base, on the training runs
    p_best: float = 0.0            # bootstrap share of replicates where it is the best
    evidence: dict[str, Any] = field(default_factory=dict)

    @property
    def significant(self) -> bool:
        return (self.shrink >= MIN_SHRINK and self.shrink_ci[0] >= MIN_SHRINK_LOW
                and self.delta_bic < -10.0)


@dataclass
class Diagnosis:
    verdict: str                   # "explained", "no significant gap", "unexplained"
    explanation: list[str]         # names of the effect(s) that explain it (may be a pair)
    base: Fit
    base_gap_train: float
    base_gap_holdout: float
    noise_floor: float
    candidates: list[CandidateResult]   # ranked, best first
    pairs: list[CandidateResult]
    train: list[str]
    holdout: list[str]
    base_score: Score
    best_score: Score | None
    messages: list[str] = field(default_factory=list)

    def ranking(self) -> list[dict[str, Any]]:
        return [{"effect": c.name, "shrink": c.shrink, "shrink_ci": list(c.shrink_ci),
                 "gap_holdout": c.gap_holdout, "delta_bic": c.delta_bic, "p_best": c.p_best,
                 "significant": c.significant, "values": c.effect_values,
                 "evidence": c.evidence} for c in self.candidates + self.pairs]

    def summary(self) -> str:
        if self.verdict == "explained":
            c = next(x for x in self.candidates + self.pairs
                     if x.name == " + ".join(self.explanation))
            return (f"explained by {c.name}: held-out gap {self.base_gap_holdout:.3f} -> "
                    f"{c.gap_holdout:.3f} (shrink {100 * c.shrink:.0f} %, 95 % CI "
                    f"{100 * c.shrink_ci[0]:.0f}..{100 * c.shrink_ci[1]:.0f} %)")
        if self.verdict == "no significant gap":
            return (f"no significant gap: held-out gap {self.base_gap_holdout:.3f} against a "
                    f"noise floor of {self.noise_floor:.3f} (within {GAP_OVER_NOISE} floors)")
        return (f"unexplained gap: held-out gap {self.base_gap_holdout:.3f} (noise floor "
                f"{self.noise_floor:.3f}); no candidate shrinks it by {100 * MIN_SHRINK:.0f} %")


def split(runs: Sequence[GapRun], every: int = 3) -> tuple[list[GapRun], list[GapRun]]:
    """Default split policy: every ``every``-th run (from the second) held out,
    at least one each side."""
    if len(runs) < 2:
        raise ValueError("at least two runs are needed (one to fit, one to check)")
    hold = [r for i, r in enumerate(runs) if i % every == 1]
    train = [r for i, r in enumerate(runs) if i % every != 1]
    return train, hold


def _bootstrap(base: Score, cands: list[Score], names: list[str], rng: np.random.Generator,
               n: int = BOOTSTRAP) -> tuple[np.ndarray, np.ndarray]:
    """Shrink of each candidate over bootstrap replicates of the held-out runs:
    (replicates x candidates) shrinks and the share of replicates each is best."""
    out = np.zeros((n, len(cands)))
    for b in range(n):
        pick = list(rng.choice(names, size=len(names), replace=True))
        g0 = base.gap(pick)
        out[b] = [1.0 - c.gap(pick) / g0 if g0 > 0 else 0.0 for c in cands]
    best = np.bincount(np.argmax(out, axis=1), minlength=len(cands)) / n if cands else out[0]
    return out, best


def output_shrinks(before: Score, after: Score, seed: int = 0, n: int = BOOTSTRAP
                   ) -> dict[str, dict[str, Any]]:
    """Per output over the held-out runs: the gap before and after and the
    shrink, with a 95 % bootstrap interval over the runs (as _bootstrap)."""
    rng = np.random.default_rng(seed)
    names = list(before.per_run)
    picks = [list(rng.choice(names, size=len(names), replace=True)) for _ in range(n)]
    out = {}
    for o in before.outputs():
        g0, g1 = before.output_gap(o), after.output_gap(o)
        reps = [1.0 - after.output_gap(o, p) / b if (b := before.output_gap(o, p)) > 0 else 0.0
                for p in picks]
        out[o] = {"before": g0, "after": g1, "shrink": 1.0 - g1 / g0 if g0 > 0 else 0.0,
                  "shrink_ci": (float(np.percentile(reps, 2.5)),
                                float(np.percentile(reps, 97.5)))}
    return out


def _with_effect(effect: Effect, base: GapModel, base_fit: Fit, train: Sequence[GapRun],
                 holdout: Sequence[GapRun], base_score: Score) -> tuple[CandidateResult, Score]:
    ext = effect.extend(base)
    eff_names = [p.name for p in effect.params()]
    bounds = {}
    for p in base.params():
        v = base_fit.values[p.name]
        lo, hi = (v / BASE_REFIT_FACTOR, v * BASE_REFIT_FACTOR) if v > 0 else (p.lo, p.hi)
        bounds[p.name] = (max(p.lo, lo), min(p.hi, hi))
    f = fit(ext, train, bounds=bounds)
    sc = score(ext, f.values, holdout)
    tr = score(ext, f.values, train)
    g0 = base_score.gap()
    gh = sc.gap()
    res = CandidateResult(effect.name, getattr(effect, "description", effect.name), f,
                          {n: f.values[n] for n in eff_names}, tr.gap(), gh,
                          1.0 - gh / g0 if g0 > 0 else 0.0, (0.0, 0.0), f.bic - base_fit.bic)
    return res, sc


_WORKER: tuple[Any, ...] = ()


def _worker_init(*ctx: Any) -> None:
    """A candidate-fitting process: keeps the base fit and the runs it is sent once."""
    global _WORKER
    _WORKER = ctx


def _worker_fit(effect: Effect) -> tuple[CandidateResult, Score]:
    return _with_effect(effect, *_WORKER)


def _fit_effects(effects: list[Effect], ctx: tuple[Any, ...], jobs: int | None,
                 progress: Callable[[str], None] | None) -> list[tuple[CandidateResult, Score]]:
    """Each effect fitted and scored (``_with_effect`` with ``ctx``), on ``jobs``
    processes (default: all cores), in the order given."""
    jobs = min(jobs or os.cpu_count() or 1, len(effects))
    if jobs <= 1:
        out = []
        for eff in effects:
            if progress:
                progress(eff.name)
            out.append(_with_effect(eff, *ctx))
        return out
    # the runs go to each worker once (initializer), each task is one effect
    with cf.ProcessPoolExecutor(jobs, initializer=_worker_init, initargs=ctx) as ex:
        futs = [ex.submit(_worker_fit, eff) for eff in effects]
        out = []
        for eff, fut in zip(effects, futs):
            out.append(fut.result())
            if progress:
                progress(eff.name)
        return out


def diagnose(base: GapModel, runs: Sequence[GapRun], candidates: Sequence[Effect], *,
             holdout: Sequence[str] | None = None, try_pairs: bool = True, seed: int = 0,
             jobs: int | None = None,
             signatures: Callable[[str, GapRun, dict[str, np.ndarray]], dict[str, Any]]
             | None = None, progress: Callable[[str], None] | None = None) -> Diagnosis:
    """Run the whole diagnosis (see the module docstring). ``jobs``: processes
    fitting candidates (default: all cores; 1 inside another pool)."""
    if holdout is None:
        train, hold = split(runs)
    else:
        hold = [r for r in runs if r.name in set(holdout)]
        train = [r for r in runs if r.name not in set(holdout)]
        if not hold or not train:
            raise ValueError(f"holdout {list(holdout)}: needs at least one run each side")
    rng = np.random.default_rng(seed)
    if progress:
        progress("base")
    base_fit = fit(base, train)
    base_score = score(base, base_fit.values, hold)
    g_base = base_score.gap()
    floor = noise_floor(hold, base.outputs)
    ctx = (base, base_fit, train, hold, base_score)
    fitted = _fit_effects(list(candidates), ctx, jobs, progress)
    results = [r for r, _ in fitted]
    scores = [sc for _, sc in fitted]
    names = [r.name for r in hold]
    reps, best = _bootstrap(base_score, scores, names, rng)
    for i, r in enumerate(results):
        r.shrink_ci = (float(np.percentile(reps[:, i], 2.5)), float(np.percentile(reps[:, i], 97.5)))
        r.p_best = float(best[i])
    order = sorted(range(len(results)), key=lambda i: -results[i].shrink)
    results = [results[i] for i in order]
    scores = [scores[i] for i in order]
    if signatures is not None:
        base_res = {r.name: {o: r.outputs[o] - v
                             for o, v in compared_outputs(base)(base_fit.values, r).items()}
                    for r in hold}
        for c in results[:3]:
            c.evidence = {r.name: signatures(c.name, r, base_res[r.name]) for r in hold}
    pairs: list[CandidateResult] = []
    pscores: list[Score] = []
    sig = [c for c in results if c.significant]
    msgs = []
    if len(hold) < 2:
        msgs.append(f"one held-out run ({names[0]}): the bootstrap over held-out runs has "
                    "nothing to resample, so each interval is a point; hold out more runs")
    if try_pairs and len(sig) >= 2 and sig[0].gap_holdout > GAP_OVER_NOISE * floor:
        by = {c.name: e for c, e in zip(results, [candidates[i] for i in order])}
        top = sig[:3]
        combos: list[Effect] = [_Pair(by[top[a].name], by[top[b].name])
                                for a in range(len(top)) for b in range(a + 1, len(top))]
        pfit = _fit_effects(combos, ctx, jobs, progress)
        pairs = [r for r, _ in pfit]
        pscores = [sc for _, sc in pfit]
        if pairs:
            reps2, _ = _bootstrap(base_score, pscores, names, rng)
            for i, r in enumerate(pairs):
                r.shrink_ci = (float(np.percentile(reps2[:, i], 2.5)),
                               float(np.percentile(reps2[:, i], 97.5)))
            msgs.append(f"pairs tried: {', '.join(p.name for p in pairs)}")
    best_single = sig[0] if sig else None
    best_pair = max((p for p in pairs if p.significant), key=lambda p: p.shrink, default=None)
    chosen = best_single
    if best_pair is not None and best_single is not None and \
            best_pair.shrink > best_single.shrink + MIN_SHRINK:
        chosen = best_pair
    if chosen is not None and g_base <= GAP_OVER_NOISE * floor:
        # a model within the noise is adequate: a candidate that trims noise-sized
        # residuals is not named as its cause (nor is any effect that mimics it)
        msgs.append(f"within the noise: {chosen.name} would trim the held-out gap by "
                    f"{100 * chosen.shrink:.0f} %, but the base's gap {g_base:.3f} is within "
                    f"{GAP_OVER_NOISE} noise floors ({floor:.3f})")
        chosen = None
    if chosen is not None and chosen.gap_holdout > max(EXPLAINED_NOISE * floor,
                                                       (1 - EXPLAINED_SHRINK) * g_base):
        msgs.append(f"partly explained by {chosen.name} (shrink {100 * chosen.shrink:.0f} %), "
                    f"but it leaves a held-out gap of {chosen.gap_holdout:.3f} against a noise "
                    f"floor of {floor:.3f}")
        chosen = None
    if chosen is not None:
        verdict, expl = "explained", chosen.name.split(" + ")
        best_score = next(sc for c, sc in zip(results + pairs, scores + pscores)
                          if c is chosen)
    else:
        verdict = "no significant gap" if g_base <= GAP_OVER_NOISE * floor else "unexplained"
        expl, best_score = [], None
    return Diagnosis(verdict, expl, base_fit, score(base, base_fit.values, train).gap(), g_base,
                     floor, results, pairs, [r.name for r in train], names, base_score,
                     best_score, msgs)


@dataclass
class _Pair:
    """Two candidates at once (their parameters side by side)."""

    a: Any
    b: Any

    @property
    def name(self) -> str:
        return f"{self.a.name} + {self.b.name}"

    @property
    def description(self) -> str:
        return f"{self.a.description}; {self.b.description}"

    def params(self) -> list[Param]:
        return self.a.params() + self.b.params()

    def extend(self, model: GapModel) -> GapModel:
        return self.b.extend(self.a.extend(model))


__all__ = ["CandidateResult", "Diagnosis", "Effect", "Fit", "GapModel", "GapRun", "Param",
           "Score", "SimulationRefused", "diagnose", "fit", "compared_outputs", "noise_floor",
           "output_shrinks", "residuals", "score", "split"]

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
training runs and calibrates the noise floor by simulation (a parametric
bootstrap: the fitted base's own recordings of the held-out runs, measured and
scored as they were; the model's optional ``synthesize(values, run, rng)`` is
its sensor model). Then, in this order, a verdict (:data:`VERDICTS`):

* *misaligned*: shifting the measurements a few samples against the inputs
  removes most of the gap (:func:`alignment`), or as much as the best effect
  would; nothing is attributed.
* *model inadequate*: the base breaks its own physical order, or predicts an
  output no better than its mean, or needs a parameter on its bound, and no
  candidate cures that; or a re-fit of parameters the base holds fixed (a
  ``refit_only`` candidate) does as well as the best effect.
* *no significant gap*: every output's held-out gap is within its floor.
* *explained* / *partly explained*: the best significant candidate (or pair)
  removes a share of the gap above the floor (all of what is above it, or at
  least EXPLAINED_SHARE: explained; less: partly, with what is left);
  significant: a share of at least MIN_SHARE, its bootstrap interval over
  held-out runs above MIN_SHARE_LOW, favoured by BIC on the training runs, and
  no output made worse.
* *unexplained*: none is significant.

Each candidate is fitted with its own parameters and a bounded re-fit of the
base's (:func:`refit_bounds`, so a flexible term cannot swallow the physics),
a family's forms each alone (``Effect.forms``, the family named with the one
of lowest training BIC);
the best single one is tried in a pair with each of the next two when it
leaves a gap above the floor (forward selection: the second fitted on what the
first, as fitted, leaves).
"""

from __future__ import annotations

import concurrent.futures as cf
import dataclasses
import functools
import math
import os
from dataclasses import dataclass, field
from typing import Any, Callable, Protocol, Sequence, TypeVar

import numpy as np
from scipy import optimize

#: A candidate counts when it removes at least this share of the base's gap
#: above the floor, the bootstrap's lower bound at least MIN_SHARE_LOW.
MIN_SHARE = 0.20
MIN_SHARE_LOW = 0.05
#: "explained": nothing left above the floor, or at least this share removed;
#: below it, "partly explained".
EXPLAINED_SHARE = 0.70
#: A pair is named instead of its best single when it removes this much more.
PAIR_GAIN = 0.10
#: A runner-up within this share of the chosen is reported as nearly as good.
TIE_MARGIN = 0.05
#: Refit of the base parameters with a candidate: within this factor of the base
#: fit (zero values: within this share of the parameter's range).
BASE_REFIT_FACTOR = 1.25
BASE_REFIT_SPAN = 0.25
BOOTSTRAP = 400
#: The base is inadequate on an output whose held-out gap is at least this (the
#: output's mean predicts as well), or with a fitted parameter within this share
#: of its range from a bound.
INADEQUATE_GAP = 1.0
ON_BOUND = 1e-3
#: ... and a candidate cures a base no better than the mean only when every
#: output's gap with it is below this.
CURED_GAP = 0.5
#: A base parameter is unidentified when a step of UNIDENT_STEP of its range
#: changes the training cost by less than UNIDENT_COST (relative).
UNIDENT_STEP = 0.05
UNIDENT_COST = 1e-4
#: Measurement shifts tried (samples each way), and the share of the gap above
#: the floor a shift must remove to call the runs misaligned.
ALIGN_RANGE = 3
ALIGN_SHARE = 0.7
#: Replicates of the simulated noise floor; a gap is within the floor up to its
#: mean plus FLOOR_Z spreads, and at least FLOOR_MARGIN (relative) over its mean.
FLOOR_REPLICATES = 20
FLOOR_Z = 3.0
FLOOR_MARGIN = 0.10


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
    labels for reports. ``previous``: the run recorded just before it on the
    same rig, ``rest_s`` after that one ended (:func:`in_sequence`), so that
    a model's slow states (a pad's or a winding's temperature, wear) may
    carry over; None: the run starts afresh."""

    name: str
    rate_hz: float
    inputs: dict[str, np.ndarray]
    outputs: dict[str, np.ndarray]
    signals: dict[str, np.ndarray] = field(default_factory=dict)
    setpoint: dict[str, float] = field(default_factory=dict)
    noise: dict[str, float] = field(default_factory=dict)   # declared white noise sd per output
    previous: "GapRun | None" = field(default=None, repr=False, compare=False)
    rest_s: float = 0.0

    @property
    def n(self) -> int:
        return len(next(iter(self.outputs.values())))


def in_sequence(runs: Sequence[GapRun], rest_s: float) -> list[GapRun]:
    """The runs as recorded one after the other on one rig, in the order
    given, ``rest_s`` seconds apart (each run's ``previous`` the one before)."""
    if not (math.isfinite(rest_s) and 0.0 <= rest_s <= 1e6):
        raise ValueError(f"rest between runs = {rest_s!r} s: allowed 0..1e6 s")
    out: list[GapRun] = []
    for r in runs:
        out.append(dataclasses.replace(r, previous=out[-1] if out else None,
                                       rest_s=float(rest_s) if out else 0.0))
    return out


class GapModel(Protocol):
    """A model the diagnosis can fit. Optional, where a model has them:
    ``predict(values, run)`` (the outputs fits minimise and runs are scored on,
    e.g. restarted from measured states: stickslip.gap_shooting),
    ``synthesize(values, run, rng)`` (a recording it would make: the noise
    floor), ``violations(values)`` (physical order broken: model inadequate),
    ``artefacts(run)`` (sensor artefacts: masked from the fit, reported),
    ``regime_signal`` (the measured output that defines stick and slip in the
    report; None: none)."""

    name: str
    outputs: Sequence[str]

    def params(self) -> list[Param]: ...

    def simulate(self, values: dict[str, float], run: GapRun) -> dict[str, np.ndarray]: ...


class Effect(Protocol):
    """A candidate. Optional: ``forms``, the family's physical forms (Effects
    of their own, each with a ``form`` name): each is fitted alone and the
    family stands for the one the training runs favour (BIC), so that forms
    are not summed into one over-flexible formula. ``requires``: parameter
    name -> the smallest magnitude at which the effect is what it is named (a
    free play of 0 is no free play, whatever its hub fits): a fit short of it
    on every one is never named. ``starts``: further points (parameter name
    -> value) the fit starts from besides the parameters' own values, the
    lowest training cost kept (a slow state's fit has a basin for each sign
    of its drift, and the cost at the start does not tell which)."""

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
    """The normalised residuals (measured - compared output) / scale of every
    run and output, the samples missing on either side (NaN) left out."""
    r, ok = _residual_vector(model, values, runs, scales)
    return r[ok]


def _residual_vector(model: GapModel, values: dict[str, float], runs: Sequence[GapRun],
                     scales: dict[str, float]) -> tuple[np.ndarray, np.ndarray]:
    """The residuals of every sample of every run and output, in one array
    (a fit evaluates this hundreds of times), a missing one as 0; and where
    they are not missing."""
    sim_of = compared_outputs(model)
    out = np.empty(sum(r.n for r in runs) * len(model.outputs))
    i = 0
    for r in runs:
        sim = sim_of(values, r)
        for o in model.outputs:
            seg = out[i:i + r.n]
            np.subtract(r.outputs[o], sim[o], out=seg)
            np.divide(seg, scales[o], out=seg)
            i += r.n
    ok = np.isfinite(out)
    out[~ok] = 0.0
    return out, ok


def fit(model: GapModel, runs: Sequence[GapRun], *, fixed: dict[str, float] | None = None,
        bounds: dict[str, tuple[float, float]] | None = None,
        start: dict[str, float] | None = None, max_nfev: int = 60) -> Fit:
    """Least squares of the model's free parameters (those not in ``fixed``),
    each scaled to its bounds (``bounds`` narrows them), trust region, from
    ``start`` where given (else each parameter's value)."""
    fixed = fixed or {}
    start = start or {}
    ps = model.params()
    free = [p for p in ps if p.name not in fixed]
    lo = np.array([(bounds or {}).get(p.name, (p.lo, p.hi))[0] for p in free])
    hi = np.array([(bounds or {}).get(p.name, (p.lo, p.hi))[1] for p in free])
    x0 = np.clip(np.array([start.get(p.name, p.value) for p in free]), lo, hi)
    scales = _scales(runs, model.outputs)
    span = np.where(hi > lo, hi - lo, 1.0)

    def values_of(z: np.ndarray) -> dict[str, float]:
        v = {p.name: p.value for p in ps}
        v.update(fixed)
        v.update({p.name: float(lo_i + zi * s) for p, zi, lo_i, s in zip(free, z, lo, span)})
        return v

    # a sample missing at the start (NaN: a speed window's edge, a masked
    # artefact) counts 0 in every evaluation: the residual keeps its length
    _, ok0 = _residual_vector(model, values_of((x0 - lo) / span), runs, scales)
    n_res = int(np.count_nonzero(ok0))

    def fun(z: np.ndarray) -> np.ndarray:
        try:
            r, _ = _residual_vector(model, values_of(z), runs, scales)
        except SimulationRefused:
            return np.where(ok0, 1e3, 0.0)
        r[~ok0] = 0.0
        return r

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
            sd = _noise_sd(r, o)
            num += sd * sd * len(y)
            den += float(np.sum((y - y.mean()) ** 2))
        g.append(math.sqrt(num / den) if den > 0 else 0.0)
    return float(np.mean(g))


@dataclass
class Floor:
    """The held-out gap a perfect model would leave, per output and over all
    (the mean of the outputs' gaps, as Score.gap), for any subset of the
    held-out runs. ``method`` "simulated": a parametric bootstrap (the fitted
    model's own recordings of the held-out runs' inputs, measured as they
    were, scored as they were; ``res`` and ``var`` are the replicates' residual
    and spread energies, replicate x run x output); "declared": the declared
    sensor noise alone (one replicate, no spread)."""

    outputs: list[str]
    runs: list[str]
    res: np.ndarray
    var: np.ndarray
    method: str

    def gaps(self, output: str | None = None, runs: Sequence[str] | None = None) -> np.ndarray:
        """The replicates' gaps of ``output`` (None: the mean over outputs)."""
        w = np.zeros(len(self.runs))
        for r in (self.runs if runs is None else runs):
            w[self.runs.index(r)] += 1.0
        num = np.einsum("bro,r->bo", self.res, w)       # replicate x output
        den = np.einsum("bro,r->bo", self.var, w)
        g = np.sqrt(np.divide(num, den, out=np.zeros_like(num), where=den > 0))
        return g.mean(axis=1) if output is None else g[:, self.outputs.index(output)]

    def mean(self, output: str | None = None, runs: Sequence[str] | None = None) -> float:
        return float(np.mean(self.gaps(output, runs)))

    def sd(self, output: str | None = None) -> float:
        g = self.gaps(output)
        return float(np.std(g, ddof=1)) if len(g) > 1 else 0.0

    def limit(self, output: str | None = None) -> float:
        """The largest gap still within the floor: its mean plus FLOOR_Z
        spreads, and at least FLOOR_MARGIN over its mean (a fitted model is
        never exactly its rig)."""
        m = self.mean(output)
        return max(m + FLOOR_Z * self.sd(output), (1.0 + FLOOR_MARGIN) * m)

    def excess(self, sc: "Score", runs: Sequence[str] | None = None) -> float:
        """The gap in ``sc`` above the floor's mean, per output (an output
        below its floor adds nothing), averaged over the outputs."""
        return float(np.mean([max(0.0, sc.output_gap(o, runs) - self.mean(o, runs))
                              for o in self.outputs]))

    def worse(self, before: "Score", after: "Score") -> list[str]:
        """The outputs ``after`` makes worse than ``before``: up by more than
        FLOOR_Z of the floor's spread, and above the floor's limit."""
        return [o for o in self.outputs
                if after.output_gap(o) - before.output_gap(o) > FLOOR_Z * self.sd(o)
                and after.output_gap(o) > self.limit(o)]

    def above(self, sc: "Score") -> list[str]:
        """The outputs whose gap in ``sc`` is beyond the floor's limit."""
        return [o for o in self.outputs if sc.output_gap(o) > self.limit(o)]

    def describe(self, output: str | None = None) -> str:
        return f"{self.mean(output):.3f} +- {self.sd(output):.3f}"


def calibrated_floor(model: GapModel, values: dict[str, float], runs: Sequence[GapRun],
                     seed: int = 0, n: int | None = None) -> Floor:
    """The noise floor by simulation (parametric bootstrap): ``n`` replicates
    of recordings of ``runs`` (same names) that the fitted model itself would
    make, each scored as the runs themselves (restarts included), so that
    every error the measurement puts into the comparison counts, not only the
    declared sensor noise. The recordings: the model's own
    ``synthesize(values, run, rng)`` (its sensor model); for a model without
    one and without ``predict``, its free run plus each output's white noise
    (declared in the run, else estimated as :func:`noise_floor` does). A model
    with a ``predict`` but no ``synthesize`` (its restarts read measured
    signals this cannot make) gets the declared floor (one replicate)."""
    outs, names = list(model.outputs), [r.name for r in runs]
    synth = getattr(model, "synthesize", None)
    if synth is None and hasattr(model, "predict"):
        res = np.zeros((1, len(runs), len(outs)))
        var = np.ones_like(res)
        for j, r in enumerate(runs):
            for i, o in enumerate(outs):
                res[0, j, i] = noise_floor([r], [o]) ** 2
        return Floor(outs, names, res, var, "declared")
    if synth is None:
        synth = _white_noise_recording(model)
    rng = np.random.default_rng(seed)
    reps = n or FLOOR_REPLICATES
    res = np.zeros((reps, len(runs), len(outs)))
    var = np.zeros_like(res)
    for b in range(reps):
        syn = [dataclasses.replace(synth(values, r, rng), name=r.name) for r in runs]
        sc = score(model, values, syn)
        for j, r in enumerate(names):
            for i, o in enumerate(outs):
                res[b, j, i] = sc.energy[r][f"{o}|res"]
                var[b, j, i] = sc.energy[r][f"{o}|var"]
    return Floor(outs, names, res, var, "simulated")


def _white_noise_recording(model: GapModel
                           ) -> Callable[[dict[str, float], GapRun, np.random.Generator], GapRun]:
    """A synthesize() for a model without one: its free run plus white noise."""
    def synth(values: dict[str, float], run: GapRun, rng: np.random.Generator) -> GapRun:
        sim = model.simulate(values, run)
        outs = {o: sim[o] + _noise_sd(run, o) * rng.standard_normal(len(sim[o]))
                for o in model.outputs}
        return dataclasses.replace(run, outputs=outs)
    return synth


def _noise_sd(run: GapRun, output: str) -> float:
    """The output's declared white-noise sd, else estimated from successive
    differences (robustly)."""
    if output in run.noise:
        return float(run.noise[output])
    y = run.outputs[output][np.isfinite(run.outputs[output])]
    if len(y) < 4:
        return 0.0
    d = np.diff(y)
    return 1.4826 * float(np.median(np.abs(d - np.median(d)))) / math.sqrt(2.0)


# ---- timing -----------------------------------------------------------------------------


def shifted(run: GapRun, samples: int) -> GapRun:
    """``run`` with its measurements (outputs and signals) moved ``samples``
    later against its inputs (negative: earlier); both ends trimmed to the
    samples that remain paired. ``shifted(r, s)`` undoes a log whose
    measurements came ``s`` samples early."""
    s = int(samples)
    if s == 0:
        return run
    n = run.n - abs(s)
    if n < 4:
        raise ValueError(f"shift of {s} samples: run {run.name} has only {run.n}")
    i0, m0 = (s, 0) if s > 0 else (0, -s)
    return dataclasses.replace(
        run, inputs={k: v[i0:i0 + n] for k, v in run.inputs.items()},
        outputs={k: v[m0:m0 + n] for k, v in run.outputs.items()},
        signals={k: v[m0:m0 + n] for k, v in run.signals.items()})


@dataclass
class Alignment:
    """The input/output alignment the base model finds: the measurement shift
    (samples, ALIGN_RANGE each way) that removes the largest share of the gap
    above the floor (``share``, Floor.excess), and per output the gap at each
    shift. ``shift`` is nonzero when that share is at least ALIGN_SHARE and no
    output gets worse by more than its floor's spread: a log shifted as a
    whole. (A delay of a few samples in one path looks the same: the speeds
    of a 10-sample encoder window hardly tell a sample's shift, the force
    steps do; such a delay is reported as a misalignment, never as an
    effect.)"""

    shift: int
    best: int
    share: float
    per_output: dict[str, dict[int, float]]
    worse: bool = False           # the best shift makes some output worse

    def describe(self) -> str:
        gaps = "; ".join(f"{o} {g[0]:.3f} -> {g[self.best]:.3f}"
                         for o, g in self.per_output.items())
        return (f"best shift {self.best:+d} samples removes {100 * self.share:.0f} % of the gap "
                f"above the floor ({gaps})")


def alignment(model: GapModel, values: dict[str, float], runs: Sequence[GapRun],
              floor: Floor) -> Alignment:
    """Score the base at ``values`` on ``runs`` with the measurements shifted
    by -ALIGN_RANGE..ALIGN_RANGE samples (the same samples compared at every
    shift), and decide as :class:`Alignment` says."""
    scores = {}
    for s in range(-ALIGN_RANGE, ALIGN_RANGE + 1):
        rs = [_trim(shifted(r, s), ALIGN_RANGE - max(s, 0), ALIGN_RANGE - max(-s, 0))
              for r in runs]
        scores[s] = score(model, values, rs)
    # Floor.excess of scores over other (trimmed) runs: the floor's mean over all its runs
    e0 = floor.excess(scores[0])
    share = {s: 1.0 - floor.excess(sc) / e0 if e0 > 0 else 0.0 for s, sc in scores.items()}
    best = max(share, key=lambda s: (share[s], -abs(s)))
    per = {o: {s: sc.output_gap(o) for s, sc in scores.items()} for o in model.outputs}
    worse = any(per[o][best] - per[o][0] > FLOOR_Z * floor.sd(o) for o in model.outputs)
    shift = best if best != 0 and share[best] >= ALIGN_SHARE and not worse else 0
    return Alignment(shift, best, share[best], per, worse)


def _trim(run: GapRun, head: int, tail: int) -> GapRun:
    end = run.n - tail
    return dataclasses.replace(
        run, inputs={k: v[head:end] for k, v in run.inputs.items()},
        outputs={k: v[head:end] for k, v in run.outputs.items()},
        signals={k: v[head:end] for k, v in run.signals.items()})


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
    share: float = 0.0             # of the base's gap above the floor, removed
    share_ci: tuple[float, float] = (0.0, 0.0)
    worse: list[str] = field(default_factory=list)   # outputs it makes worse (Floor)
    evidence: dict[str, Any] = field(default_factory=dict)
    form: str | None = None        # the family's form it stands for (Effect.forms); a
    #                                pair's: its parts' forms joined by " + " ("" for none)
    absent: list[str] = field(default_factory=list)  # fitted short of Effect.requires

    @property
    def label(self) -> str:
        return _label(self.name, self.form)

    @property
    def significant(self) -> bool:
        """It removes at least MIN_SHARE of the gap above the floor (the
        bootstrap's lower bound at least MIN_SHARE_LOW), the training runs
        favour it (dBIC < -10), and it makes no output worse: an effect that is
        there improves every output it acts on (an actuator's delay that
        fits a late force sensor spoils the speeds); and it is there (its fit
        meets the effect's ``requires``)."""
        return (self.share >= MIN_SHARE and self.share_ci[0] >= MIN_SHARE_LOW
                and self.delta_bic < -10.0 and not self.worse and not self.absent)


#: The verdicts, in the order they are decided.
VERDICTS = ("misaligned", "model inadequate", "no significant gap", "explained",
            "partly explained", "unexplained")


@dataclass
class Diagnosis:
    verdict: str                   # one of VERDICTS
    explanation: list[str]         # the effect(s) named (explained / partly explained)
    base: Fit
    base_gap_train: float
    base_gap_holdout: float
    floor: Floor
    candidates: list[CandidateResult]   # ranked, best first
    pairs: list[CandidateResult]
    train: list[str]
    holdout: list[str]
    base_score: Score
    best_score: Score | None
    messages: list[str] = field(default_factory=list)
    alignment: Alignment | None = None
    problems: list[str] = field(default_factory=list)    # why the base is inadequate
    above_floor: list[str] = field(default_factory=list)  # outputs the base leaves above it
    left_above: list[str] = field(default_factory=list)   # ... and the named effect(s) leave
    unidentified: list[str] = field(default_factory=list)  # base parameters the data cannot move
    artefacts: list[str] = field(default_factory=list)  # sensor artefacts masked from the fit

    @property
    def noise_floor(self) -> float:
        """The floor's mean gap (over the outputs, the held-out runs)."""
        return self.floor.mean()

    @property
    def chosen(self) -> CandidateResult | None:
        name = " + ".join(self.explanation)
        return next((c for c in self.candidates + self.pairs if c.name == name), None)

    def ranking(self) -> list[dict[str, Any]]:
        return [{"effect": c.name, "form": c.form, "shrink": c.shrink,
                 "shrink_ci": list(c.shrink_ci), "share": c.share, "share_ci": list(c.share_ci),
                 "gap_holdout": c.gap_holdout, "delta_bic": c.delta_bic, "p_best": c.p_best,
                 "significant": c.significant, "values": c.effect_values,
                 "evidence": c.evidence} for c in self.candidates + self.pairs]

    def floors(self) -> dict[str, dict[str, float]]:
        """Per output: the base's held-out gap and the floor's mean, spread, limit."""
        return {o: {"gap": self.base_score.output_gap(o), "floor": self.floor.mean(o),
                    "floor_sd": self.floor.sd(o), "limit": self.floor.limit(o)}
                for o in self.floor.outputs}

    def _gap_line(self) -> str:
        return (f"held-out gap {self.base_gap_holdout:.3f}, a perfect model would leave "
                f"{self.floor.describe()}")

    def summary(self) -> str:
        c = self.chosen
        if self.verdict == "misaligned":
            a = self.alignment
            return (f"misaligned: the measurements fit best moved {abs(a.shift)} "
                    f"sample{'s' if abs(a.shift) > 1 else ''} "
                    f"{'later' if a.shift > 0 else 'earlier'} against the inputs "
                    f"({a.describe()}); no effect is attributed (shift {a.shift:+d} corrects "
                    f"it; a delay of as many samples in one path would look the same)")
        if self.verdict == "model inadequate":
            return f"model inadequate, no attribution: {'; '.join(self.problems)}"
        if self.verdict == "no significant gap":
            return f"no significant gap: {self._gap_line()}"
        if c is not None and self.verdict in ("explained", "partly explained"):
            head = ("explained by" if self.verdict == "explained" else "partly explained by")
            left = (f"; left above the floor: {', '.join(self.left_above)}"
                    if self.left_above else "; nothing left above the floor")
            return (f"{head} {c.label}: {self._gap_line()}; with it {c.gap_holdout:.3f} "
                    f"(removes {100 * c.share:.0f} % of the gap above the floor, 95 % CI "
                    f"{100 * c.share_ci[0]:.0f}..{100 * c.share_ci[1]:.0f} %; shrink "
                    f"{100 * c.shrink:.0f} %){left}")
        best = self.candidates[0] if self.candidates else None
        tail = (f"; the best candidate, {best.name}, removes {100 * best.share:.0f} % of it "
                f"(not significant)" if best is not None else "")
        return (f"unexplained gap: {self._gap_line()}; above the floor in "
                f"{', '.join(self.above_floor)}{tail}")


def split(runs: Sequence[GapRun], every: int = 3) -> tuple[list[GapRun], list[GapRun]]:
    """Default split policy: every ``every``-th run (from the second) held out,
    at least one each side."""
    if len(runs) < 2:
        raise ValueError("at least two runs are needed (one to fit, one to check)")
    hold = [r for i, r in enumerate(runs) if i % every == 1]
    train = [r for i, r in enumerate(runs) if i % every != 1]
    return train, hold


def _picks(names: list[str], rng: np.random.Generator, n: int = BOOTSTRAP) -> list[list[str]]:
    return [list(rng.choice(names, size=len(names), replace=True)) for _ in range(n)]


def _bootstrap(base: Score, cands: list[Score], floor: Floor, picks: list[list[str]]
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Over bootstrap replicates of the held-out runs: each candidate's shrink
    and share of the gap above the floor (replicates x candidates), and the
    share of replicates each is best."""
    shr = np.zeros((len(picks), len(cands)))
    sha = np.zeros_like(shr)
    for b, pick in enumerate(picks):
        g0, e0 = base.gap(pick), floor.excess(base, pick)
        shr[b] = [1.0 - c.gap(pick) / g0 if g0 > 0 else 0.0 for c in cands]
        sha[b] = [1.0 - floor.excess(c, pick) / e0 if e0 > 0 else 0.0 for c in cands]
    best = (np.bincount(np.argmax(sha, axis=1), minlength=len(cands)) / len(picks)
            if cands else np.zeros(0))
    return shr, sha, best


def output_shrinks(before: Score, after: Score, seed: int = 0, n: int = BOOTSTRAP
                   ) -> dict[str, dict[str, Any]]:
    """Per output over the held-out runs: the gap before and after and the
    shrink, with a 95 % bootstrap interval over the runs (as _bootstrap)."""
    rng = np.random.default_rng(seed)
    names = list(before.per_run)
    picks = _picks(names, rng, n)
    out = {}
    for o in before.outputs():
        g0, g1 = before.output_gap(o), after.output_gap(o)
        reps = [1.0 - after.output_gap(o, p) / b if (b := before.output_gap(o, p)) > 0 else 0.0
                for p in picks]
        out[o] = {"before": g0, "after": g1, "shrink": 1.0 - g1 / g0 if g0 > 0 else 0.0,
                  "shrink_ci": (float(np.percentile(reps, 2.5)),
                                float(np.percentile(reps, 97.5)))}
    return out


def refit_bounds(model: GapModel, fitted: dict[str, float]) -> dict[str, tuple[float, float]]:
    """The one rule for re-fitting the base's parameters next to a candidate:
    within BASE_REFIT_FACTOR of the base fit's value, on the side of zero it
    is on (a value of 0: within BASE_REFIT_SPAN of the parameter's range
    around it), never beyond the parameter's own bounds."""
    out = {}
    for p in model.params():
        v = fitted[p.name]
        if v > 0:
            lo, hi = v / BASE_REFIT_FACTOR, v * BASE_REFIT_FACTOR
        elif v < 0:
            lo, hi = v * BASE_REFIT_FACTOR, v / BASE_REFIT_FACTOR
        else:
            half = 0.5 * BASE_REFIT_SPAN * (p.hi - p.lo)
            lo, hi = -half, half
        out[p.name] = (max(p.lo, lo), min(p.hi, hi))
    return out


def _with_effect(effect: Effect, base: GapModel, base_fit: Fit, train: Sequence[GapRun],
                 holdout: Sequence[GapRun], base_score: Score) -> tuple[CandidateResult, Score]:
    ext = effect.extend(base)
    eff_names = [p.name for p in effect.params()]
    # from the base fit (a pair: from its two singles' fits, the base's and the
    # first's parameters held where the first left them)
    bounds = refit_bounds(base, base_fit.values)
    start = {**base_fit.values, **getattr(effect, "start", {})}
    f = min((fit(ext, train, bounds=bounds, start={**start, **more},
                 fixed=getattr(effect, "fixed", None))
             for more in ({}, *getattr(effect, "starts", ()))), key=lambda f: f.cost)
    sc = score(ext, f.values, holdout)
    tr = score(ext, f.values, train)
    g0 = base_score.gap()
    gh = sc.gap()
    res = CandidateResult(effect.name, getattr(effect, "description", effect.name), f,
                          {n: f.values[n] for n in eff_names}, tr.gap(), gh,
                          1.0 - gh / g0 if g0 > 0 else 0.0, (0.0, 0.0), f.bic - base_fit.bic,
                          form=getattr(effect, "form", None) or None,
                          absent=_absent(effect, f.values))
    return res, sc


def _absent(effect: Effect, values: dict[str, float]) -> list[str]:
    """The effect's ``requires`` its fitted ``values`` fall short of, when they
    fall short of every one (a pair: of either part's); else empty."""
    if isinstance(effect, _Pair):
        return _absent(effect.a, values) + _absent(effect.b, values)
    req = getattr(effect, "requires", None) or {}
    short = [f"{n} = {values[n]:.3g} (needs {m:g})" for n, m in req.items()
             if abs(values[n]) < m]
    return short if req and len(short) == len(req) else []


_WORKER: tuple[Any, ...] = ()


def one_blas_thread() -> None:
    """For a worker of a process pool as large as the cores: its linear algebra
    on one thread. numpy's BLAS starts a thread per core in every process, and
    a pool of such processes contends for the cores (the diagnosis bench took
    119 s so, 86 s with one thread a worker)."""
    from threadpoolctl import threadpool_limits

    threadpool_limits(1)


_F = TypeVar("_F", bound=Callable[..., Any])


def _on_one_blas_thread(f: _F) -> _F:
    """``f`` with its linear algebra on one thread, as in the pools' workers:
    a fit's result then does not depend on the process it runs in (a BLAS on
    more threads sums in another order)."""
    @functools.wraps(f)
    def wrapped(*args: Any, **kwargs: Any) -> Any:
        from threadpoolctl import threadpool_limits

        with threadpool_limits(1):
            return f(*args, **kwargs)
    return wrapped  # type: ignore[return-value]


def _worker_init(*ctx: Any) -> None:
    """A candidate-fitting process: keeps the base fit and the runs it is sent once."""
    global _WORKER
    one_blas_thread()
    _WORKER = ctx


def _worker_fit(effect: Effect) -> tuple[CandidateResult, Score]:
    return _with_effect(effect, *_WORKER)


@_on_one_blas_thread
def _fit_effects(effects: list[Effect], ctx: tuple[Any, ...], jobs: int | None,
                 progress: Callable[[str], None] | None) -> list[tuple[CandidateResult, Score]]:
    """Each effect fitted and scored (``_with_effect`` with ``ctx``), on ``jobs``
    processes (default: all cores), in the order given."""
    jobs = min(jobs or os.cpu_count() or 1, len(effects))
    if jobs <= 1:
        out = []
        for eff in effects:
            if progress:
                progress(_label(eff.name, getattr(eff, "form", None)))
            out.append(_with_effect(eff, *ctx))
        return out
    # the runs go to each worker once (initializer), each task is one effect; the
    # ones with the most parameters (the longest fits) first, so that no long one
    # is left to run alone at the end
    order = sorted(range(len(effects)), key=lambda i: -len(effects[i].params()))
    with cf.ProcessPoolExecutor(jobs, initializer=_worker_init, initargs=ctx) as ex:
        futs = {i: ex.submit(_worker_fit, effects[i]) for i in order}
        out = []
        for i, eff in enumerate(effects):
            out.append(futs[i].result())
            if progress:
                progress(_label(eff.name, getattr(eff, "form", None)))
        return out


def _label(name: str, form: str | None) -> str:
    """A name with the forms it stands for, e.g. "a + b (hub)"."""
    forms = [f for f in (form or "").split(" + ") if f]
    return f"{name} ({', '.join(forms)})" if forms else name


def _form_name(form: Effect) -> str:
    """What a family's form is called: its ``form``, else its name."""
    return getattr(form, "form", None) or form.name


def _fit_families(candidates: Sequence[Effect], ctx: tuple[Any, ...], jobs: int | None,
                  progress: Callable[[str], None] | None
                  ) -> tuple[list[CandidateResult], list[Score], list[Effect]]:
    """Each candidate fitted and scored (``_fit_effects``); a family's forms
    each alone, the family represented by its form of lowest training BIC.
    Returns the results (named for the family), their scores and the effect
    each stands for (the form, for pairs)."""
    tasks = [(i, f) for i, e in enumerate(candidates)
             for f in (getattr(e, "forms", None) or [e])]
    fitted = _fit_effects([f for _, f in tasks], ctx, jobs, progress)
    best: dict[int, tuple[CandidateResult, Score, Effect]] = {}
    for (i, f), (r, sc) in zip(tasks, fitted):
        if i not in best or r.fit.bic < best[i][0].fit.bic:
            best[i] = (r, sc, f)
    out = []
    for i, e in enumerate(candidates):
        r, sc, f = best[i]
        if f is not e:
            r = dataclasses.replace(r, name=e.name, form=_form_name(f))
        out.append((r, sc, f))
    return [r for r, _, _ in out], [sc for _, sc, _ in out], [f for _, _, f in out]


@dataclass
class Adequacy:
    """Why a fitted model cannot carry an attribution. ``broken``: a model's
    own physical-order rule (its optional ``violations(values)``).
    ``trivial``: outputs predicted no better than by their mean (held-out gap
    >= INADEQUATE_GAP). ``on_bound``: parameters within ON_BOUND of their range
    from a bound. Only a candidate that cures all of it may be named: its
    re-fit inside every bound, in physical order, and every output's gap below
    CURED_GAP (an absurd base is not rescued by whatever halves its gap; a
    Stribeck curve fitted upside down to a pad without a static peak may be by
    the friction law that has none)."""

    broken: list[str]
    trivial: list[str]
    on_bound: list[str]

    @property
    def ok(self) -> bool:
        return not (self.broken or self.trivial or self.on_bound)

    def problems(self) -> list[str]:
        return self.broken + self.trivial + self.on_bound


def adequacy(model: GapModel, values: dict[str, float], sc: Score | None = None) -> Adequacy:
    """The :class:`Adequacy` of ``model`` at ``values`` (``sc``: its held-out score)."""
    trivial = []
    if sc is not None:
        for o in sc.outputs():
            g = sc.output_gap(o)
            if g >= INADEQUATE_GAP:
                trivial.append(f"{o}: held-out gap {g:.2f}, no better than predicting its mean")
    broken = list(getattr(model, "violations", lambda v: [])(values))
    bound = []
    for p in model.params():
        v, span = values[p.name], p.hi - p.lo
        if min(v - p.lo, p.hi - v) <= ON_BOUND * span:
            side = "lower" if v - p.lo <= p.hi - v else "upper"
            bound.append(f"{p.name} = {v:.4g} {p.unit}".rstrip() +
                         f" sits on its {side} bound ({p.lo:.4g}..{p.hi:.4g})")
    return Adequacy(broken, trivial, bound)


def _cured(base: GapModel, base_adequacy: Adequacy, chosen: CandidateResult,
           chosen_score: Score) -> list[str]:
    """What still stands against naming ``chosen`` for an inadequate base
    (empty: it cures it)."""
    with_it = adequacy(base, {p.name: chosen.fit.values[p.name] for p in base.params()})
    left = with_it.broken + with_it.on_bound
    if base_adequacy.trivial:
        left += [f"{o}: held-out gap {chosen_score.output_gap(o):.2f} (needs < {CURED_GAP:g})"
                 for o in chosen_score.outputs() if chosen_score.output_gap(o) >= CURED_GAP]
    return left


def fit_cost(model: GapModel, values: dict[str, float], runs: Sequence[GapRun]) -> float:
    """The fit's cost at ``values``: 0.5 sum of squared normalised residuals."""
    r = residuals(model, values, runs, _scales(runs, model.outputs))
    return 0.5 * float(np.sum(r ** 2))


def unidentified(model: GapModel, base_fit: Fit, runs: Sequence[GapRun]) -> list[str]:
    """Base parameters the training runs cannot move: a change of UNIDENT_STEP
    of the parameter's range changes the fit's cost by less than UNIDENT_COST
    (relative)."""
    c0 = fit_cost(model, base_fit.values, runs)
    out = []
    for p in model.params():
        v = dict(base_fit.values)
        step = UNIDENT_STEP * (p.hi - p.lo)
        v[p.name] = v[p.name] + step if v[p.name] + step <= p.hi else v[p.name] - step
        try:
            c = fit_cost(model, v, runs)
        except SimulationRefused:
            continue
        if abs(c - c0) < UNIDENT_COST * c0:
            out.append(p.name)
    return out


def mask_artefacts(model: GapModel, runs: Sequence[GapRun]) -> tuple[list[GapRun], list[str]]:
    """The runs with the samples of their sensor artefacts NaN (fits and scores
    skip them), as the model's optional ``artefacts(run)`` finds them (objects
    with ``signal``, ``start``, ``end``, ``description``); and one line per
    artefact, "run: description"."""
    find = getattr(model, "artefacts", None)
    if find is None:
        return list(runs), []
    out, lines = [], []
    for r in runs:
        found = find(r)
        if not found:
            out.append(r)
            continue
        outputs = {k: np.array(v, dtype=np.float64) for k, v in r.outputs.items()}
        for a in found:
            outputs[a.signal][a.start:a.end] = np.nan
            lines.append(f"{r.name}: {a.description}")
        out.append(dataclasses.replace(r, outputs=outputs))
    return out, lines


@_on_one_blas_thread
def diagnose(base: GapModel, runs: Sequence[GapRun], candidates: Sequence[Effect], *,
             holdout: Sequence[str] | None = None, try_pairs: bool = True, seed: int = 0,
             jobs: int | None = None,
             signatures: Callable[[str, GapRun, dict[str, np.ndarray]], dict[str, Any]]
             | None = None, progress: Callable[[str], None] | None = None) -> Diagnosis:
    """Run the whole diagnosis (see the module docstring). ``jobs``: processes
    fitting candidates (default: all cores; 1 inside another pool)."""
    runs, artefacts = mask_artefacts(base, runs)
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
    floor = calibrated_floor(base, base_fit.values, hold, seed=seed)
    names = [r.name for r in hold]
    msgs = []
    if any(r.previous is not None for r in runs):
        rests = sorted({r.rest_s for r in runs if r.previous is not None})
        msgs.append("the runs are one sequence, in the order given ("
                    + ", ".join(f"{x:g}" for x in rests) + " s apart): slow states carry "
                    "from run to run")
    if artefacts:
        more = f"; and {len(artefacts) - 5} more" if len(artefacts) > 5 else ""
        msgs.append(f"sensor artefacts masked from the fit ({len(artefacts)}): "
                    + "; ".join(artefacts[:5]) + more)
    if len(hold) < 2:
        msgs.append(f"one held-out run ({names[0]}): the bootstrap over held-out runs has "
                    "nothing to resample, so each interval is a point; hold out more runs")
    above = floor.above(base_score)
    common = dict(base=base_fit, base_gap_train=score(base, base_fit.values, train).gap(),
                  base_gap_holdout=g_base, floor=floor, train=[r.name for r in train],
                  holdout=names, base_score=base_score, above_floor=above,
                  unidentified=unidentified(base, base_fit, train), artefacts=artefacts)
    if common["unidentified"]:
        msgs.append("not identified by the training runs (reported, not fitted): "
                    + ", ".join(common["unidentified"]))
    align = alignment(base, base_fit.values, runs, floor)
    if align.shift:
        return Diagnosis("misaligned", [], candidates=[], pairs=[], best_score=None,
                         messages=msgs, alignment=align, **common)
    adq = adequacy(base, base_fit.values, base_score)
    ctx = (base, base_fit, train, hold, base_score)
    results, scores, forms = _fit_families(candidates, ctx, jobs, progress)
    picks = _picks(names, rng)
    _intervals(results, scores, base_score, floor, picks, p_best=True)
    order = sorted(range(len(results)), key=lambda i: -results[i].share)
    results = [results[i] for i in order]
    scores = [scores[i] for i in order]
    effects = [forms[i] for i in order]
    if signatures is not None:
        base_res = {r.name: {o: r.outputs[o] - v
                             for o, v in compared_outputs(base)(base_fit.values, r).items()}
                    for r in hold}
        for c in results[:3]:
            c.evidence = {r.name: signatures(c.name, r, base_res[r.name]) for r in hold}
    if not above:
        msgs += [f"{b} (the data fit within the floor all the same)" for b in adq.on_bound]
        best = results[0] if results else None
        if best is not None and best.significant:
            # a model within the noise is adequate: a candidate that trims
            # noise-sized residuals is not named as its cause
            msgs.append(f"within the noise: {best.name} would trim the held-out gap by "
                        f"{100 * best.shrink:.0f} %, but every output's gap is within its "
                        f"floor")
        return Diagnosis("no significant gap", [], candidates=results, pairs=[],
                         best_score=None, messages=msgs, alignment=align, **common)
    pairs: list[CandidateResult] = []
    pscores: list[Score] = []
    refit = [i for i, e in enumerate(effects) if getattr(e, "refit_only", False)]
    sig = [i for i, c in enumerate(results) if c.significant and i not in refit]
    if try_pairs and sig and floor.above(scores[sig[0]]) and len(results) >= 2:
        # the best single candidate leaves a significant gap: it with each of the
        # next two, added to it as it was fitted (forward selection: the base's
        # parameters and the best one's held, the second's fitted on what is left)
        top = [i for i in range(len(results)) if i not in refit][:3]
        held = {p.name for p in base.params()} | {p.name for p in effects[top[0]].params()}
        combos: list[Effect] = []
        for b in top[1:]:
            start = _start(results[top[0]], results[b])
            combos.append(_Pair(effects[top[0]], effects[b], start,
                                {k: v for k, v in start.items() if k in held}))
        pfit = _fit_effects(combos, ctx, jobs, progress)
        pairs = [r for r, _ in pfit]
        pscores = [sc for _, sc in pfit]
        _intervals(pairs, pscores, base_score, floor, picks, p_best=False)
        msgs.append(f"pairs tried: {', '.join(p.name for p in pairs)}")
    chosen_i = sig[0] if sig else None
    chosen, chosen_score = ((results[chosen_i], scores[chosen_i]) if chosen_i is not None
                            else (None, None))
    best_pair = max((i for i, p in enumerate(pairs) if p.significant),
                    key=lambda i: pairs[i].share, default=None)
    if best_pair is not None and (chosen is None
                                  or pairs[best_pair].share > chosen.share + PAIR_GAIN):
        chosen, chosen_score = pairs[best_pair], pscores[best_pair]
    for c in results[:3]:
        if c.absent and c.share >= MIN_SHARE:
            msgs.append(f"{c.label} would remove {100 * c.share:.0f} % of the gap above the "
                        f"floor, but its fit has {', '.join(c.absent)}: not the effect named")
        if c.worse and c.share >= MIN_SHARE:
            msgs.append(f"{c.name} would remove {100 * c.share:.0f} % of the gap above the "
                        f"floor but makes {', '.join(c.worse)} worse: not its cause")
    best_refit = max(refit, key=lambda i: results[i].share, default=None)
    if best_refit is not None and results[best_refit].significant and (
            chosen is None or results[best_refit].share >= chosen.share - PAIR_GAIN):
        # the base's own parameters, re-fitted, do as well: no unmodelled effect
        r = results[best_refit]
        than = "" if chosen is None else f", as much as {chosen.name} ({100 * chosen.share:.0f} %)"
        return Diagnosis("model inadequate", [], candidates=results, pairs=pairs,
                         best_score=None, messages=msgs, alignment=align,
                         problems=adq.problems() + [
                             f"{r.name}: re-fitting {', '.join(r.effect_values)} removes "
                             f"{100 * r.share:.0f} % of the gap above the floor{than}: the gap "
                             "is the model's parameters, not an unmodelled effect (fit them)"],
                         **common)
    if chosen is not None and not adq.ok:
        # the base alone is inadequate: only a candidate that cures it may be named
        still = _cured(base, adq, chosen, chosen_score)
        if still:
            return Diagnosis("model inadequate", [], candidates=results, pairs=pairs,
                             best_score=None, messages=msgs, alignment=align,
                             problems=adq.problems() + [f"with {chosen.name} too: "
                                                        f"{'; '.join(still)}"], **common)
        msgs.append(f"the base alone: {'; '.join(adq.problems())}; {chosen.name} cures it")
    if chosen is None:
        if not adq.ok:
            return Diagnosis("model inadequate", [], candidates=results, pairs=pairs,
                             best_score=None, messages=msgs, alignment=align,
                             problems=adq.problems(), **common)
        return Diagnosis("unexplained", [], candidates=results, pairs=pairs, best_score=None,
                         messages=msgs, alignment=align, **common)
    lag_s = _fitted_delay(chosen, effects, results, pairs)
    rate = hold[0].rate_hz
    if (align.best != 0 and align.share >= MIN_SHARE and not align.worse
            and align.share >= chosen.share - PAIR_GAIN) or \
            (lag_s is not None and lag_s <= ALIGN_RANGE / rate):
        # a log shifted by a few samples does as well as the effect, or the effect
        # is a delay no longer than such a shift: the simpler explanation, and
        # one that no physics should be named for
        msgs.append(f"{chosen.name} would remove {100 * chosen.share:.0f} % of the gap above "
                    f"the floor" + (f" with a delay of {1e3 * lag_s:.1f} ms"
                                    if lag_s is not None else "") +
                    f"; a shift of the measurements by {align.best:+d} samples removes "
                    f"{100 * align.share:.0f} %")
        return Diagnosis("misaligned", [], candidates=results, pairs=pairs, best_score=None,
                         messages=msgs, alignment=dataclasses.replace(align, shift=align.best),
                         **common)
    left = floor.above(chosen_score)
    runner = next((c for c in results + pairs if c is not chosen
                   and c.name not in chosen.name.split(" + ")
                   and chosen.name not in c.name.split(" + ")), None)
    if runner is not None:
        margin = chosen.share - runner.share
        msgs.append(f"margin over the runner-up ({runner.name}): "
                    f"{100 * margin:.0f} points of the gap above the floor"
                    + (f"; P(best) {chosen.p_best:.2f}" if chosen not in pairs else "") + (
                        f"; {runner.name} would do nearly as well: the runs hardly tell them "
                        "apart" if runner.significant and margin < TIE_MARGIN else ""))
    verdict = ("explained" if not left or chosen.share >= EXPLAINED_SHARE
               else "partly explained")
    return Diagnosis(verdict, chosen.name.split(" + "), candidates=results, pairs=pairs,
                     best_score=chosen_score, messages=msgs, alignment=align,
                     left_above=left, **common)


def _fitted_delay(chosen: CandidateResult, effects: Sequence[Effect],
                  results: Sequence[CandidateResult], pairs: Sequence[CandidateResult]
                  ) -> float | None:
    """The chosen single candidate's fitted time shift, s, when all it does is
    shift in time: its optional ``delays`` (parameter names in seconds,
    summed), every other parameter within its optional ``neutral`` range
    (name -> (lo, hi): no effect); None otherwise."""
    if chosen in pairs:
        return None
    eff = effects[list(results).index(chosen)]
    names = getattr(eff, "delays", ())
    neutral = getattr(eff, "neutral", {})
    if not names or any(not lo <= chosen.fit.values[n] <= hi for n, (lo, hi) in neutral.items()):
        return None
    return float(sum(chosen.fit.values[n] for n in names))


def _intervals(results: list[CandidateResult], scores: list[Score], base_score: Score,
               floor: Floor, picks: list[list[str]], p_best: bool) -> None:
    """Each result's share of the excess gap (Floor.excess) and the bootstrap
    intervals."""
    shr, sha, best = _bootstrap(base_score, scores, floor, picks)
    e0 = floor.excess(base_score)
    for i, (r, sc) in enumerate(zip(results, scores)):
        r.share = 1.0 - floor.excess(sc) / e0 if e0 > 0 else 0.0
        r.worse = floor.worse(base_score, sc)
        r.shrink_ci = (float(np.percentile(shr[:, i], 2.5)), float(np.percentile(shr[:, i], 97.5)))
        r.share_ci = (float(np.percentile(sha[:, i], 2.5)), float(np.percentile(sha[:, i], 97.5)))
        if p_best:
            r.p_best = float(best[i])


def _start(a: CandidateResult, b: CandidateResult) -> dict[str, float]:
    """A pair's fit starts where its singles ended: each one's effect values,
    the base's re-fit as the better single left it."""
    base = a.fit.values if a.share >= b.share else b.fit.values
    return {**base, **a.effect_values, **b.effect_values}


@dataclass
class _Pair:
    """Two candidates at once (their parameters side by side); ``start``: where
    the fit starts; ``fixed``: parameters held there."""

    a: Any
    b: Any
    start: dict[str, float] = field(default_factory=dict)
    fixed: dict[str, float] | None = None

    @property
    def name(self) -> str:
        return f"{self.a.name} + {self.b.name}"

    @property
    def description(self) -> str:
        return f"{self.a.description}; {self.b.description}"

    @property
    def form(self) -> str | None:
        forms = [getattr(x, "form", None) or "" for x in (self.a, self.b)]
        return " + ".join(forms) if any(forms) else None

    def params(self) -> list[Param]:
        return self.a.params() + self.b.params()

    def extend(self, model: GapModel) -> GapModel:
        return self.b.extend(self.a.extend(model))


def extended(base: GapModel, candidates: Sequence[Effect], result: CandidateResult
             ) -> GapModel:
    """The base with the effect(s) a ranked result stands for (a family's
    form where it has one; "a + b": both)."""
    by = {c.name: c for c in candidates}
    names = result.name.split(" + ")
    forms = (result.form or "").split(" + ")
    forms += [""] * (len(names) - len(forms))
    model = base
    for name, form in zip(names, forms):
        eff = by[name]
        if form:
            eff = next(f for f in eff.forms if _form_name(f) == form)
        model = eff.extend(model)
    return model


__all__ = ["VERDICTS", "Adequacy", "Alignment", "CandidateResult", "Diagnosis", "Effect", "Fit",
           "Floor", "GapModel", "GapRun", "Param", "Score", "SimulationRefused", "adequacy",
           "alignment",
           "calibrated_floor", "compared_outputs", "diagnose", "extended", "fit", "noise_floor",
           "output_shrinks", "refit_bounds", "residuals", "score", "shifted", "split",
           "unidentified"]

"""The rig as a :mod:`stickslip.gap` model, and the candidate library.

Base model: sim_c's rig (DC motor with electrics, three inertias, Stribeck pad
with the stick switch) driven by the applied duty and the commanded pad
force; outputs as the rig measures them: motor and rotor-1 speeds over a short
window of the encoder angles, and the force sensor's reading.

Candidates are written here, on the host, each a physical family a modeller
would try (docs/diagnosis.md, "Candidate library"); they are deliberately not
the independent generator's effect models (stickslip.gap_truth), and but for
one form not the virtual rig's (hil/plant/effects.c), so the blind validation
is not circular: e.g. the plant's heated pad against a trend, a settling start
and a pad state driven by the measured slip, its servo with slew limit and
linkage against a slew limit, a second-order response, a dead time and a gain.
The one: friction_hysteresis' damped bristles are sim_c's LuGre law, as the
plant's are (a damped bristle contact is that law), so the virtual rig's LuGre
cases are circular; the independent generator's damped pads are not LuGre.
Near it: motor_electrics' warm winding is the textbook first-order thermal
state heated by i^2 R, as the independent generator's is (here the current
is the one the measurements imply, there the simulated one).

Slow states (a pad's heat, its wear, a winding's temperature) are driven by
the measurements and, when the runs are a sequence (gap.in_sequence), carry
from each run to the next.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

import numpy as np

from . import estimate as E
from . import gap_artefacts
from .gap import GapRun, Param, SimulationRefused
from .params import ChainParams
from .sim import Model, ParameterError, RigParams, SimSettings

OUTPUTS = ("w_motor", "w_rotor1", "force")
WINDOW = 10          # samples of the encoder speed window
#: Largest model step, s; the step divides the sample period exactly. Against
#: 1e-4 s it moves the restarted gap of blind cases at their true parameters by
#: at most 3e-4, noise floors being 0.04-0.07 (tools/diagnosis/fit_criterion.py).
H_MAX = 5e-4
#: The compared outputs (fit and held-out score): the model restarted from the
#: measured state this often (multiple shooting). A stick-slip cycle's phase
#: drifts within seconds in a free run, so that a free-run cost is a needle in
#: parameters that change the period (play, contact compliance); restarted,
#: each segment is compared before its phase can drift.
SHOOT_S = 0.5
#: The shortest run the diagnosis takes: four restart windows (a fit or a score
#: on fewer is one or two segments' phase), and twenty encoder-speed windows of
#: samples (below that the derived speeds are mostly their own window's edges).
MIN_RUN_S = 4 * SHOOT_S
MIN_RUN_SAMPLES = 20 * WINDOW
#: Base parameters re-fitted by default: the motor constant, the bit-side
#: inertia and the pad's friction levels (static and kinetic).
BASE_FIT = ("motor_Ke", "J_rotor1", "fric.mu_s", "fric.mu_c")


def _delay(x: np.ndarray, samples: float, start: float | None = None) -> np.ndarray:
    """x delayed by a (fractional) number of samples, ``start`` before it
    (default: the first value held)."""
    if samples <= 0:
        return x
    t = np.arange(len(x)) - samples
    return np.interp(t, np.arange(len(x)), x, left=x[0] if start is None else start)


def _second_order(x: np.ndarray, tau_s: float, zeta: float, rate_hz: float, start: float
                  ) -> np.ndarray:
    """x through a unit-gain second-order response (natural period 2 pi tau_s,
    damping zeta: under 1 it overshoots, well above 1 it is a first-order lag
    of about 2 zeta tau_s), exact for a zero-order-hold input, starting at rest
    at ``start``."""
    if tau_s <= 0:
        return x
    from scipy.linalg import expm
    from scipy.signal import lfilter

    # the zero-order-hold discretisation from the augmented state (position,
    # rate, held input), and its transfer function from position: a fit calls
    # this at every evaluation (scipy's cont2discrete takes 30 times longer)
    wn = 1.0 / tau_s
    aug = np.array([[0.0, 1.0, 0.0], [-wn * wn, -2.0 * zeta * wn, wn * wn], [0.0, 0.0, 0.0]])
    e = expm(aug / rate_hz)
    (a11, a12), (a21, a22) = e[:2, :2]
    b1, b2 = e[:2, 2]
    num = [b1, a12 * b2 - a22 * b1]     # row k: the state at the end of sample k
    den = [1.0, -(a11 + a22), a11 * a22 - a12 * a21]
    return lfilter(num, den, x - start) + start


def _slew(x: np.ndarray, max_per_sample: float, start: float) -> np.ndarray:
    """x with its change limited to ``max_per_sample`` per sample, from
    ``start``; piecewise (a ramp towards each constant stretch of x), so that
    a stepped command costs its steps, not its samples."""
    if not math.isfinite(max_per_sample):
        return x
    out = np.empty(len(x))
    edges = np.concatenate([[0], np.flatnonzero(np.diff(x)) + 1, [len(x)]])
    y = start
    for i0, i1 in zip(edges[:-1].tolist(), edges[1:].tolist()):
        v = float(x[i0])
        k = np.arange(1, i1 - i0 + 1)
        ramp = np.minimum(k * max_per_sample, abs(v - y))
        out[i0:i1] = y + math.copysign(1.0, v - y) * ramp
        y = float(out[i1 - 1])
    return out


#: Width of the corner of a soft ceiling (duty): narrow enough that the ceiling
#: changes nothing far below it, wide enough to give a fit a gradient there.
CEILING_KNEE = 0.05


def _soft_ceiling(x: np.ndarray, top: float) -> np.ndarray:
    """min(x, top) with its corner rounded over about CEILING_KNEE (x >= 0)."""
    return top - CEILING_KNEE * np.logaddexp(0.0, (top - x) / CEILING_KNEE)


def actuator(cmd: np.ndarray, rate_hz: float, fx: dict[str, float], start: float
             ) -> np.ndarray:
    """The brake force the servo makes of its command: rate-limited
    (fx.act_slew, s per N; 0: none), a second-order response (act_tau,
    act_zeta) or a first-order lag (act_tau without act_zeta), late by
    act_delay, times act_gain; from the state the run starts in (``start``, N
    of force: a released brake starts at 0, not settled at the first
    command)."""
    gain = fx.get("act_gain", 1.0)
    x0 = start / gain if gain > 0 else 0.0
    slew = fx.get("act_slew", 0.0)
    y = _slew(cmd, 1.0 / (slew * rate_hz) if slew > 0 else math.inf, x0)
    if "act_zeta" in fx:
        y = _second_order(y, fx.get("act_tau", 0.0), fx["act_zeta"], rate_hz, x0)
    else:
        y = _lag(y, fx.get("act_tau", 0.0), rate_hz, x0)
    return _delay(y, fx.get("act_delay", 0.0) * rate_hz, x0) * gain


def _lag(x: np.ndarray, tau_s: float, rate_hz: float, start: float | None = None
         ) -> np.ndarray:
    """First-order lag (exact for a zero-order-hold input), from ``start``
    (default: x[0], settled)."""
    if tau_s <= 0:
        return x
    a = math.exp(-1.0 / (rate_hz * tau_s))
    from scipy.signal import lfilter

    y, _ = lfilter([1 - a], [1, -a], x, zi=[a * (x[0] if start is None else start)])
    return y


#: The pad state's drive at a typical slip (friction_drift's thermal or wear
#: state): 1 at this rotor-1 speed and pad force.
PAD_W_REF = 5.0     # rad/s
PAD_N_REF = 10.0    # N


def pad_factor(run: GapRun, fx: dict[str, float]) -> np.ndarray:
    """Friction factor 1 + pad_gain y of a pad whose state y follows what slides
    through the contact, y' = (D - y) / pad_tau, with the drive
    D = |w_rotor1| / PAD_W_REF (N / PAD_N_REF)^pad_load of the measured speed
    and force: the sliding distance at pad_load 0 (wear, bedding-in), the
    dissipated power at 1 (a pad heating and cooling). A slow state, so the
    measured slip drives it as well as the model's would, restarts or not.
    It starts at pad_start, or, in a sequence of runs, where the previous run
    left it, relaxed over the rest between them."""
    return np.maximum(1.0 + fx["pad_gain"] * _pad_state(run, fx), 0.05)


def _pad_state(run: GapRun, fx: dict[str, float]) -> np.ndarray:
    def drive(r: GapRun, start: float) -> np.ndarray:
        w = np.abs(np.nan_to_num(r.outputs["w_rotor1"]))
        n = np.maximum(np.nan_to_num(r.outputs.get("force", r.inputs["force_cmd"])), 0.0)
        return w / PAD_W_REF * (n / PAD_N_REF) ** fx.get("pad_load", 1.0)

    return _carried_lag(run, fx.get("pad_tau", 20.0), fx.get("pad_start", 0.0), drive)


def _carried_lag(run: GapRun, tau: float, start0: float,
                 drive: Callable[[GapRun, float], np.ndarray]) -> np.ndarray:
    """A slow state y' = (D - y) / tau over the run, D = drive(run, start),
    from start0, or, in a sequence of runs, from where the previous run left
    it, relaxed over the rest between them."""
    start = (start0 if run.previous is None else
             float(_carried_lag(run.previous, tau, start0, drive)[-1])
             * math.exp(-run.rest_s / tau))
    return _lag(drive(run, start), tau, run.rate_hz, start)


def wear_factor(run: GapRun, fx: dict[str, float]) -> np.ndarray:
    """Friction factor 1 + wear_gain s / (s + wear_half) of a pad bedding in
    or wearing with the distance s it has slid (rad of rotor 1, from the
    measured speed): wear_start before the first run, and in a sequence of
    runs all that the previous runs slid (wear does not recover at rest)."""
    s = _slid(run, fx)
    return np.maximum(1.0 + fx["wear_gain"] * s / (s + fx["wear_half"]), 0.05)


def _slid(run: GapRun, fx: dict[str, float]) -> np.ndarray:
    before = (fx.get("wear_start", 0.0) if run.previous is None
              else float(_slid(run.previous, fx)[-1]))
    return before + np.cumsum(np.abs(np.nan_to_num(run.outputs["w_rotor1"]))) / run.rate_hz


#: Copper's temperature coefficient of resistance, 1/K.
ALPHA_CU = 0.0039


def winding_factor(run: GapRun, fx: dict[str, float], p: RigParams) -> np.ndarray:
    """The armature resistance of each sample as a factor of p.motor_R, the
    resistance cold: 1 + ALPHA_CU T of a winding T kelvin warm, T' = (wind_rise
    P - T) / wind_tau, heated by P = i^2 R of the current the measured duty
    and motor speed imply (quasi-static: the armature's L / R is a
    millisecond). A slow state, driven by the measurements as the pad's is
    (pad_factor). It starts wind_t0 warm, or, in a sequence of runs, where the
    previous run left it, cooled over the rest between them."""
    return 1.0 + ALPHA_CU * _winding_temp(run, fx, p)


def _winding_temp(run: GapRun, fx: dict[str, float], p: RigParams) -> np.ndarray:
    def drive(r: GapRun, start: float) -> np.ndarray:
        w = np.nan_to_num(r.outputs["w_motor"])
        r_warm = p.motor_R * (1.0 + ALPHA_CU * start)
        return fx["wind_rise"] * (p.v_supply * r.inputs["duty"] - p.motor_Ke * w) ** 2 / r_warm

    return _carried_lag(run, fx["wind_tau"], fx["wind_t0"], drive)


#: The hub form's contact: damping ratio of the hub on its contact spring, and
#: the model step against the contact's period (step x natural frequency).
HUB_ZETA = 0.2
HUB_STEP = 0.2


def hub_chain(p: RigParams, share: float, k_contact: float) -> ChainParams:
    """The rig's chain with a coupling hub beyond the motor's free play: a
    share of J_motor moved onto its own inertia, joined to the motor by a
    contact spring (the spring the play is in, sim_c's spring 1) and to rotor 2
    by shaft 1."""
    c = Model(p).chain
    j_hub = share * p.J_motor
    c_contact = 2.0 * HUB_ZETA * math.sqrt(k_contact * j_hub)
    return dataclasses.replace(
        c, n=4, J=np.array([p.J_motor - j_hub, j_hub, c.J[1], c.J[2]]),
        k=np.array([0.0, k_contact, c.k[1], c.k[2]]),
        c=np.array([0.0, c_contact, c.c[1], c.c[2]]),
        b=np.array([c.b[0], 0.0, c.b[1], c.b[2]]),
        tc=np.array([c.tc[0], 0.0, c.tc[1], c.tc[2]]))


def disc_chain(p: RigParams, share: float, k_disc: float, zeta: float) -> ChainParams:
    """The rig's chain with the brake disc on a compliant hub: rotor 1 split
    into its hub (the encoder and the bearing) and the disc the pad acts on (a
    share of J_rotor1), joined by a spring k_disc of damping ratio zeta. The
    encoder's inertia is the third (Model.run_modified's ``sensed`` = 2)."""
    c = Model(p).chain
    j_disc = share * p.J_rotor1
    j_hub = p.J_rotor1 - j_disc
    c_disc = 2.0 * zeta * math.sqrt(k_disc * j_hub * j_disc / p.J_rotor1)
    return dataclasses.replace(
        c, n=4, J=np.array([c.J[0], c.J[1], j_hub, j_disc]),
        k=np.array([c.k[0], c.k[1], c.k[2], k_disc]),
        c=np.array([c.c[0], c.c[1], c.c[2], c_disc]),
        b=np.array([c.b[0], c.b[1], c.b[2], 0.0]),
        tc=np.array([c.tc[0], c.tc[1], c.tc[2], 0.0]))


def _disc_omega(p: RigParams, share: float, k_disc: float) -> float:
    """The disc's natural frequency on its hub, rad/s (the two parts free)."""
    j_disc = share * p.J_rotor1
    return math.sqrt(k_disc * (1.0 / j_disc + 1.0 / (p.J_rotor1 - j_disc)))


@dataclass
class RigGapModel:
    """The rig model with the parameters in ``fit`` free (bounds: factors of the
    nominal), plus effect parameters (``extra``), at the nominal ``rig``."""

    rig: RigParams = field(default_factory=RigParams)
    fit: Sequence[str] = BASE_FIT
    bound_factor: float = 1.5
    extra: list[Param] = field(default_factory=list)
    name: str = "rig"
    outputs: Sequence[str] = OUTPUTS
    shoot_s: float = SHOOT_S     # restart interval of predict, s (0: free runs)
    h_max: float = H_MAX         # largest model step, s

    def params(self) -> list[Param]:
        ps = []
        for n in self.fit:
            v = E.get_param(self.rig, n)
            ps.append(Param(n, v, v / self.bound_factor, v * self.bound_factor))
        return ps + list(self.extra)

    def with_extra(self, extra: list[Param], name: str) -> "RigGapModel":
        return dataclasses.replace(self, extra=self.extra + extra, name=f"{self.name} + {name}")

    def simulate(self, values: dict[str, float], run: GapRun) -> dict[str, np.ndarray]:
        """The outputs of a free run over the whole recording."""
        return self._outputs(values, run, None)

    def predict(self, values: dict[str, float], run: GapRun) -> dict[str, np.ndarray]:
        """The outputs restarted every ``shoot_s`` from the measured state (what
        fits minimise and held-out runs are scored on); a free run when the run
        has no encoder angles."""
        return self._outputs(values, run,
                             measured_states(run, round(self.shoot_s * run.rate_hz)))

    def artefacts(self, run: GapRun) -> list[gap_artefacts.Artefact]:
        """The sensor artefacts of a run (one-sided spikes, a reading that
        oscillates at rest): gap.diagnose masks them from the fit."""
        return gap_artefacts.artefacts(run.outputs, run.inputs, run.rate_hz)

    def violations(self, values: dict[str, float]) -> list[str]:
        """Physical order the fitted values break: kinetic friction above static."""
        p = E.with_params(self.rig, {k: x for k, x in values.items() if not k.startswith("fx.")})
        if p.fric.mu_c > p.fric.mu_s:
            return [f"fric.mu_c = {p.fric.mu_c:.4g} above fric.mu_s = {p.fric.mu_s:.4g} "
                    "(kinetic friction above static)"]
        return []

    def synthesize(self, values: dict[str, float], run: GapRun,
                   rng: np.random.Generator) -> GapRun:
        """A recording this model would make of ``run``'s inputs at ``values``:
        a free run from rest, measured as ``run`` was (the noise floor's
        parametric bootstrap, gap.calibrated_floor): encoder angles quantised
        to the step their declared speed noise stands for (encoder_speed's
        inverse) from a random count phase, speeds derived over the same
        window, the force reading with its declared white noise while the pad
        is applied (0 when released, as read). Outputs without angles get
        their declared white noise."""
        sim, meas_force = self._simulate(values, run, None)
        outputs, signals = {}, {}
        angles = {"theta_motor": sim["theta_motor"], "theta_rotor1": sim["theta_rotor1"]}
        speed_of = {"w_motor": "theta_motor", "w_rotor1": "theta_rotor1"}
        model_out = self._measured(sim, meas_force)
        for o in self.outputs:
            sd = run.noise.get(o, 0.0)
            th = speed_of.get(o)
            if th is not None and th in run.signals:
                step = encoder_step(sd, run.rate_hz)
                if step > 0:
                    c = np.floor(angles[th] / step + rng.uniform())
                    signals[th] = (c + 0.5) * step
                else:
                    signals[th] = angles[th].copy()
                outputs[o] = E.window_speed(signals[th], WINDOW, run.rate_hz)
            elif o == "force":
                applied = run.inputs["force_cmd"] > 0
                outputs[o] = np.where(applied, model_out[o] + sd * rng.standard_normal(run.n),
                                      0.0)
            else:
                outputs[o] = model_out[o] + sd * rng.standard_normal(run.n)
        return dataclasses.replace(run, name=f"{run.name}~synthetic", outputs=outputs,
                                   signals={**run.signals, **signals})

    def _outputs(self, values: dict[str, float], run: GapRun,
                 resets: tuple[np.ndarray, np.ndarray] | None) -> dict[str, np.ndarray]:
        sim, meas_force = self._simulate(values, run, resets)
        return self._measured(sim, meas_force)

    @staticmethod
    def _measured(sim: dict[str, np.ndarray], meas_force: np.ndarray
                  ) -> dict[str, np.ndarray]:
        return {"w_motor": E.window_mean(sim["w"][:, 0], WINDOW),
                "w_rotor1": E.window_mean(sim["w_rotor1"], WINDOW), "force": meas_force}

    def _simulate(self, values: dict[str, float], run: GapRun,
                  resets: tuple[np.ndarray, np.ndarray] | None
                  ) -> tuple[dict[str, np.ndarray], np.ndarray]:
        """The chain's samples (Model.run_modified's, plus the motor's and
        the rotor-1 encoder's angle and speed) and the force the sensor reads."""
        v = dict(values)
        rig_fields = {k: x for k, x in v.items() if not k.startswith("fx.")}
        p = E.with_params(self.rig, rig_fields)
        fx = {k[3:]: x for k, x in v.items() if k.startswith("fx.")}
        if "bristle_compliance" in fx:
            # damped bristles (sim_c's SS_FRIC_LUGRE): the contact deflects
            # while it slides too, and its damping acts on the deflection rate
            p.fric = dataclasses.replace(p.fric, law="lugre",
                                         sigma0=1.0 / fx["bristle_compliance"],
                                         sigma1=fx.get("bristle_damping", 0.0))
        if "contact_compliance" in fx:
            # the pad contact as an elasto-plastic spring and damper instead of
            # the stick switch (sim_c's SS_FRIC_ELASTOPLASTIC)
            p.fric = dataclasses.replace(p.fric, law="elastoplastic",
                                         sigma0=1.0 / fx["contact_compliance"],
                                         sigma1=fx.get("contact_damping", 0.0))
        rate = run.rate_hz
        duty = run.inputs["duty"]
        r_scale = winding_factor(run, fx, p) if "wind_tau" in fx else None
        if "deadband" in fx or "v_loss" in fx:
            mag = np.maximum(np.abs(duty) - fx.get("deadband", 0.0), 0.0)
            mag = mag * (1.0 - fx.get("v_loss", 0.0))
            if "duty_max" in fx:
                mag = _soft_ceiling(mag, fx["duty_max"])
            duty = np.sign(duty) * mag
        force = run.inputs["force_cmd"]
        # the brake and its sensor start where the run does (a recording starts
        # with the brake released), not settled at the first command
        first = run.outputs.get("force")
        start = (float(first[0]) if first is not None and np.isfinite(first[0])
                 else float(force[0]))
        if any(k.startswith("act_") for k in fx):
            force = actuator(force, rate, fx, start)
        normal = np.clip(force, 0.0, p.normal_max)
        if "pad_gain" in fx:     # scales the friction, not the force the sensor reads
            normal = np.minimum(normal * pad_factor(run, fx), p.normal_max)
        if "wear_gain" in fx:
            normal = np.minimum(normal * wear_factor(run, fx), p.normal_max)
        h_max = self.h_max
        sensed = None
        try:
            chain: RigParams | ChainParams = p
            if "hub_share" in fx:
                chain = hub_chain(p, fx["hub_share"], fx["hub_k"])
                h_max = min(h_max, HUB_STEP / math.sqrt(fx["hub_k"] / (fx["hub_share"]
                                                                       * p.J_motor)))
            elif "disc_share" in fx:
                chain = disc_chain(p, fx["disc_share"], fx["disc_k"], fx["disc_zeta"])
                h_max = min(h_max, HUB_STEP / _disc_omega(p, fx["disc_share"], fx["disc_k"]))
                sensed = 2
            every = max(1, math.ceil(1.0 / (rate * h_max) - 1e-9))
            m = Model(chain, SimSettings(h=1.0 / (rate * every)), precision="double")
            if "play" in fx:
                m.set_play(fx["play"])
            out = m.run_modified(duty, normal, every, 1.0 / rate,
                                 pos_amp=fx.get("pos_amp", 0.0),
                                 pos_phase=fx.get("pos_phase", 0.0),
                                 pos_add=fx.get("pos_add", 0.0),
                                 dir_asym=fx.get("dir_asym", 0.0),
                                 drift_rate=fx.get("drift_rate", 0.0),
                                 drift_step=fx.get("drift_step", 0.0),
                                 drift_tau=fx.get("drift_tau", 0.0),
                                 mem_tau=fx.get("mem_tau", 0.0),
                                 pos_harmonics=tuple(fx.get(k, 0.0) for k in (
                                     "pos_c2", "pos_s2", "pos_c3", "pos_s3")),
                                 pos_add2=(fx.get("pos_add_c2", 0.0), fx.get("pos_add_s2", 0.0)),
                                 reset_at=None if resets is None else resets[0],
                                 reset_state=None if resets is None else resets[1],
                                 sensed=sensed, r_scale=r_scale)
        except ParameterError as e:
            raise SimulationRefused(str(e)) from None
        # the springs' twists (the first column is not a spring) add up to the
        # motor's angle ahead of the friction body's; the encoder's is before
        # the springs beyond it
        s = out["w"].shape[1] - 1 if sensed is None else sensed
        out["theta_motor"] = out["theta"] + out["twist"][:, 1:].sum(axis=1)
        out["theta_rotor1"] = out["theta"] + out["twist"][:, s + 1:].sum(axis=1)
        out["w_rotor1"] = out["w"][:, s]
        if "pos_add" in fx:      # the run-out's force change is real: the sensor sees it
            th = out["theta"]
            ripple = (fx["pos_add"] * np.cos(th - fx.get("pos_phase", 0.0))
                      + fx.get("pos_add_c2", 0.0) * np.cos(2 * th)
                      + fx.get("pos_add_s2", 0.0) * np.sin(2 * th))
            force = np.where(force > 0, force + ripple, 0.0)
        sensed = (_second_order(force, fx.get("sens_tau", 0.0), fx["sens_zeta"], rate, start)
                  if "sens_zeta" in fx else _lag(force, fx.get("sens_tau", 0.0), rate, start))
        meas_force = _delay(sensed, fx.get("sens_delay", 0.0) * rate, start)
        # a released pad's reading is logged as 0 (the loaders' and recordings'
        # rule), whatever the sensor's filter still holds
        meas_force = np.where(run.inputs["force_cmd"] > 0, meas_force, 0.0)
        return out, meas_force


@dataclass
class RigEffect:
    """A candidate: its parameters (names "fx.*" act in RigGapModel.simulate,
    other names are RigParams fields re-fitted with it)."""

    name: str
    description: str
    extra: list[Param]
    #: a re-fit of the model's own parameters, not an effect: never named as a
    #: cause; an effect must beat it (gap.diagnose)
    refit_only: bool = False
    #: parameters that are time shifts, s (a fitted total within a few samples
    #: is a misalignment as much as a delay: gap.diagnose does not name it)
    delays: tuple[str, ...] = ()
    #: and the ranges of its other parameters that mean "no effect" (name -> (lo, hi))
    neutral: dict[str, tuple[float, float]] = field(default_factory=dict)
    #: a family's physical forms, each fitted alone (gap.Effect); a form's name
    form: str = ""
    forms: tuple["RigEffect", ...] = ()
    #: the smallest magnitudes at which it is the effect named (gap.Effect)
    requires: dict[str, float] = field(default_factory=dict)
    #: further starting points of its fit (gap.Effect)
    starts: tuple[dict[str, float], ...] = ()

    def params(self) -> list[Param]:
        return list(self.extra)

    def extend(self, model: Any) -> Any:
        return model.with_extra(self.extra, self.name)


def _family(name: str, description: str, *forms: RigEffect) -> RigEffect:
    """A candidate of several physical forms (gap.Effect.forms), its parameters
    theirs side by side (one each where forms share one)."""
    extra = list({q.name: q for f in forms for q in f.extra}.values())
    return RigEffect(name, description, extra, forms=forms)


#: Free play smaller than this is none (a third of the encoders' step): a hub
#: fitted without it is a compliant coupling, not the backlash named.
PLAY_MIN = 1e-3     # rad


#: The smallest share of rotor 1's inertia that is a brake disc on its hub
#: (the disc outweighs the hub it sits on): a light body behind a spring at
#: the pad is the contact's own compliance (friction_hysteresis), not a disc.
DISC_MIN = 0.4
#: The stiffest disc hub tried: its mode (64 Hz at a share of 0.4) near the
#: band the encoders' 10-sample speed window resolves (its first null 100 Hz).
DISC_K_MAX = 150.0   # N m/rad


#: The "parameters" pseudo-candidate's range: within this factor of the nominal.
REFIT_FACTOR = 1.3


def library(rig: RigParams | None = None) -> list[RigEffect]:
    """The candidate library: 12 effects and the re-fit of the base's fixed
    parameters that every effect must beat ("parameters", refit_only)."""
    p = rig or RigParams()
    f = p.fric
    motor_r = Param("motor_R", p.motor_R, 0.5 * p.motor_R, 2.0 * p.motor_R, "ohm")
    return [
        _family("motor_electrics", "the armature differs: its resistance and inductance "
                "(back-EMF and current dynamics), or a winding whose resistance follows its "
                "temperature",
                RigEffect("motor_electrics", "armature resistance and inductance differ",
                          [motor_r,
                           Param("motor_L", p.motor_L, 0.2 * p.motor_L, 5.0 * p.motor_L, "H")],
                          form="fixed"),
                RigEffect("motor_electrics", "a warm winding: the armature resistance (cold: "
                          "motor_R) rises with a temperature heated by the current's i^2 R",
                          [motor_r,
                           Param("fx.wind_t0", 20.0, 0.0, 150.0, "K"),
                           Param("fx.wind_tau", 100.0, 5.0, 2000.0, "s"),
                           Param("fx.wind_rise", 5.0, 0.0, 100.0, "K/W")], form="warm")),
        RigEffect("deadband_saturation", "H-bridge dead band and supply loss: a duty lost "
                  "per period, a share of the supply lost in the switches, a ceiling of "
                  "the effective duty (a supply that clamps), the source's resistance in "
                  "the armature circuit",
                  [Param("fx.deadband", 0.0, 0.0, 0.2, "duty"),
                   Param("fx.v_loss", 0.0, 0.0, 0.3, "fraction of the supply"),
                   Param("fx.duty_max", 1.0, 0.3, 1.0, "duty"),
                   Param("motor_R", p.motor_R, p.motor_R, 1.5 * p.motor_R, "ohm")]),
        RigEffect("stribeck", "the Stribeck weakening has another shape (speed scale, "
                  "exponent)", [Param("fric.w_s", f.w_s, 0.2 * f.w_s, 5.0 * f.w_s, "rad/s"),
                                Param("fric.delta", f.delta, 0.5, 2.0)]),
        _family("friction_hysteresis", "friction hysteresis and memory: an elastic "
                "(pre-sliding) contact, plastic beyond the sliding curve, whose friction "
                "remembers the slip speed; or damped bristles that deflect while sliding too",
                RigEffect("friction_hysteresis", "elasto-plastic contact with a memory of "
                          "the slip speed (lag)",
                          [Param("fx.contact_compliance", 1e-3, 5e-4, 0.5, "rad per unit mu"),
                           Param("fx.contact_damping", 0.0, 0.0, 2.0, "s/rad"),
                           Param("fx.mem_tau", 0.0, 0.0, 0.2, "s")], form="elastoplastic"),
                RigEffect("friction_hysteresis", "damped bristles (LuGre): the deflection "
                          "relaxes towards the sliding curve's, its rate damped",
                          [Param("fx.bristle_compliance", 3e-3, 3e-3, 0.5, "rad per unit mu"),
                           Param("fx.bristle_damping", 0.0, 0.0, 2.0, "s/rad")],
                          form="bristles")),
        RigEffect("direction_friction", "friction depends on the direction of slip",
                  [Param("fx.dir_asym", 0.0, -0.3, 0.3)]),
        RigEffect("position_friction", "friction and pad force vary with the angle of "
                  "rotor 1: once per revolution (an eccentric disc), and in the second and "
                  "third harmonics (a warped one)",
                  [Param("fx.pos_amp", 0.0, 0.0, 0.5),
                   Param("fx.pos_add", 0.0, 0.0, 5.0, "N"),
                   Param("fx.pos_phase", 0.0, -math.pi, math.pi, "rad")]
                  + [Param(f"fx.pos_{k}", 0.0, -0.4, 0.4) for k in ("c2", "s2", "c3", "s3")]
                  + [Param(f"fx.pos_add_{k}", 0.0, -3.0, 3.0, "N") for k in ("c2", "s2")]),
        _family("backlash", "free play in the motor coupling: shaft 1 carries no torque "
                "within the play; or a coupling hub beyond the play, its own inertia on a "
                "contact spring",
                RigEffect("backlash", "free play in shaft 1",
                          [Param("fx.play", 0.0, 0.0, 0.2, "rad")], form="shaft",
                          requires={"fx.play": PLAY_MIN}),
                RigEffect("backlash", "free play between the motor and a coupling hub (a "
                          "share of J_motor) on a contact spring, shaft 1 beyond the hub",
                          [Param("fx.play", 0.0, 0.0, 0.2, "rad"),
                           Param("fx.hub_share", 0.02, 0.005, 0.1),
                           Param("fx.hub_k", 200.0, 30.0, 1000.0, "N m/rad")], form="hub",
                          requires={"fx.play": PLAY_MIN})),
        RigEffect("disc_compliance", "the brake disc on a compliant hub: the pad acts on "
                  "a share of rotor 1's inertia beyond a spring from the encoder's hub",
                  [Param("fx.disc_share", 0.6, 0.2, 0.9),
                   Param("fx.disc_k", 60.0, 5.0, DISC_K_MAX, "N m/rad"),
                   Param("fx.disc_zeta", 0.1, 0.01, 0.5)],
                  requires={"fx.disc_share": DISC_MIN}),
        RigEffect("actuator_lag", "the brake servo lags the command and falls short of it: "
                  "a slew-rate limit, a second-order response (or, overdamped, a lag), a "
                  "dead time and a gain, from the state the run starts in",
                  [Param("fx.act_tau", 0.0, 0.0, 0.15, "s"),
                   Param("fx.act_zeta", 1.0, 0.2, 3.0),
                   Param("fx.act_slew", 0.0, 0.0, 0.05, "s/N"),
                   Param("fx.act_delay", 0.0, 0.0, 0.1, "s"),
                   Param("fx.act_gain", 1.0, 0.5, 1.2)],
                  delays=("fx.act_tau", "fx.act_delay"),
                  neutral={"fx.act_gain": (0.97, 1.03), "fx.act_slew": (0.0, 1e-3)}),
        RigEffect("sensor_delay", "the force sensor reads late: a transport delay and "
                  "a second-order filter (an anti-alias stage; overdamped, a lag)",
                  [Param("fx.sens_delay", 0.0, 0.0, 0.1, "s"),
                   Param("fx.sens_tau", 0.0, 0.0, 0.1, "s"),
                   Param("fx.sens_zeta", 1.0, 0.3, 3.0)],
                  delays=("fx.sens_delay", "fx.sens_tau")),
        _family("friction_drift", "friction drifts: over time (a trend, and a start "
                "that settles: a pad cooling or warming from where the run began), or with "
                "what slides through the contact (a pad state driven by the dissipated "
                "power or the sliding distance: fade; the distance slid: wear)",
                RigEffect("friction_drift", "friction drifts over time: a trend and a start "
                          "that settles",
                          [Param("fx.drift_rate", 0.0, -0.05, 0.05, "1/s"),
                           Param("fx.drift_step", 0.0, -0.8, 1.5),
                           Param("fx.drift_tau", 3.0, 0.3, 30.0, "s")], form="time"),
                RigEffect("friction_drift", "a pad state driven by the dissipated power or "
                          "the sliding distance (fade, wear)",
                          [Param("fx.pad_gain", 0.0, -0.8, 0.8),
                           Param("fx.pad_tau", 3.0, 0.5, 300.0, "s"),
                           Param("fx.pad_load", 1.0, 0.0, 1.0),
                           Param("fx.pad_start", 0.0, 0.0, 2.0)], form="pad",
                          starts=({"fx.pad_gain": -0.3, "fx.pad_start": 1.0},)),
                RigEffect("friction_drift", "a pad bedding in or wearing with the distance "
                          "it has slid",
                          [Param("fx.wear_gain", 0.0, -0.8, 0.8),
                           Param("fx.wear_half", 100.0, 5.0, 5000.0, "rad"),
                           Param("fx.wear_start", 0.0, 0.0, 5000.0, "rad")], form="wear")),
        RigEffect("bearing_coulomb", "bearing Coulomb losses differ",
                  [Param("tc_motor", p.tc_motor, 0.0, 20.0 * p.tc_motor, "N m"),
                   Param("tc_rotor1", p.tc_rotor1, 0.0, 50.0 * p.tc_rotor1, "N m")]),
        RigEffect("parameters", "no unmodelled effect: the chain's stiffnesses and the other "
                  "inertias (held fixed in the base fit) are off",
                  [Param(n, v, v / REFIT_FACTOR, v * REFIT_FACTOR, u) for n, v, u in (
                      ("k_shaft1", p.k_shaft1, "N m/rad"), ("k_shaft2", p.k_shaft2, "N m/rad"),
                      ("J_motor", p.J_motor, "kg m^2"), ("J_rotor2", p.J_rotor2, "kg m^2"))],
                  refit_only=True),
    ]


def check_run_length(run: GapRun) -> None:
    """ValueError when the run is shorter than the diagnosis needs (MIN_RUN_S, MIN_RUN_SAMPLES)."""
    if run.n < MIN_RUN_SAMPLES or run.n / run.rate_hz < MIN_RUN_S:
        raise ValueError(f"{run.n} samples = {run.n / run.rate_hz:g} s at {run.rate_hz:g} Hz: "
                         f"allowed at least {MIN_RUN_S:g} s ({MIN_RUN_S / SHOOT_S:g} restart "
                         f"windows of {SHOOT_S:g} s) and at least {MIN_RUN_SAMPLES} samples "
                         f"({MIN_RUN_SAMPLES // WINDOW} encoder-speed windows of {WINDOW})")


def measured_states(run: GapRun, every: int) -> tuple[np.ndarray, np.ndarray] | None:
    """Restarts every ``every`` samples from the encoders (Model.run_modified's
    resets): before sample k the state at the end of sample k - 1, from the
    angles over the speed window centred there: the motor and rotor-1 speeds
    (central differences; exactly 0 for an encoder at rest, so the stick switch
    decides), the twist between them (its mean) and the rotor-1 angle. None
    without both angles."""
    th_m, th_r = run.signals.get("theta_motor"), run.signals.get("theta_rotor1")
    if th_m is None or th_r is None or every < 1:
        return None
    k = np.arange(every, run.n, every)
    i = k - 1
    lo = np.clip(i - WINDOW // 2, 0, run.n - 1)
    hi = np.clip(i + WINDOW // 2, 0, run.n - 1)
    dt = (hi - lo) / run.rate_hz
    c = np.concatenate([[0.0], np.cumsum(th_m - th_r)])
    twist = (c[hi + 1] - c[lo]) / (hi - lo + 1)
    states = np.column_stack([(th_m[hi] - th_m[lo]) / dt, (th_r[hi] - th_r[lo]) / dt,
                              twist, th_r[i]])
    return k, states


def encoder_step(speed_sd: float, rate_hz: float) -> float:
    """The encoder step, rad, whose quantisation the declared noise of a
    speed derived by encoder_speed stands for (its inverse)."""
    return float(speed_sd * math.sqrt(6.0) * WINDOW / rate_hz)


def encoder_speed(theta: np.ndarray, step_rad: float, rate_hz: float
                  ) -> tuple[np.ndarray, float]:
    """An encoder angle's speed over the window, rad/s, and its declared noise
    sd: the quantisation (uniform +-step/2) at both ends of the window."""
    return (E.window_speed(theta, WINDOW, rate_hz),
            float(step_rad / math.sqrt(6.0) * rate_hz / WINDOW))


def run_from_virtual(name: str, run: Any, force_cmd: np.ndarray,
                     setpoint: dict[str, float] | None = None) -> GapRun:
    """A GapRun from a virtual-rig run: the commanded force is the model's input
    (what the servo was told), the sensor's reading an output."""
    reading = (np.asarray(run.force_adc, float) + 0.5) * run.force_gain
    released = np.asarray(run.servo_us) < run.servo_contact_us
    reading[released] = 0.0
    # declared noise: the encoders' (encoder_speed), the force reading's own
    # noise and resolution
    w_m, sd_m = encoder_speed(run.angle("motor"), 2 * np.pi / run.cpr_motor, run.rate_hz)
    w_r, sd_r = encoder_speed(run.angle("rotor1"), 2 * np.pi / run.cpr_rotor1, run.rate_hz)
    f_sd = math.hypot(E.reading_noise(reading, ~released), run.force_gain / math.sqrt(12.0))
    return GapRun(name, float(run.rate_hz),
                  {"duty": np.asarray(run.duty, float), "force_cmd": np.asarray(force_cmd, float)},
                  {"w_motor": w_m, "w_rotor1": w_r, "force": reading},
                  {"theta_motor": run.angle("motor"), "theta_rotor1": run.angle("rotor1")},
                  dict(setpoint or {}),
                  {"w_motor": sd_m, "w_rotor1": sd_r, "force": f_sd})


def run_from_recording(name: str, rec: Any) -> GapRun:
    """A GapRun from a rig recording of ``stickslip run``.

    Inputs: the applied duty, and the force the servo pulse of the same row
    asks for under the nominal servo map (:meth:`VirtualRig.force_for`): the
    firmware's force loop moves the pulse every step, so the pulse, not the
    schedule's set-point, is what the brake was told. Outputs: the encoder
    speeds and the force reading.

    Sample convention (firmware/control.c): at step k the firmware reads the
    encoders, then applies duty[k] and pulse[k] until step k + 1; telemetry
    row k carries the counts read at step k, i.e. the state before duty[k]
    acted. The model's row k is the state at the end of that step, so the
    counts are taken one row later (the run is one sample shorter). The force
    reading is taken as logged (on the simulated board it fits best so)."""
    from .virtual_rig import VirtualRig

    fr = E.FitRun.from_recording(name, rec)
    d = rec.data
    params = rec.header.get("params", {})
    gain = float(params.get("FORCE_GAIN", 0.05))
    servo_us = np.asarray(d["servo_us"], float)
    cmd = VirtualRig().force_for(servo_us)
    reading = np.asarray(d["force"], float) + 0.5 * gain
    released = servo_us <= float(params.get("SERVO_MIN_US", 1000))
    reading[released] = 0.0
    n = len(cmd) - 1
    th_m, th_r = fr.theta_motor[1:], fr.theta_rotor1[1:]
    w_m, sd_m = encoder_speed(th_m, 2 * np.pi / float(params.get("CPR_MOTOR", 2048)),
                              fr.rate_hz)
    w_r, sd_r = encoder_speed(th_r, 2 * np.pi / float(params.get("CPR_ROTOR", 2048)),
                              fr.rate_hz)
    reading, released = reading[:n], released[:n]
    f_sd = math.hypot(E.reading_noise(reading, ~released), gain / math.sqrt(12.0))
    return GapRun(name, fr.rate_hz, {"duty": fr.duty[:n], "force_cmd": cmd[:n]},
                  {"w_motor": w_m, "w_rotor1": w_r, "force": reading},
                  {"theta_motor": th_m, "theta_rotor1": th_r}, {},
                  {"w_motor": sd_m, "w_rotor1": sd_r, "force": f_sd})


#: How long after a force-command step its residual is summed (lag signature).
LAG_WINDOW_S = 0.5


def signatures(effect: str, run: GapRun, residual: dict[str, np.ndarray]) -> dict[str, Any]:
    """Evidence in the base model's held-out residual that fits the effect's
    mechanism (reported next to the ranking; the ranking itself is by held-out
    shrink): a once-per-revolution component for position-dependent friction,
    the time by which the measured force trails the model's after command steps
    for actuator and sensor dynamics, a trend over time for drift."""
    r = residual.get("w_rotor1")
    ok = np.isfinite(r) if r is not None else None
    if effect == "position_friction" and r is not None:
        th = run.signals["theta_rotor1"][ok]
        rr = r[ok] - r[ok].mean()
        a = 2 * np.mean(rr * np.cos(th))
        b = 2 * np.mean(rr * np.sin(th))
        amp = math.hypot(a, b)
        return {"once_per_rev_amplitude_rad_s": amp,
                "relative_to_residual_rms": amp / (float(np.std(rr)) or 1.0)}
    if effect in ("actuator_lag", "sensor_delay"):
        # the force residual's area after each command step, per unit step: the
        # time by which the measured force trails the model's (a first-order lag
        # leaves tau, a delay d, a rate limit step / (2 rate); 0 for no lag)
        # (steps only: a command that changes again within the window is left out,
        # and a release: a released pad's reading is logged as 0, it shows no lag)
        f = residual["force"]
        cmd = run.inputs["force_cmd"]
        c = np.diff(cmd)
        w = int(LAG_WINDOW_S * run.rate_hz)
        changes = np.flatnonzero(c)
        gaps = np.diff(np.append(changes, len(c)))
        steps = changes[(gaps >= w) & (cmd[changes + 1] > 0)]
        if not len(steps):
            return {"force_command_steps": 0}
        area = sum(-c[i] * float(np.nansum(f[i + 1:i + 1 + w])) for i in steps)
        return {"force_lag_s": area / float(np.sum(c[steps] ** 2)) / run.rate_hz,
                "force_command_steps": int(len(steps))}
    if effect == "friction_drift" and r is not None:
        n = int(run.rate_hz)
        rms = [float(np.sqrt(np.nanmean(r[i:i + n] ** 2))) for i in range(0, len(r) - n, n)]
        if len(rms) >= 3:
            from scipy.stats import spearmanr

            rho = spearmanr(np.arange(len(rms)), rms)
            return {"residual_rms_trend_rho": float(rho.statistic), "p": float(rho.pvalue)}
    return {}


__all__ = ["BASE_FIT", "MIN_RUN_S", "MIN_RUN_SAMPLES", "OUTPUTS", "RigEffect", "RigGapModel",
           "check_run_length", "encoder_speed", "encoder_step", "library", "measured_states",
           "run_from_recording", "run_from_virtual", "signatures"]

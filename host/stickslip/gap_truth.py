"""A second truth source for the gap diagnosis: the rig simulated from scratch.

The blind validation of :mod:`stickslip.gap_blind` draws its truth from the
virtual rig (hil/plant on top of sim_c), written by the same hands as the
diagnosis' base model and candidates. This module is an independent
simulator of the rig (numpy/scipy only; it shares no code with sim_c,
hil/plant, :mod:`stickslip.virtual_rig` or :mod:`stickslip.gap_rig`): its own
fixed-step integrator, its own stick/slip switch, its own effect models (each
in forms that differ from the candidates' parametrisation), its own sensors,
and its output is what a user's data would be: CSV files plus a channel map
read through :mod:`stickslip.gap_io` (:func:`write_case`, :func:`load_case`).
It reads the nominal parameter values from :class:`stickslip.params.RigParams`
(the C defaults) and nothing else of the package.

Physics (SI units, angles in rad, forward = positive duty)
-----------------------------------------------------------
* Motor electrics: ``L di/dt = V - R i - Ke w_motor``, ``V = duty v_supply``;
  torque ``Kt i`` on the motor inertia. ``Kt`` follows ``Ke`` (one constant in
  SI; the diagnosis fits them as one, ``motor_Ke``).
* Chain: ``J_motor -(k_shaft1, c_shaft1)- J_rotor2 -(k_shaft2, c_shaft2)-
  J_rotor1``; bearing viscous ``b_*`` and Coulomb ``tc_*`` on each inertia.
  The motor's and rotor 2's Coulomb losses are ``tc sign(w)`` made linear
  within |w| < W_EPS = 0.01 rad/s (they never rest long); rotor 1's Coulomb loss
  belongs to its stick switch (it is dry friction on the same body as the pad).
* Pad on rotor 1: slipping, ``(r_brake N mu_k(|w|) + tc_rotor1) sign(w) +
  r_brake N mu_v w`` with the Stribeck curve ``mu_k(a) = mu_c + (mu_s - mu_c)
  exp(-(a / w_s)^delta)``; stuck, the reaction that holds rotor 1, up to
  ``r_brake N mu_s + tc_rotor1`` (the conventions of sim_c/ss_friction.c and
  ss_model.c: same sign, same Stribeck form, the rotor-1 bearing's Coulomb loss
  inside the static and kinetic limits; here the curve is evaluated exactly,
  sim_c tabulates it in chords of 1.5 rad/s).
* Integrator: classical RK4 at H = 1e-4 s (ten steps per sample), the pad's
  mode fixed within a step. Stick/slip switch located inside the step: a
  slipping step whose rotor-1 speed changes sign is redone up to the zero
  crossing (linear interpolation of the speed), the speed set exactly to 0,
  and the rest of the step is stuck when the torque on rotor 1 is within the
  static limit (else it slips on in that torque's direction); a stuck step at
  whose end the torque exceeds the limit is redone up to the crossing of the
  limit and slips from there. While stuck the rotor-1 speed is exactly 0.0 and
  its angle exactly constant (the stuck derivative is zero), so stick is held,
  never chattered.

Sensors and sample alignment (the convention followed here)
-----------------------------------------------------------
* Sample k (1 kHz) holds the inputs ``duty[k]`` (q15 as the firmware applies
  it: round(32767 d) / 32767) and ``force_cmd[k]`` over [k, k + 1) ms; row k's
  outputs are taken at the END of that interval (after duty[k] has acted for a
  full period). This is the diagnosis' base model's convention
  (``Model.run_modified``: the state after each sample's ``every`` steps) and
  the virtual rig's (hil plant_host_run: one row per sample after its steps,
  counts and force reading of the last plant step), so a no-effect case is
  aligned with the base model (checked against sim_c in
  tests/host/test_gap_truth.py).
  NOTE: the real firmware logs otherwise. firmware/control.c control_step reads
  the encoders at the start of tick k, then samples the ADC (force_sample
  returns the conversion started at tick k - 1, sampled ~12 us after it), then
  applies duty[k]; telemetry_step sends them in one frame. So in a recording of
  the real rig, row k's counts are the state at t_k (before duty[k]) and its
  force reading ~t_{k-1}: one sample late against this convention (what
  ``kind = "shifted"`` with shift +1 generates), and gap_rig.run_from_recording
  takes them as they are.
* Encoders: quadrature, CPR = 2048 counts/rev (x4, the firmware's CPR_MOTOR and
  CPR_ROTOR defaults and the plant's), count = floor(theta CPR / 2 pi), zero at
  the start of each run; on the motor and on rotor 1. The map reads a count
  as the middle of its step (offset 0.5), resolution one count.
* Force: a load cell behind a 10-bit ADC at FORCE_GAIN = 0.05 N/count, offset 0
  (the firmware's defaults): count = clip(floor((F + n) / 0.05), 0, 1023) with
  white noise n (sd ``force_noise_sd`` N, per case) on the true pad force F
  (through the sensor's dynamics when that is the effect); the logged reading
  is (count + 0.5) * 0.05 N (the middle of the step, as run_from_recording and
  run_from_virtual read the ADC), exactly 0 while the pad is released (command
  0). The map declares noise_sd and resolution 0.05 N: sd^2 = noise^2 +
  0.05^2 / 12, what the reading's error is.
* Inputs logged: the applied duty and the commanded pad force (N).

Runs and cases
--------------
A case is five runs of three 2 s segments (:func:`setpoints`: duty 0.25..0.8
at 1..12 N alternating with stick-slip segments at duty 0.25..0.4, 8..14 N),
each run from rest, recorded one after the other on the same rig (slow states
of an effect, a pad's temperature or wear, carry over, with PAUSE_S of rest
between runs). The true rig is the nominal with the base fit's parameters
(motor_Ke with Kt, J_rotor1, fric.mu_s, fric.mu_c) scaled by U(1 -+ 0.15); the
load cell's noise is U(0.12, 0.25) N; everything is drawn from the case's seed
(a case and its "none" twin of the same seed share rig, set-points and noise).

:func:`cases` lists the 38 specs: 25 "effect" (:data:`FORMS`: two forms of
each of the eight effects the blind set covers, three of friction_hysteresis,
plus one of motor_electrics and two of disc_compliance, each at a clear
magnitude, five of them again near the visible limit), 3
"none", 3 "outside" (no candidate covers them: a coupling inertia inside shaft
2, a gear-mesh ripple, a stiffening shaft), 4 "param" (a
shaft stiffness or an inertia the base fit does not re-fit, 5..15 % off) and 3
"shifted" (no effect, outputs logged 1 or 2 samples late or early);
``cases(short=True)`` 10 of them spanning the kinds. direction_friction has no
form: the runs drive forward, and rotor 1 reverses only in brief back-swings
after a force step down (0.04 % of the samples of no-effect runs).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np
from scipy.linalg import expm

from .params import RigParams

RATE = 1000.0                 # samples per second
SUB = 10                      # integrator steps per sample
H = 1.0 / (RATE * SUB)        # 1e-4 s
CPR = 2048
FORCE_GAIN = 0.05             # N per ADC count
ADC_MAX = 1023
W_EPS = 0.01                  # rad/s: motor and rotor-2 Coulomb losses linear within it
PERTURB = 0.15
BASE_FIT = ("motor_Ke", "J_rotor1", "fric.mu_s", "fric.mu_c")
SEGMENT_S = 2.0
SEGMENTS = 3
COAST_S = 1.0                 # a run ends coasting: duty 0, brake released
N_RUNS = 5
PAUSE_S = 5.0                 # rest between the runs of a case (slow states cool)
EXTRA = 2                     # samples simulated before/after a run for shifted logs
TWO_PI = 2.0 * math.pi
#: parameters (RigParams fields) the simulator reads; fric.* from RigParams.fric
FIELDS = ("motor_R", "motor_L", "motor_Ke", "motor_Kt", "v_supply", "J_motor", "J_rotor2",
          "J_rotor1", "k_shaft1", "c_shaft1", "k_shaft2", "c_shaft2", "b_motor", "b_rotor2",
          "b_rotor1", "tc_motor", "tc_rotor2", "tc_rotor1", "r_brake", "normal_max")
FRIC_FIELDS = ("mu_s", "mu_c", "w_s", "delta", "mu_v")


def nominal() -> dict[str, float]:
    """The nominal rig as plain floats (RigParams' C defaults; friction as fric.*)."""
    rp = RigParams()
    p = {n: float(getattr(rp, n)) for n in FIELDS}
    p.update({f"fric.{n}": float(getattr(rp.fric, n)) for n in FRIC_FIELDS})
    return p


# ---- effect forms ----------------------------------------------------------------------


@dataclass(frozen=True)
class Form:
    """An effect form: the candidate that should name it (None: none should),
    its magnitude parameters ``name -> (weak, strong)`` (a case's level 0..1
    interpolates; every one 0 is no effect) and its shape parameters
    ``name -> (lo, hi)`` (drawn uniformly)."""

    effect: str
    name: str
    expected: str | None
    description: str
    magnitude: dict[str, tuple[float, float]]
    shape: dict[str, tuple[float, float]] = field(default_factory=dict)

    @property
    def key(self) -> str:
        return f"{self.effect}/{self.name}"

    def zero(self) -> dict[str, float]:
        """The form at zero magnitude (its shape at the middle of its ranges)."""
        v = {n: 0.0 for n in self.magnitude}
        v.update({n: 0.5 * (lo + hi) for n, (lo, hi) in self.shape.items()})
        return v

    def draw(self, g: np.random.Generator, level: float) -> dict[str, float]:
        v = {n: float(w + level * (s - w)) for n, (w, s) in self.magnitude.items()}
        v.update({n: float(g.uniform(lo, hi)) for n, (lo, hi) in self.shape.items()})
        return v


_PI = math.pi
FORMS: dict[str, Form] = {f.key: f for f in [
    Form("actuator_lag", "servo2", "actuator_lag",
         "second-order brake servo from the released state: N'' = (F_cmd - N) / t_n^2 - "
         "2 zeta N' / t_n, the pad force N = max(N, 0)",
         {"t_n": (0.012, 0.06)}, {"zeta": (0.35, 0.8)}),
    Form("actuator_lag", "rate_deadtime", "actuator_lag",
         "brake servo with dead time and a slew limit: N moves towards the command of "
         "dead_s ago at 1 / slowness N/s",
         {"slowness": (0.006, 0.04), "dead_s": (0.004, 0.03)}),
    Form("sensor_delay", "delay_boxcar", "sensor_delay",
         "force reading late by a transport delay and averaged over a boxcar window",
         {"delay_s": (0.008, 0.05), "boxcar_s": (0.002, 0.02)}),
    Form("sensor_delay", "antialias2", "sensor_delay",
         "second-order anti-alias low-pass on the force reading (corner 1 / (2 pi t_f))",
         {"t_f": (0.006, 0.04)}, {"zeta": (0.5, 0.9)}),
    Form("position_friction", "harmonics", "position_friction",
         "warped disc: friction x (1 + a2 cos(2 th - p2) + a3 cos(3 th - p3)) of the "
         "rotor-1 angle", {"a2": (0.05, 0.3), "a3": (0.03, 0.2)},
         {"p2": (-_PI, _PI), "p3": (-_PI, _PI)}),
    Form("position_friction", "eccentric", "position_friction",
         "eccentric, wobbling disc: pad radius r (1 + ecc cos(th - p1)), normal force "
         "N (1 + wob2 cos(2 th - p2)) (the load cell sees it)",
         {"ecc": (0.04, 0.14), "wob2": (0.03, 0.15)}, {"p1": (-_PI, _PI), "p2": (-_PI, _PI)}),
    Form("backlash", "hub", "backlash",
         "free play between the motor and the coupling hub (inertia j_hub, taken from "
         "J_motor), a one-sided contact spring k_c with damping zeta_c beyond it",
         {"play": (0.004, 0.05)}, {"j_hub": (5e-4, 1.5e-3), "k_c": (150.0, 400.0),
                                     "zeta_c": (0.1, 0.3)}),
    Form("backlash", "impact", "backlash",
         "free play at the rotor-2 end of shaft 1 (a loose key; end hub j_end taken from "
         "J_rotor2) with a Hertzian impact k_h pen^1.5 (1 + 3 (1 - e^2) / 4 pen')",
         {"play": (0.006, 0.06)}, {"j_end": (3e-4, 8e-4), "k_h": (1500.0, 5000.0),
                                     "restitution": (0.3, 0.7)}),
    Form("friction_drift", "thermal_fade", "friction_drift",
         "pad fade: a thermal state heated by the pad's friction power (heat capacity "
         "c_heat J/K, loss g_cool W/K to ambient), friction x (1 - fade dT^2 / (dT^2 + "
         "t_fade^2)); the first run starts dt0 K warm",
         {"fade": (0.15, 0.6)}, {"c_heat": (0.15, 0.4), "g_cool": (0.03, 0.08),
                                  "t_fade": (5.0, 10.0), "dt0": (10.0, 30.0)}),
    Form("friction_drift", "wear", "friction_drift",
         "pad wear / bedding-in: friction x (1 + gain (1 - exp(-s / s0))) of the sliding "
         "distance s (rad of rotor 1, over the runs in order); gain's sign random",
         {"gain": (0.12, 0.5)}, {"s0": (40.0, 150.0), "sign": (-1.0, 1.0)}),
    Form("friction_hysteresis", "dahl", "friction_hysteresis",
         "Dahl bristle friction instead of the stick switch: mu' = w / comp "
         "sgn(q) |q|^alpha, q = 1 - mu sgn(w) / mu_k(|w|) (pre-sliding compliance comp, "
         "rad per unit mu)", {"comp": (0.04, 0.4)}, {"alpha": (1.5, 2.5)}),
    Form("friction_hysteresis", "damped_bristles", "friction_hysteresis",
         "damped bristles: the Dahl contact with the bristles' damping in the friction, "
         "mu + damp mu' (mu' as in the Dahl form; damp in s)",
         {"comp": (0.02, 0.15), "damp": (0.02, 0.12)}, {"alpha": (1.3, 2.5)}),
    Form("friction_hysteresis", "rate_state", "friction_hysteresis",
         "rate-and-state memory: mu = mu_c + (mu_s - mu_c) phi, phi relaxing to the "
         "Stribeck weakening over the slip distance d_c while slipping, healing to 1 "
         "with t_heal while stuck (the static limit too)",
         {"d_c": (0.2, 1.5), "t_heal": (0.05, 0.5)}),
    Form("deadband_saturation", "knee_sat", "deadband_saturation",
         "H-bridge dead band with a smooth knee (softplus of width knee) and a soft "
         "ceiling of the effective duty at 1 / q_sat (p-norm, p = 6)",
         {"deadband": (0.02, 0.1), "q_sat": (0.9, 1.6)}, {"knee": (0.005, 0.03)}),
    Form("deadband_saturation", "sag_clamp", "deadband_saturation",
         "supply sag with the current (source resistance r_src) and a soft clamp of "
         "the terminal voltage at 1 / q_clamp V",
         {"r_src": (0.2, 1.0), "q_clamp": (1 / 11.0, 1 / 6.5)}),
    Form("bearing_coulomb", "load_drag", "bearing_coulomb",
         "larger bearing Coulomb losses, the motor's growing with the torque it "
         "transmits (gear mesh: tc_motor + dtc_m + lam |T_shaft1|), rotor 1's + dtc_r1",
         {"dtc_m": (0.03, 0.15), "lam": (0.02, 0.1), "dtc_r1": (0.004, 0.03)}),
    Form("bearing_coulomb", "speed_drag", "bearing_coulomb",
         "larger bearing Coulomb losses with a speed-dependent drag (seals): motor and "
         "rotor 2 (tc + dtc) (1 + s_drag sqrt(|w| / 10)), rotor 1 + dtc_r1",
         {"dtc_m": (0.03, 0.12), "dtc_2": (0.002, 0.015), "s_drag": (0.1, 0.8),
          "dtc_r1": (0.004, 0.03)}),
    Form("motor_electrics", "winding_heat", "motor_electrics",
         "armature resistance of a warm winding, R (1 + alpha_cu dTw), dTw heated by i^2 R "
         "(c_w J/K, g_w W/K), the first run starting dtw0 K warm",
         {"dtw0": (30.0, 100.0), "alpha_cu": (0.0039, 0.0039)},
         {"c_w": (5.0, 15.0), "g_w": (0.05, 0.2)}),
    Form("disc_compliance", "hub", "disc_compliance",
         "the brake disc on a compliant hub: rotor 1 = hub (share hub_share of J_rotor1, "
         "the encoder) + disc (the pad) joined by 1 / comp N m/rad, damping ratio zeta_d",
         {"comp": (0.015, 0.08)}, {"hub_share": (0.2, 0.4), "zeta_d": (0.03, 0.1)}),
    Form("disc_compliance", "bush", "disc_compliance",
         "the disc on an elastomer bush: hub and disc joined by a spring that stiffens "
         "with the twist d, (d / comp) (1 + hard (d / 0.01 rad)^2), better damped",
         {"comp": (0.03, 0.15)}, {"hub_share": (0.3, 0.5), "zeta_d": (0.08, 0.2),
                                  "hard": (0.5, 2.0)}),
    # outside the library: no candidate covers these
    Form("outside", "coupling_inertia", None,
         "a coupling inertia j_c inside shaft 2 (at frac of its length; the two parts "
         "in series are shaft 2)", {"j_c": (1e-3, 4e-3)}, {"frac": (0.3, 0.7)}),
    Form("outside", "gear_ripple", None,
         "gear-mesh ripple: a torque amp sin(z theta_motor + p) on the motor (z lobes per "
         "output revolution; a motor-side cogging reflected through the gearbox is far "
         "above the chain's modes and filtered out)",
         {"amp": (0.05, 0.2)}, {"z": (3.0, 8.0), "p": (-_PI, _PI)}),
    Form("outside", "stiffening_shaft", None,
         "shaft 2 stiffening with its twist: k_shaft2 phi (1 + hard (phi / 0.1 rad)^2)",
         {"hard": (0.15, 0.8)}),
]}
# z of the gear is an integer number of teeth (drawn, then rounded)
_INTEGER_SHAPES = {("outside/gear_ripple", "z")}


# ---- the simulator ---------------------------------------------------------------------


def _zoh_second_order(t_n: float, zeta: float, h: float) -> tuple[tuple[float, ...], ...]:
    """Exact step of y'' = (u - y) / t_n^2 - 2 zeta y' / t_n over h (u held):
    ((a11, a12, g1), (a21, a22, g2)) for (y, y') <- A (y, y') + g u."""
    a = np.array([[0.0, 1.0, 0.0], [-1.0 / t_n ** 2, -2.0 * zeta / t_n, 1.0 / t_n ** 2],
                  [0.0, 0.0, 0.0]])
    m = expm(a * h)
    return (tuple(float(v) for v in m[0]), tuple(float(v) for v in m[1]))


class Plant:
    """The rig with (at most) one effect form, stepped from rest run by run.

    ``p``: parameters as from :func:`nominal`; ``form``: a FORMS key or None;
    ``fx``: the form's parameters. Slow states (pad temperature, wear, winding
    temperature) persist across :meth:`run` calls; :meth:`pause` cools them."""

    def __init__(self, p: dict[str, float], form: str | None = None,
                 fx: dict[str, float] | None = None) -> None:
        self.p = dict(p)
        self.form = form
        self.fx = dict(fx or {})
        if form is not None and form not in FORMS:
            raise ValueError(f"form {form!r}: allowed {', '.join(FORMS)}")
        f = self.fx
        # slow states
        self.temp = f.get("dt0", 0.0) if form == "friction_drift/thermal_fade" else 0.0
        self.slid = 0.0
        self.wtemp = f.get("dtw0", 0.0) if form == "motor_electrics/winding_heat" else 0.0
        self._build()

    # -- slow states between runs
    def pause(self, seconds: float) -> None:
        f = self.fx
        if self.form == "friction_drift/thermal_fade":
            self.temp *= math.exp(-f["g_cool"] / f["c_heat"] * seconds)
        if self.form == "motor_electrics/winding_heat":
            self.wtemp *= math.exp(-f["g_w"] / f["c_w"] * seconds)

    def _build(self) -> None:
        p, f, form = self.p, self.fx, self.form
        R, L, Ke, Kt, Vs = (p["motor_R"], p["motor_L"], p["motor_Ke"], p["motor_Kt"],
                            p["v_supply"])
        Jm, J2, J1 = p["J_motor"], p["J_rotor2"], p["J_rotor1"]
        k1, c1, k2, c2 = p["k_shaft1"], p["c_shaft1"], p["k_shaft2"], p["c_shaft2"]
        bm, b2, b1 = p["b_motor"], p["b_rotor2"], p["b_rotor1"]
        tcm, tc2, tc1 = p["tc_motor"], p["tc_rotor2"], p["tc_rotor1"]
        r = p["r_brake"]
        mus, muc, ws, dl, muv = (p["fric.mu_s"], p["fric.mu_c"], p["fric.w_s"],
                                 p["fric.delta"], p["fric.mu_v"])
        dmu = mus - muc
        inv_L = 1.0 / L
        weps = W_EPS

        # ---- variations by form (defaults: the plain rig)
        struct = "plain"
        dahl = rate_state = False
        # (at zero magnitude each is the plain rig)
        if form == "backlash/hub" and f["play"] > 0:
            struct = "hub"
        elif form == "backlash/impact" and f["play"] > 0:
            struct = "impact"
        elif form == "outside/coupling_inertia" and f["j_c"] > 0:
            struct = "coupling"
        elif form in ("disc_compliance/hub", "disc_compliance/bush") and f["comp"] > 0:
            struct = "disc"
        elif form in ("friction_hysteresis/dahl", "friction_hysteresis/damped_bristles") \
                and f["comp"] > 0:
            dahl = True
        elif form == "friction_hysteresis/rate_state" and f["d_c"] > 0:
            rate_state = True

        # bearing losses
        dtcm = dtc2 = dtc1 = lam = s_drag = 0.0
        if form in ("bearing_coulomb/load_drag", "bearing_coulomb/speed_drag"):
            dtcm, dtc1 = f["dtc_m"], f["dtc_r1"]
            lam = f.get("lam", 0.0)
            dtc2 = f.get("dtc_2", 0.0)
            s_drag = f.get("s_drag", 0.0)
        tcm_t, tc2_t, tc1_t = tcm + dtcm, tc2 + dtc2, tc1 + dtc1
        sq_ref = 1.0 / 10.0

        def coul(tc: float, w: float) -> float:
            if w > weps:
                return tc
            if w < -weps:
                return -tc
            return tc * w / weps

        if s_drag > 0.0:
            def mloss(w: float, ts: float) -> float:
                return coul(tcm_t, w) * (1.0 + s_drag * math.sqrt(abs(w) * sq_ref))

            def loss2(w: float) -> float:
                return coul(tc2_t, w) * (1.0 + s_drag * math.sqrt(abs(w) * sq_ref))
        else:
            def mloss(w: float, ts: float) -> float:
                return coul(tcm_t + lam * abs(ts), w)

            def loss2(w: float) -> float:
                return coul(tc2_t, w)

        # motor: voltage (bridge effects), cogging, winding resistance
        plant = self
        knee_sat = form == "deadband_saturation/knee_sat"
        sag = form == "deadband_saturation/sag_clamp"
        heat_w = form == "motor_electrics/winding_heat" and f["alpha_cu"] > 0
        P_SAT = 6.0

        def duty_eff(u: float) -> float:
            """The bridge's effective duty (knee_sat), per sample."""
            if not knee_sat:
                return u
            a = abs(u)
            kn, d0, q = f["knee"], f["deadband"], f["q_sat"]
            if d0 > 0:
                z = (a - d0) / kn
                a = kn * (z + math.log1p(math.exp(-z)) if z > 0 else math.log1p(math.exp(z)))
            if q > 0:
                a = a / (1.0 + (a * q) ** P_SAT) ** (1.0 / P_SAT)
            return a if u >= 0 else -a

        self._duty_eff = duty_eff
        r_src = f.get("r_src", 0.0) if sag else 0.0
        q_cl = f.get("q_clamp", 0.0) if sag else 0.0
        alpha_cu = f.get("alpha_cu", 0.0)

        if sag or heat_w:
            def volt(u: float, i: float) -> float:
                if sag:
                    v = u * max(Vs - r_src * abs(i), 0.0)
                    if q_cl > 0:
                        v = v / (1.0 + (abs(v) * q_cl) ** P_SAT) ** (1.0 / P_SAT)
                else:
                    v = u * Vs
                if heat_w:
                    v -= R * alpha_cu * plant.wtemp * i     # the winding's extra resistance
                return v
        else:
            volt = None

        cog_on = form == "outside/gear_ripple" and f["amp"] > 0
        c_amp, c_z, c_p = (f["amp"], float(round(f["z"])), f["p"]) if cog_on else (0, 0, 0)

        # shaft 2: linear or stiffening
        hard = f.get("hard", 0.0) if form == "outside/stiffening_shaft" else 0.0

        # pad: effective r N (position effects) and the kinetic curve
        harm = form == "position_friction/harmonics"
        ecc = form == "position_friction/eccentric"
        if harm:
            a2, a3, p2, p3 = f["a2"], f["a3"], f["p2"], f["p3"]

            def rn_of(th: float, N: float, sc: float) -> float:
                return r * N * sc * (1.0 + a2 * math.cos(2.0 * th - p2)
                                     + a3 * math.cos(3.0 * th - p3))
        elif ecc:
            e1, wb, q1, q2 = f["ecc"], f["wob2"], f["p1"], f["p2"]

            def rn_of(th: float, N: float, sc: float) -> float:
                return (r * (1.0 + e1 * math.cos(th - q1)) * N * sc
                        * (1.0 + wb * math.cos(2.0 * th - q2)))
        else:
            rn_of = None

        def n_eff(th: float, N: float) -> float:
            """The normal force on the disc (what the load cell sees)."""
            if ecc:
                return N * (1.0 + wb * math.cos(2.0 * th - q2))
            return N

        self._n_eff = n_eff
        if dl == 1.0:
            inv_ws = 1.0 / ws

            def mu_k(a: float) -> float:
                return muc + dmu * math.exp(-a * inv_ws)
        else:
            def mu_k(a: float) -> float:
                return muc + dmu * math.exp(-((a / ws) ** dl))
        self._mu_k = mu_k

        # Dahl and rate-and-state parameters
        d_sig = 1.0 / f["comp"] if dahl else 0.0
        d_alpha = f.get("alpha", 1.0)
        d_damp = f.get("damp", 0.0)
        rs_dc = f.get("d_c", 1.0)
        rs_th = max(f.get("t_heal", 0.0), 1e-6)

        # structure-specific inertias and elements
        if struct == "hub":
            Jh = f["j_hub"]
            Jm_e = Jm - Jh
            bh = 0.5 * f["play"]
            kc = f["k_c"]
            cc = 2.0 * f["zeta_c"] * math.sqrt(kc * Jh)
            iJh = 1.0 / Jh
        else:
            Jm_e = Jm
        if struct == "impact":
            Je = f["j_end"]
            J2_e = J2 - Je
            be = 0.5 * f["play"]
            kh = f["k_h"]
            chi = 0.75 * (1.0 - f["restitution"] ** 2)   # per rad/s of penetration rate
            iJe = 1.0 / Je
        else:
            J2_e = J2
        if struct == "coupling":
            fr = f["frac"]
            Jc = f["j_c"]
            ka, kb = k2 / fr, k2 / (1.0 - fr)
            ca, cb = c2 / fr, c2 / (1.0 - fr)
            iJc = 1.0 / Jc
        if struct == "disc":
            Jhub = f["hub_share"] * J1
            Jd = J1 - Jhub
            kd = 1.0 / f["comp"]
            cd = 2.0 * f["zeta_d"] * math.sqrt(kd * Jhub * Jd / J1)
            iJhub, iJd = 1.0 / Jhub, 1.0 / Jd
            hard_d = f.get("hard", 0.0)

        def disc_spring(d: float) -> float:
            if hard_d > 0.0:
                s = d * 100.0
                return kd * d * (1.0 + hard_d * s * s)
            return kd * d
        iJm, iJ2, iJ1 = 1.0 / Jm_e, 1.0 / J2_e, 1.0 / J1

        # state layout: thm th2 th1 wm w2 w1 i [+ two of an extra body | one friction state]
        # pad body (angle, speed index) and its dry bearing (in the switch)
        if struct == "disc":
            ip_th, ip_w, tc_pad = 7, 8, 0.0
        else:
            ip_th, ip_w, tc_pad = 2, 5, tc1_t
        self.ip_th, self.ip_w, self.tc_pad = ip_th, ip_w, tc_pad
        self.nx = 7 + {"plain": 0, "hub": 2, "impact": 2, "coupling": 2, "disc": 2}[struct] \
            + (1 if dahl or rate_state else 0)
        self.dahl, self.rate_state, self.struct = dahl, rate_state, struct

        def spring2(d: float) -> float:
            if hard > 0.0:
                s = d * 10.0
                return k2 * d * (1.0 + hard * s * s)
            return k2 * d

        def pad_torque(w: float, th: float, N: float, sc: float, mode: int,
                       x: list[float]) -> float:
            """The pad's (and the pad body's dry bearing's) torque while slipping."""
            rn = rn_of(th, N, sc) if rn_of is not None else r * N * sc
            a = w if w > 0 else -w
            mk = muc + dmu * x[7] if rate_state else mu_k(a)
            return mode * (rn * mk + tc_pad) + rn * muv * w

        def rhs(x: list[float], mode: int, u: float, N: float, sc: float) -> list[float]:
            thm, th2, th1, wm, w2, w1, i = x[0], x[1], x[2], x[3], x[4], x[5], x[6]
            V = u * Vs if volt is None else volt(u, i)
            di = (V - R * i - Ke * wm) * inv_L
            tm = Kt * i
            if cog_on:
                tm += c_amp * math.sin(c_z * thm + c_p)
            out = [wm, w2, w1, 0.0, 0.0, 0.0, di]
            if struct == "plain":
                ts1 = k1 * (thm - th2) + c1 * (wm - w2)
                ts2 = spring2(th2 - th1) + c2 * (w2 - w1)
                out[3] = (tm - ts1 - bm * wm - mloss(wm, ts1)) * iJm
                out[4] = (ts1 - ts2 - b2 * w2 - loss2(w2)) * iJ2
                t_on1 = ts2 - b1 * w1
            elif struct == "hub":
                thh, wh = x[7], x[8]
                dd = thm - thh
                vv = wm - wh
                if dd > bh:
                    tcon = kc * (dd - bh) + cc * vv
                    tcon = tcon if tcon > 0.0 else 0.0
                elif dd < -bh:
                    tcon = kc * (dd + bh) + cc * vv
                    tcon = tcon if tcon < 0.0 else 0.0
                else:
                    tcon = 0.0
                ts1 = k1 * (thh - th2) + c1 * (wh - w2)
                ts2 = k2 * (th2 - th1) + c2 * (w2 - w1)
                out[3] = (tm - tcon - bm * wm - mloss(wm, tcon)) * iJm
                out[4] = (ts1 - ts2 - b2 * w2 - loss2(w2)) * iJ2
                out.append(wh)
                out.append((tcon - ts1) * iJh)
                t_on1 = ts2 - b1 * w1
            elif struct == "impact":
                the, we = x[7], x[8]
                ts1 = k1 * (thm - the) + c1 * (wm - we)
                dd = the - th2
                vv = we - w2
                if dd > be:
                    pen = dd - be
                    tcon = kh * pen * math.sqrt(pen) * (1.0 + chi * vv)
                    tcon = tcon if tcon > 0.0 else 0.0
                elif dd < -be:
                    pen = -dd - be
                    tcon = -kh * pen * math.sqrt(pen) * (1.0 - chi * vv)
                    tcon = tcon if tcon < 0.0 else 0.0
                else:
                    tcon = 0.0
                ts2 = k2 * (th2 - th1) + c2 * (w2 - w1)
                out[3] = (tm - ts1 - bm * wm - mloss(wm, ts1)) * iJm
                out[4] = (tcon - ts2 - b2 * w2 - loss2(w2)) * iJ2
                out.append(we)
                out.append((ts1 - tcon) * iJe)
                t_on1 = ts2 - b1 * w1
            elif struct == "coupling":
                thc, wc = x[7], x[8]
                ts1 = k1 * (thm - th2) + c1 * (wm - w2)
                tsa = ka * (th2 - thc) + ca * (w2 - wc)
                tsb = kb * (thc - th1) + cb * (wc - w1)
                out[3] = (tm - ts1 - bm * wm - mloss(wm, ts1)) * iJm
                out[4] = (ts1 - tsa - b2 * w2 - loss2(w2)) * iJ2
                out.append(wc)
                out.append((tsa - tsb) * iJc)
                t_on1 = tsb - b1 * w1
            else:  # disc: rotor 1's hub carries the encoder and the bearing, the disc the pad
                thd, wd = x[7], x[8]
                ts1 = k1 * (thm - th2) + c1 * (wm - w2)
                ts2 = k2 * (th2 - th1) + c2 * (w2 - w1)
                td = disc_spring(th1 - thd) + cd * (w1 - wd)
                out[3] = (tm - ts1 - bm * wm - mloss(wm, ts1)) * iJm
                out[4] = (ts1 - ts2 - b2 * w2 - loss2(w2)) * iJ2
                out[5] = (ts2 - td - b1 * w1 - coul(tc1_t, w1)) * iJhub
                out.append(0.0 if mode == 0 else wd)
                if mode == 0:
                    out.append(0.0)
                else:
                    out.append((td - pad_torque(wd, thd, N, sc, mode, x)) * iJd)
                return out
            # rotor 1 carries the pad
            if dahl:
                z = x[7]
                rn = rn_of(th1, N, sc) if rn_of is not None else r * N * sc
                dz = 0.0
                if w1 != 0.0:
                    a = w1 if w1 > 0 else -w1
                    q = 1.0 - (z if w1 > 0 else -z) / mu_k(a)
                    dz = w1 * d_sig * (q ** d_alpha if q >= 0 else -((-q) ** d_alpha))
                out[5] = (t_on1 - rn * (z + d_damp * dz + muv * w1) - coul(tc1_t, w1)) * iJ1
                out.append(dz)
                return out
            if mode == 0:
                out[2] = 0.0
                out[5] = 0.0
            else:
                out[5] = (t_on1 - pad_torque(w1, th1, N, sc, mode, x)) * iJ1
            if rate_state:
                ph = x[7]
                if mode == 0:
                    out.append((1.0 - ph) / rs_th)
                else:
                    a = w1 if w1 > 0 else -w1
                    ss = math.exp(-a / ws) if dl == 1.0 else math.exp(-((a / ws) ** dl))
                    out.append((ss - ph) * a / rs_dc)
            return out

        def t_ext(x: list[float]) -> float:
            """Torque on the pad body from everything but the pad and its dry bearing."""
            if struct == "disc":
                return disc_spring(x[2] - x[7]) + cd * (x[5] - x[8])
            if struct == "coupling":
                return kb * (x[7] - x[2]) + cb * (x[8] - x[5]) - b1 * x[5]
            return spring2(x[1] - x[2]) + c2 * (x[4] - x[5]) - b1 * x[5]

        def limit(x: list[float], N: float, sc: float) -> float:
            th = x[ip_th]
            rn = rn_of(th, N, sc) if rn_of is not None else r * N * sc
            ms = muc + dmu * x[7] if rate_state else mus
            return rn * ms + tc_pad

        def kin_power(x: list[float], N: float, sc: float) -> float:
            """The pad's friction power (heating), W."""
            w = x[ip_w]
            if w == 0.0:
                return 0.0
            rn = rn_of(x[ip_th], N, sc) if rn_of is not None else r * N * sc
            a = w if w > 0 else -w
            return rn * (muc + dmu * x[7] if rate_state else mu_k(a)) * a

        self._rhs, self._t_ext, self._limit, self._kin_power = rhs, t_ext, limit, kin_power

    # -- integration
    def _rk4(self, x: list[float], h: float, mode: int, u: float, N: float, sc: float
             ) -> list[float]:
        f = self._rhs
        hh = 0.5 * h
        k1 = f(x, mode, u, N, sc)
        k2 = f([a + hh * b for a, b in zip(x, k1)], mode, u, N, sc)
        k3 = f([a + hh * b for a, b in zip(x, k2)], mode, u, N, sc)
        k4 = f([a + h * b for a, b in zip(x, k3)], mode, u, N, sc)
        h6 = h / 6.0
        return [a + h6 * (b + 2.0 * (c + d) + e) for a, b, c, d, e in zip(x, k1, k2, k3, k4)]

    def step(self, x: list[float], stuck: bool, u: float, N: float, sc: float
             ) -> tuple[list[float], bool]:
        """One step H with the exact stick/slip switch (module docstring)."""
        if self.dahl:
            return self._rk4(x, H, 2, u, N, sc), False
        iw = self.ip_w
        rk4, t_ext, limit = self._rk4, self._t_ext, self._limit
        if stuck:
            t0 = t_ext(x)
            l0 = limit(x, N, sc)
            g0 = abs(t0) - l0
            if g0 <= 0.0:
                xn = rk4(x, H, 0, u, N, sc)
                t1 = t_ext(xn)
                g1 = abs(t1) - limit(xn, N, sc)
                if g1 <= 0.0:
                    return xn, True
                tau = g0 / (g0 - g1)
                xm = rk4(x, tau * H, 0, u, N, sc) if tau > 0.0 else x
                s = 1 if t_ext(xm) > 0.0 else -1
                return self._slip(xm, s, (1.0 - tau) * H, u, N, sc)
            s = 1 if t0 > 0.0 else -1
            return self._slip(x, s, H, u, N, sc)
        w = x[iw]
        return self._slip(x, 1 if w > 0.0 else -1, H, u, N, sc)

    def _slip(self, x: list[float], s: int, h: float, u: float, N: float, sc: float
              ) -> tuple[list[float], bool]:
        """Slip in direction s over h; stops (and sticks or reverses) at a zero crossing."""
        iw = self.ip_w
        xn = self._rk4(x, h, s, u, N, sc)
        if s * xn[iw] > 0.0:
            return xn, False
        w0 = x[iw]
        tau = w0 / (w0 - xn[iw]) if w0 != xn[iw] else 0.0
        tau = min(max(tau, 0.0), 1.0)
        xm = self._rk4(x, tau * h, s, u, N, sc) if tau > 0.0 else list(x)
        xm[iw] = 0.0
        rest = (1.0 - tau) * h
        t = self._t_ext(xm)
        if abs(t) <= self._limit(xm, N, sc):
            return (self._rk4(xm, rest, 0, u, N, sc) if rest > 0.0 else xm), True
        s2 = 1 if t > 0.0 else -1
        xn = self._rk4(xm, rest, s2, u, N, sc) if rest > 0.0 else xm
        if s2 * xn[iw] < 0.0:          # reversed and back within the step: at rest
            xn[iw] = 0.0
            return xn, True
        return xn, xn[iw] == 0.0

    def rest_state(self) -> tuple[list[float], bool]:
        x = [0.0] * self.nx
        if self.rate_state:
            x[7] = 1.0       # a healed contact
        return x, not self.dahl

    # -- one run
    def run(self, duty: np.ndarray, cmd: np.ndarray, *, record_true: bool = False
            ) -> dict[str, np.ndarray]:
        """Inputs per sample (duty applied, force command N), from rest; the
        outputs at the end of each sample: encoder counts, the force at the load
        cell (after its dynamics), and (record_true) true speeds, angles and
        current of motor, rotor 2 and rotor 1 (its hub for the compliant disc),
        the pad force and the stuck flag."""
        f, form = self.fx, self.form
        n = len(duty)
        x, stuck = self.rest_state()
        cnt_m = np.zeros(n, dtype=np.int64)
        cnt_r = np.zeros(n, dtype=np.int64)
        sens = np.zeros(n)
        if record_true:
            tw = np.zeros((n, 3))
            tth = np.zeros((n, 3))
            tN = np.zeros(n)
            tst = np.zeros(n, dtype=bool)
            tcur = np.zeros(n)
        step = self.step
        duty_eff = self._duty_eff
        n_eff = self._n_eff
        kin_power = self._kin_power
        ip_th = self.ip_th
        scale_cpr = CPR / TWO_PI
        # actuator
        act = form if form in ("actuator_lag/servo2", "actuator_lag/rate_deadtime") else None
        if act == "actuator_lag/servo2" and f["t_n"] <= 0:
            act = None
        if act == "actuator_lag/rate_deadtime" and f["slowness"] <= 0 and f["dead_s"] <= 0:
            act = None
        if act == "actuator_lag/servo2":
            (a11, a12, g1), (a21, a22, g2) = _zoh_second_order(f["t_n"], f["zeta"], H)
        if act == "actuator_lag/rate_deadtime":
            nd = int(round(f["dead_s"] / H))
            dq = [0.0] * (nd + 1)     # commands of the last nd steps (released before)
            dq_i = 0
            rate_h = H / f["slowness"] if f["slowness"] > 0 else math.inf
        na, nad = 0.0, 0.0            # actuator state: pad force and its rate
        # sensor
        sen = form if form in ("sensor_delay/delay_boxcar", "sensor_delay/antialias2") else None
        if sen == "sensor_delay/delay_boxcar" and f["delay_s"] <= 0 and f["boxcar_s"] <= 0:
            sen = None
        if sen == "sensor_delay/antialias2" and f["t_f"] <= 0:
            sen = None
        if sen == "sensor_delay/delay_boxcar":
            sd_n = int(round(f["delay_s"] / H))
            sb_n = max(1, int(round(f["boxcar_s"] / H)))
            buf = [0.0] * (sd_n + sb_n)
            b_i = 0
        if sen == "sensor_delay/antialias2":
            (s11, s12, sg1), (s21, s22, sg2) = _zoh_second_order(f["t_f"], f["zeta"], H)
        sy, syd = 0.0, 0.0
        # slow states
        thermal = form == "friction_drift/thermal_fade"
        wear = form == "friction_drift/wear"
        wheat = form == "motor_electrics/winding_heat" and f["alpha_cu"] > 0
        if thermal:
            fade, tf2 = f["fade"], f["t_fade"] ** 2
            c_heat, g_cool = f["c_heat"], f["g_cool"]
        if wear:
            w_gain = f["gain"] * (1.0 if f["sign"] >= 0 else -1.0)
            s0 = f["s0"]
        if wheat:
            c_w, g_w, alpha_cu = f["c_w"], f["g_w"], f["alpha_cu"]
            R0 = self.p["motor_R"]
        sc = 1.0
        N = 0.0
        Ns = 0.0
        for k in range(n):
            u = duty_eff(float(duty[k]))
            c = float(cmd[k])
            for _ in range(SUB):
                if act is None:
                    N = c
                elif act == "actuator_lag/servo2":
                    na, nad = a11 * na + a12 * nad + g1 * c, a21 * na + a22 * nad + g2 * c
                    N = na if na > 0.0 else 0.0
                else:
                    dq[dq_i] = c
                    dq_i = (dq_i + 1) % len(dq)
                    cd = dq[dq_i]                     # the command nd steps ago
                    dN = cd - na
                    na += dN if abs(dN) <= rate_h else math.copysign(rate_h, dN)
                    N = na
                if thermal:
                    t2 = self.temp * self.temp
                    sc = 1.0 - fade * t2 / (t2 + tf2)
                elif wear:
                    sc = 1.0 + w_gain * (1.0 - math.exp(-self.slid / s0))
                th_before = x[ip_th]
                x, stuck = step(x, stuck, u, N, sc)
                if thermal:
                    pw = kin_power(x, N, sc)
                    self.temp += H * (pw - g_cool * self.temp) / c_heat
                elif wear:
                    self.slid += abs(x[ip_th] - th_before)
                elif wheat:
                    i = x[6]
                    self.wtemp += H * (i * i * R0 * (1.0 + alpha_cu * self.wtemp)
                                       - g_w * self.wtemp) / c_w
                Ns = n_eff(x[ip_th], N)
                if sen == "sensor_delay/delay_boxcar":
                    # buf holds the last sd_n + sb_n forces; the boxcar is the oldest sb_n
                    buf[b_i] = Ns
                    b_i = (b_i + 1) % len(buf)
                elif sen == "sensor_delay/antialias2":
                    sy, syd = s11 * sy + s12 * syd + sg1 * Ns, s21 * sy + s22 * syd + sg2 * Ns
            if sen is None:
                sens[k] = Ns
            elif sen == "sensor_delay/delay_boxcar":
                # oldest sb_n entries of the ring (b_i points at the oldest)
                L_ = len(buf)
                sens[k] = sum(buf[(b_i + j) % L_] for j in range(sb_n)) / sb_n
            else:
                sens[k] = sy
            cnt_m[k] = math.floor(x[0] * scale_cpr)
            cnt_r[k] = math.floor(x[2] * scale_cpr)
            if record_true:
                tw[k] = (x[3], x[4], x[5])
                tth[k] = (x[0], x[1], x[2])
                tN[k] = N
                tst[k] = stuck
                tcur[k] = x[6]
        out = {"count_motor": cnt_m, "count_rotor1": cnt_r, "sensor": sens}
        if record_true:
            out.update({"w": tw, "theta": tth, "normal": tN, "stuck": tst, "current": tcur})
        return out


# ---- runs and cases --------------------------------------------------------------------


def setpoints(g: np.random.Generator, segments: int = SEGMENTS, segment_s: float = SEGMENT_S,
              coast_s: float = COAST_S) -> list[tuple[float, float, float]]:
    """One run's plan, (seconds, duty, force N) per segment: duty 0.25..0.8 at
    1..12 N, every other segment a stick-slip one at duty 0.25..0.4, 8..14 N,
    then ``coast_s`` at duty 0 with the brake released (a coast-down: what a
    torque loss does where no duty is applied)."""
    plan = []
    for j in range(segments):
        if j % 2:
            plan.append((segment_s, float(g.uniform(0.25, 0.4)), float(g.uniform(8.0, 14.0))))
        else:
            plan.append((segment_s, float(g.uniform(0.25, 0.8)), float(g.uniform(1.0, 12.0))))
    if coast_s > 0:
        plan.append((coast_s, 0.0, 0.0))
    return plan


def inputs_of(plan: Sequence[tuple[float, float, float]]) -> tuple[np.ndarray, np.ndarray]:
    """Per-sample applied duty (q15, as the firmware applies it) and force command."""
    n = [int(round(s * RATE)) for s, _, _ in plan]
    duty = np.concatenate([np.full(k, round(u * 32767) / 32767) for k, (_, u, _) in zip(n, plan)])
    cmd = np.concatenate([np.full(k, f) for k, (_, _, f) in zip(n, plan)])
    return duty, cmd


def adc_reading(force: np.ndarray, noise: np.ndarray, released: np.ndarray) -> np.ndarray:
    """The logged force reading, N: the ADC count of force + noise, at the middle
    of its step; 0 where the pad is released."""
    count = np.clip(np.floor((force + noise) / FORCE_GAIN), 0, ADC_MAX)
    return np.where(released, 0.0, (count + 0.5) * FORCE_GAIN)


def simulate_run(plant: Plant, duty: np.ndarray, cmd: np.ndarray, noise: np.ndarray,
                 shift: int = 0, record_true: bool = False) -> dict[str, np.ndarray]:
    """One run's logged columns (module docstring). ``noise``: the load cell's
    noise for rows -EXTRA .. n + EXTRA - 1 (len n + 2 EXTRA); ``shift``: the
    outputs logged that many samples late (negative: early), |shift| <= EXTRA.
    The plant is run over n + EXTRA samples (the last input held), rows before
    the run are the rest state."""
    n = len(duty)
    if abs(shift) > EXTRA or len(noise) != n + 2 * EXTRA:
        raise ValueError(f"shift {shift}: allowed -{EXTRA}..{EXTRA}; noise of n + {2 * EXTRA}")
    d_ext = np.concatenate([duty, np.full(EXTRA, duty[-1])])
    c_ext = np.concatenate([cmd, np.full(EXTRA, cmd[-1])])
    o = plant.run(d_ext, c_ext, record_true=record_true)
    pre = np.zeros(EXTRA)
    cm = np.concatenate([pre.astype(np.int64), o["count_motor"]])
    cr = np.concatenate([pre.astype(np.int64), o["count_rotor1"]])
    sens = np.concatenate([pre, o["sensor"]])
    released = np.concatenate([np.ones(EXTRA, bool), c_ext <= 0.0])
    reading = adc_reading(sens, noise, released)
    rows = np.arange(n) - shift + EXTRA          # row k logs the output of sample k - shift
    out = {"time_ms": np.arange(n, dtype=np.int64), "duty": duty, "force_cmd_N": cmd,
           "motor_counts": cm[rows], "rotor_counts": cr[rows],
           "force_adc": np.where(released, -1, np.clip(np.floor((sens + noise) / FORCE_GAIN),
                                                        0, ADC_MAX)).astype(np.int64)[rows],
           "force_N": reading[rows]}
    if record_true:
        out["true"] = {k: v[:n] for k, v in o.items()}
    return out


@dataclass(frozen=True)
class CaseSpec:
    """A case: ``kind`` "effect" (``form`` a FORMS key), "none", "outside"
    (``form`` an outside FORMS key), "param" (``form`` a RigParams field scaled by
    1 -+ 5..15 %) or "shifted" (no effect, outputs logged ``shift`` samples late,
    negative early); ``expected``: the candidate that should name it, or None;
    ``level``: magnitude 0..1 within the form's weak..strong."""

    seed: int
    kind: str
    form: str | None = None
    level: float = 0.0
    shift: int = 0

    @property
    def effect(self) -> str | None:
        if self.kind in ("effect", "outside"):
            return FORMS[self.form].effect if self.form else None
        return self.form if self.kind == "param" else None

    @property
    def expected(self) -> str | None:
        return FORMS[self.form].expected if self.kind == "effect" and self.form else None

    @property
    def name(self) -> str:
        """A folder name: case07_effect_backlash.hub_0.70, case31_param_k_shaft2, ..."""
        if self.kind in ("effect", "outside"):
            tail = f"{str(self.form).replace('/', '.')}_{self.level:.2f}"
            if self.kind == "outside":
                tail = tail.split(".", 1)[1]
        else:
            tail = {"param": str(self.form), "shifted": f"shift{self.shift:+d}",
                    "none": ""}[self.kind]
        return f"case{self.seed:02d}_{self.kind}" + (f"_{tail}" if tail else "")

    def to_dict(self) -> dict[str, Any]:
        return {"seed": self.seed, "kind": self.kind, "effect": self.effect, "form": self.form,
                "expected": self.expected, "level": self.level, "shift": self.shift,
                "name": self.name}


#: (form, level) of the effect cases: every form at a clear magnitude, some near
#: the visible limit
_EFFECT_CASES: list[tuple[str, float]] = [
    ("actuator_lag/servo2", 0.8), ("actuator_lag/rate_deadtime", 0.6),
    ("sensor_delay/delay_boxcar", 0.7), ("sensor_delay/antialias2", 0.6),
    ("position_friction/harmonics", 0.8), ("position_friction/eccentric", 0.6),
    ("backlash/hub", 0.7), ("backlash/impact", 0.5),
    ("friction_drift/thermal_fade", 0.8), ("friction_drift/wear", 0.6),
    ("friction_hysteresis/dahl", 0.8), ("friction_hysteresis/rate_state", 0.7),
    ("deadband_saturation/knee_sat", 0.7), ("deadband_saturation/sag_clamp", 0.6),
    ("bearing_coulomb/load_drag", 0.7), ("bearing_coulomb/speed_drag", 0.6),
    ("motor_electrics/winding_heat", 0.7),
    # near the visible limit
    ("actuator_lag/servo2", 0.1), ("sensor_delay/antialias2", 0.05),
    ("position_friction/harmonics", 0.1), ("backlash/hub", 0.1),
    ("friction_hysteresis/dahl", 0.1),
    ("friction_hysteresis/damped_bristles", 0.8),
    ("disc_compliance/hub", 0.6), ("disc_compliance/bush", 0.6),
]
_OUTSIDE_CASES: list[tuple[str, float]] = [
    ("outside/coupling_inertia", 0.7), ("outside/gear_ripple", 0.7),
    ("outside/stiffening_shaft", 0.6)]
_PARAM_CASES = ("k_shaft1", "k_shaft2", "J_rotor2", "J_motor")
_SHIFTS = (1, -1, 2)
_N_NONE = 3
#: the names of the short subset (the test suite's): one or two of each kind
SHORT = ("none", "param:k_shaft2", "shifted:1", "outside/gear_ripple",
         "actuator_lag/servo2@0.8", "sensor_delay/antialias2@0.6",
         "position_friction/harmonics@0.8", "backlash/hub@0.7",
         "friction_drift/thermal_fade@0.8", "deadband_saturation/sag_clamp@0.6")


def cases(short: bool = False) -> list[CaseSpec]:
    """The case specs (38; ``short``: the 10 of SHORT, spanning the kinds)."""
    out: list[CaseSpec] = []
    seed = 1
    for form, level in _EFFECT_CASES:
        out.append(CaseSpec(seed, "effect", form, level))
        seed += 1
    for _ in range(_N_NONE):
        out.append(CaseSpec(seed, "none"))
        seed += 1
    for form, level in _OUTSIDE_CASES:
        out.append(CaseSpec(seed, "outside", form, level))
        seed += 1
    for name in _PARAM_CASES:
        out.append(CaseSpec(seed, "param", name))
        seed += 1
    for s in _SHIFTS:
        out.append(CaseSpec(seed, "shifted", shift=s))
        seed += 1
    if not short:
        return out
    picked, seen = [], set()
    for c in out:
        label = {"none": "none", "param": f"param:{c.form}", "shifted": f"shifted:{c.shift}",
                 "outside": str(c.form), "effect": f"{c.form}@{c.level:g}"}[c.kind]
        if label in SHORT and label not in seen:
            picked.append(c)
            seen.add(label)
    return picked


@dataclass
class CaseData:
    """A generated case: the spec, the true rig, the effect's parameters, the
    set-points, the load cell's noise and each run's logged columns."""

    spec: CaseSpec
    rig: dict[str, float]
    fx: dict[str, float]
    plans: list[list[tuple[float, float, float]]]
    force_noise_sd: float
    runs: list[dict[str, Any]]
    param: dict[str, Any] | None = None     # kind "param": the field and its factor

    def truth(self) -> dict[str, Any]:
        form = FORMS.get(self.spec.form or "")
        return {"spec": self.spec.to_dict(),
                "true_rig": self.rig,
                "nominal_rig": nominal(),
                "effect": None if form is None else {
                    "key": form.key, "effect": form.effect, "form": form.name,
                    "expected": form.expected if self.spec.kind == "effect" else None,
                    "description": form.description, "values": self.fx,
                    "magnitude_params": list(form.magnitude),
                    "magnitude_ranges": {k: list(v) for k, v in form.magnitude.items()}},
                "param": self.param,
                "setpoints": [[list(s) for s in plan] for plan in self.plans],
                "sensors": {"rate_hz": RATE, "cpr_motor": CPR, "cpr_rotor1": CPR,
                            "force_gain_n_per_count": FORCE_GAIN,
                            "force_noise_sd_n": self.force_noise_sd,
                            "shift_samples": self.spec.shift,
                            "alignment": "row k: inputs over [k, k+1) ms, outputs at its end"},
                "integrator": {"method": "rk4 + located stick/slip switch", "h_s": H},
                "pause_between_runs_s": PAUSE_S}


def true_rig(g: np.random.Generator, perturb: float = PERTURB) -> dict[str, float]:
    """The nominal rig with the base fit's parameters each scaled by U(1 -+ perturb)
    (motor_Kt with motor_Ke)."""
    p = nominal()
    for name in BASE_FIT:
        fac = float(g.uniform(1 - perturb, 1 + perturb))
        p[name] *= fac
        if name == "motor_Ke":
            p["motor_Kt"] *= fac
    return p


def effect_values(spec: CaseSpec) -> dict[str, float]:
    """The case's effect parameters (drawn from its seed)."""
    if spec.kind not in ("effect", "outside") or spec.form is None:
        return {}
    form = FORMS[spec.form]
    v = form.draw(np.random.default_rng([spec.seed, 3]), spec.level)
    for key, name in _INTEGER_SHAPES:
        if key == spec.form:
            v[name] = float(round(v[name]))
    return v


def generate(spec: CaseSpec, *, n_runs: int = N_RUNS, record_true: bool = False,
             fx_override: dict[str, float] | None = None,
             plans: list[list[tuple[float, float, float]]] | None = None) -> CaseData:
    """Generate a case's runs (module docstring). ``fx_override``: replaces the
    drawn effect parameters (e.g. the form at zero magnitude); ``plans``: other
    set-points (tests)."""
    rig = true_rig(np.random.default_rng([spec.seed, 1]))
    param = None
    if spec.kind == "param":
        g = np.random.default_rng([spec.seed, 5])
        fac = 1.0 + float(g.choice([-1.0, 1.0])) * float(g.uniform(0.05, 0.15))
        rig[str(spec.form)] *= fac
        param = {"field": spec.form, "factor": fac}
    fx = dict(fx_override) if fx_override is not None else effect_values(spec)
    gp = np.random.default_rng([spec.seed, 2])
    plans = plans if plans is not None else [setpoints(gp) for _ in range(n_runs)]
    sd = float(np.random.default_rng([spec.seed, 4]).uniform(0.12, 0.25))
    form = spec.form if spec.kind in ("effect", "outside") else None
    plant = Plant(rig, form, fx)
    runs = []
    for i, plan in enumerate(plans):
        if i:
            plant.pause(PAUSE_S)
        duty, cmd = inputs_of(plan)
        noise = np.random.default_rng([spec.seed, 7, i]).normal(0.0, sd, len(duty) + 2 * EXTRA)
        runs.append(simulate_run(plant, duty, cmd, noise, spec.shift, record_true))
    return CaseData(spec, rig, fx, [list(p) for p in plans], sd, runs, param)


# ---- files: CSV per run, one channel map, truth.json -------------------------------------

#: one row per sample; force_adc is the ADC count (-1 while released), force_N the
#: reading the map takes
CSV_COLUMNS = ("time_ms", "duty", "force_cmd_N", "motor_counts", "rotor_counts", "force_adc",
               "force_N")
MAP_NAME = "map.toml"

MAP_TEMPLATE = """\
# channel map of a gap_truth case (stickslip.gap_truth): the rig model's channels
# row k: duty and force command applied over [k, k+1) ms, outputs at its end

[time]
column = "time_ms"
unit = "ms"

[channels.duty]            # the applied H-bridge duty (q15), -1..1
column = "duty"
unit = "1"

[channels.force_cmd]       # the commanded pad force
column = "force_cmd_N"
unit = "N"

[channels.theta_motor]     # motor encoder, x4 counts; w_motor derived from it
column = "motor_counts"
unit = "count"
cpr = {cpr}
offset = 0.5               # a count stands for the middle of its step
# resolution: one count

[channels.theta_rotor1]    # rotor-1 encoder; w_rotor1 derived from it
column = "rotor_counts"
unit = "count"
cpr = {cpr}
offset = 0.5

[channels.force]           # the load cell's reading (10-bit ADC x {gain} N, mid-step; 0 released)
column = "force_N"
unit = "N"
noise_sd = {sd!r}       # white noise ahead of the ADC, N
resolution = {gain!r}      # the ADC step, N
"""


def write_case(spec: CaseSpec | CaseData, folder: str | Path) -> Path:
    """Write a case (generated here unless given) as run{i}.csv, map.toml and
    truth.json in ``folder``; returns the folder."""
    data = spec if isinstance(spec, CaseData) else generate(spec)
    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    fmt = {"time_ms": "%d", "duty": "%.17g", "force_cmd_N": "%.17g", "motor_counts": "%d",
           "rotor_counts": "%d", "force_adc": "%d", "force_N": "%.17g"}
    for i, run in enumerate(data.runs):
        table = np.column_stack([np.asarray(run[c], dtype=float) for c in CSV_COLUMNS])
        np.savetxt(out / f"run{i}.csv", table, fmt=[fmt[c] for c in CSV_COLUMNS], delimiter=",",
                   header=",".join(CSV_COLUMNS), comments="")
    (out / MAP_NAME).write_text(MAP_TEMPLATE.format(cpr=CPR, gain=FORCE_GAIN,
                                                    sd=data.force_noise_sd))
    (out / "truth.json").write_text(json.dumps(data.truth(), indent=1) + "\n")
    return out


def load_case(folder: str | Path) -> list[Any]:
    """The case's runs as :class:`stickslip.gap.GapRun` (run0, run1, ...), read
    through gap_io's public reader exactly as `stickslip diagnose --csv
    run0.csv ... --map map.toml --sequence PAUSE_S` (the runs were recorded in
    order, PAUSE_S apart: what the experimenter knows)."""
    from . import gap, gap_io

    d = Path(folder)
    paths = sorted(d.glob("run*.csv"), key=lambda p: int(p.stem[3:]))
    return gap.in_sequence(gap_io.read_runs(paths, [d / MAP_NAME]), PAUSE_S)


def load_truth(folder: str | Path) -> dict[str, Any]:
    return json.loads((Path(folder) / "truth.json").read_text())


__all__ = ["BASE_FIT", "CPR", "CaseData", "CaseSpec", "FORCE_GAIN", "FORMS", "Form", "H",
           "Plant", "RATE", "adc_reading", "cases", "effect_values", "generate", "inputs_of",
           "load_case", "load_truth", "nominal", "setpoints", "simulate_run", "true_rig",
           "write_case"]

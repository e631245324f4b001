"""Independent double-precision reference of the model's physics (scipy).

Written from the equations documented in sim_c/ss_model.h and ss_params.h, not
from the C code and without calling it (the parameter dataclasses are only used
as data). Coordinates are absolute angles theta_j and speeds w_j of the
inertias (the C model integrates twists with a fixed step); the equations of
motion are assembled in matrix form:

    J w' = -K theta - C w + f_drive - B w - T_bearing(w) - e_last T_friction
    theta' = w

with K, C the tridiagonal stiffness and damping matrices of the chain (spring
j joins inertia j-1 to inertia j; spring 0 joins the kinematic driver of the
ideal speed drive, whose angle theta_d = integral of u is an extra state).
Drives: ideal speed source through spring 0; torque u on J0; speed PI with
torque limit and conditional-integration anti-windup; DC motor with armature
electrics L i' = u V - R i - Ke w0, torque Kt i.

Friction element on the last inertia, r_eff * mu(w) * N, exact formulas
(exp/pow, no tables): Coulomb, viscous, Stribeck
mu_c + (mu_s - mu_c) exp(-(|w|/w_s)^delta), piecewise-linear, each plus mu_v w.
Stick-slip is handled exactly (Karnopp element, event location with
solve_ivp): while slipping in direction s an event stops the integration when
the last inertia's speed crosses zero; at rest it sticks when the applied
torque (everything but the friction element) is within the static limit
r_eff N mu_static + tc_last, else it reverses. While stuck the last inertia is
removed from the free coordinates (speed held at 0, angle frozen) and an event
fires when |applied torque| reaches the static limit.

Bearing Coulomb losses of the other inertias: the C model regularises them as
a saturated-linear law (tc * clamp(w / w_eps, -1, 1)); the reference uses the
same law (a documented modelling choice, w_eps from SimSettings), so that both
describe the same system. On the last inertia the bearing Coulomb loss tc_last
is part of the Karnopp element: tc_last * sign(w) while slipping, and added to
the static limit.

The smoothed variants (stick_mode tanh: tanh(w/eps) mu_k(|w|) + mu_v w; LuGre
bristle model with the Stribeck curve as g(w)) are plain ODEs without events;
there the last inertia's bearing Coulomb loss uses the saturated-linear law too.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np
from scipy.integrate import solve_ivp

from ._binding import load
from .params import ChainParams, DS2Params, DSNParams, FrictionParams, RigParams, SimSettings

__all__ = [
    "RefChain",
    "chain_from_params",
    "chain_from_rig",
    "chain_from_ds2",
    "chain_from_dsn",
    "mu_kinetic",
    "mu_static",
    "simulate",
    "stiffness_matrices",
]


def _enum_short(ctype: str, prefix: str, v: int | str) -> str:
    """Lower-case short name of an enum value ("stribeck" for SS_FRIC_STRIBECK);
    the int values of the dataclass fields are mapped through the header's
    enum (metadata of the binding, no C code is run)."""
    if isinstance(v, str):
        return v.lower().removeprefix(prefix.lower())
    name = load("double").ffi.typeof(ctype).elements[int(v)]
    return str(name).removeprefix(prefix).lower()


def _drive_name(v: int | str) -> str:
    return _enum_short("ss_drive_kind", "SS_DRIVE_", v)


def _law_name(v: int | str) -> str:
    return _enum_short("ss_fric_law", "SS_FRIC_", v)


@dataclass
class RefChain:
    """The torsional chain of the reference, SI units (see ss_model.h)."""

    drive: str  # "speed", "torque", "pi" or "dcmotor"
    J: np.ndarray  # inertias, kg m^2
    k: np.ndarray  # spring j joins j-1 and j (k[0]: driver spring, speed drive), N m/rad
    c: np.ndarray  # spring damping, N m s/rad
    b: np.ndarray  # bearing viscous, N m s/rad
    tc: np.ndarray  # bearing Coulomb, N m
    r_eff: float  # friction element radius, m
    fric: FrictionParams
    motor: dict[str, float] = field(default_factory=dict)  # R, L, Ke, Kt, V
    pi: dict[str, float] = field(default_factory=dict)  # kp, ki, tmax

    @property
    def n(self) -> int:
        return int(self.J.size)


def _arr(*v: float) -> np.ndarray:
    return np.array(v, dtype=np.float64)


def chain_from_rig(p: RigParams) -> RefChain:
    """DC motor on J_motor -> shaft 1 -> rotor 2 -> shaft 2 -> rotor 1 (brake)."""
    return RefChain(
        drive="dcmotor",
        J=_arr(p.J_motor, p.J_rotor2, p.J_rotor1),
        k=_arr(0.0, p.k_shaft1, p.k_shaft2),
        c=_arr(0.0, p.c_shaft1, p.c_shaft2),
        b=_arr(p.b_motor, p.b_rotor2, p.b_rotor1),
        tc=_arr(p.tc_motor, p.tc_rotor2, p.tc_rotor1),
        r_eff=float(p.r_brake),
        fric=p.fric,
        motor=dict(R=p.motor_R, L=p.motor_L, Ke=p.motor_Ke, Kt=p.motor_Kt, V=p.v_supply),
    )


def chain_from_ds2(p: DS2Params) -> RefChain:
    """Top drive (PI) -- pipe spring -- BHA; or BHA behind an ideal speed source."""
    drive = _drive_name(p.drive)
    if drive == "pi":
        return RefChain(
            drive="pi",
            J=_arr(p.J_td, p.J_bha),
            k=_arr(0.0, p.k),
            c=_arr(0.0, p.c),
            b=_arr(p.b_td, p.b_bha),
            tc=_arr(0.0, 0.0),
            r_eff=float(p.r_bit),
            fric=p.fric,
            pi=dict(kp=p.pi_kp, ki=p.pi_ki, tmax=p.pi_tmax),
        )
    return RefChain(
        drive="speed",
        J=_arr(p.J_bha),
        k=_arr(p.k),
        c=_arr(p.c),
        b=_arr(p.b_bha),
        tc=_arr(0.0),
        r_eff=float(p.r_bit),
        fric=p.fric,
    )


def dsn_elements(p: DSNParams) -> list[tuple[float, float]]:
    """(length, polar second moment) of each element, top to bottom: the
    elements are split between pipe and BHA in proportion to length (the BHA
    count rounded to nearest, at least one of each)."""
    n_el = int(p.n_dof) - (1 if _drive_name(p.drive) == "pi" else 0)
    n_bha = math.floor(n_el * p.L_bha / (p.L_pipe + p.L_bha) + 0.5)
    n_bha = min(max(n_bha, 1), n_el - 1)
    n_pipe = n_el - n_bha
    ip_pipe = math.pi / 32.0 * (p.od_pipe**4 - p.id_pipe**4)
    ip_bha = math.pi / 32.0 * (p.od_bha**4 - p.id_bha**4)
    return [(p.L_pipe / n_pipe, ip_pipe)] * n_pipe + [(p.L_bha / n_bha, ip_bha)] * n_bha


def chain_from_dsn(p: DSNParams) -> RefChain:
    """Lumped string: element e (stiffness G Ip / L_e, inertia rho Ip L_e and mud
    drag b_per_length L_e shared half-and-half by its end nodes, damping beta k).
    With the speed drive the top end of the first element is the kinematic
    driver; with the PI the top drive is node 0."""
    pi = _drive_name(p.drive) == "pi"
    n = int(p.n_dof)
    J, k, c, b = np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n)
    first = 1 if pi else 0
    for e, (length, ip) in enumerate(dsn_elements(p)):
        lower = e + first  # node below the element
        upper = lower - 1  # node above (-1: the driver)
        ke = p.shear_modulus * ip / length
        k[lower] = ke
        c[lower] = p.beta * ke
        for node in (upper, lower):
            if node >= 0:
                J[node] += 0.5 * p.density * ip * length
                b[node] += 0.5 * p.b_per_length * length
    if pi:
        J[0] += p.J_td
        b[0] += p.b_td
    return RefChain(
        drive="pi" if pi else "speed",
        J=J,
        k=k,
        c=c,
        b=b,
        tc=np.zeros(n),
        r_eff=float(p.r_bit),
        fric=p.fric,
        pi=dict(kp=p.pi_kp, ki=p.pi_ki, tmax=p.pi_tmax) if pi else {},
    )


def chain_from_chain(p: ChainParams) -> RefChain:
    n = int(p.n)
    return RefChain(
        drive=_drive_name(p.drive),
        J=np.asarray(p.J, float)[:n].copy(),
        k=np.asarray(p.k, float)[:n].copy(),
        c=np.asarray(p.c, float)[:n].copy(),
        b=np.asarray(p.b, float)[:n].copy(),
        tc=np.asarray(p.tc, float)[:n].copy(),
        r_eff=float(p.r_eff),
        fric=p.fric,
        motor=dict(R=p.motor_R, L=p.motor_L, Ke=p.motor_Ke, Kt=p.motor_Kt, V=p.v_supply),
        pi=dict(kp=p.pi_kp, ki=p.pi_ki, tmax=p.pi_tmax),
    )


def chain_from_params(p: Any) -> RefChain:
    if isinstance(p, RefChain):
        return p
    if isinstance(p, RigParams):
        return chain_from_rig(p)
    if isinstance(p, DS2Params):
        return chain_from_ds2(p)
    if isinstance(p, DSNParams):
        return chain_from_dsn(p)
    if isinstance(p, ChainParams):
        return chain_from_chain(p)
    raise TypeError(f"unsupported parameter set {type(p).__name__}")


def stiffness_matrices(ch: RefChain) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mass, stiffness and damping matrices (M, K, C) of the chain in absolute
    angles; the driver spring (speed drive) grounds inertia 0."""
    n = ch.n
    M = np.diag(ch.J)
    K = np.zeros((n, n))
    C = np.zeros((n, n))
    for j in range(n):
        if j == 0 and ch.drive != "speed":
            continue
        for mat, val in ((K, ch.k[j]), (C, ch.c[j])):
            mat[j, j] += val
            if j > 0:
                mat[j - 1, j - 1] += val
                mat[j - 1, j] -= val
                mat[j, j - 1] -= val
    return M, K, C


# ---- friction laws (exact formulas) -----------------------------------------


def mu_kinetic(f: FrictionParams, v: float, law: str | None = None) -> float:
    """Sliding coefficient mu_k(|w|) >= 0 (no sign, no viscous term)."""
    law = _law_name(f.law) if law is None else law
    v = abs(v)
    if law == "coulomb":
        return float(f.mu_c)
    if law == "viscous":
        return 0.0
    if law == "piecewise":
        n = int(f.n_points)
        w = np.asarray(f.pw_w, float)[:n]
        m = np.asarray(f.pw_mu, float)[:n]
        return float(np.interp(v, w, m))  # flat beyond the last point
    # Stribeck curve (LuGre uses it as g(w))
    return float(f.mu_c + (f.mu_s - f.mu_c) * math.exp(-((v / f.w_s) ** f.delta)))


def mu_static(f: FrictionParams) -> float:
    """Static coefficient: the curve's value at rest (0 for the viscous law)."""
    law = _law_name(f.law)
    if law == "viscous":
        return 0.0
    if law == "piecewise":
        return float(np.asarray(f.pw_mu, float)[0])
    return float(f.mu_s)


# ---- simulation ---------------------------------------------------------------


class _System:
    """Right-hand sides and event functions for one chain and constant inputs."""

    def __init__(self, ch: RefChain, u: float, normal: float, settings: SimSettings) -> None:
        self.ch = ch
        self.n = n = ch.n
        self.u = float(u)
        self.rN = ch.r_eff * float(normal)
        self.M, self.K, self.C = stiffness_matrices(ch)
        self.Jinv = 1.0 / ch.J
        self.B = ch.b.copy()
        self.w_eps = float(settings.w_eps)
        self.law = _law_name(ch.fric.law)
        tanh = _enum_short("ss_stick_mode", "SS_STICK_", settings.stick_mode) == "tanh"
        self.smooth = self.law == "lugre" or tanh
        self.tanh_eps = float(settings.tanh_eps)
        self.mu_v = float(ch.fric.mu_v)
        self.tc_last = float(ch.tc[n - 1])
        self.tc_sat = ch.tc.copy()
        if not self.smooth:
            self.tc_sat[n - 1] = 0.0  # part of the Karnopp element
        self.KC = np.hstack([self.K, self.C])  # [K C] @ [theta; w]
        self.T_static = self.rN * mu_static(ch.fric) + ch.tc[n - 1]
        # state layout: theta (n), w (n), extra: theta_d | i | e_int, z (LuGre)
        self.nx = 2 * n + 2
        self.i_extra = 2 * n
        self.i_z = 2 * n + 1

    # pieces of the dynamics
    def drive_torque(self, y: np.ndarray) -> float:
        ch, d = self.ch, self.ch.drive
        if d == "torque":
            return self.u
        if d == "dcmotor":
            return ch.motor["Kt"] * y[self.i_extra]
        if d == "pi":
            t = ch.pi["kp"] * (self.u - y[self.n]) + ch.pi["ki"] * y[self.i_extra]
            return min(max(t, -ch.pi["tmax"]), ch.pi["tmax"])
        return 0.0

    def extra_rate(self, y: np.ndarray) -> float:
        ch, d = self.ch, self.ch.drive
        w0 = y[self.n]
        if d == "speed":
            return self.u  # driver angle
        if d == "dcmotor":
            m = ch.motor
            return (self.u * m["V"] - m["R"] * y[self.i_extra] - m["Ke"] * w0) / m["L"]
        if d == "pi":
            err = self.u - w0
            t = ch.pi["kp"] * err + ch.pi["ki"] * y[self.i_extra]
            if (t >= ch.pi["tmax"] and err > 0) or (t <= -ch.pi["tmax"] and err < 0):
                return 0.0
            return err
        return 0.0

    def torques(self, y: np.ndarray) -> np.ndarray:
        """Net torque on every inertia from springs, dampers, bearings and the
        drive -- everything but the friction element (and, on the last inertia,
        its bearing Coulomb loss, which belongs to the Karnopp element)."""
        n = self.n
        w = y[n : 2 * n]
        sat = np.minimum(np.maximum(w * (1.0 / self.w_eps), -1.0), 1.0)
        t = -(self.KC @ y[: 2 * n]) - self.B * w - sat * self.tc_sat
        if self.ch.drive == "speed":
            t[0] += self.ch.k[0] * y[self.i_extra] + self.ch.c[0] * self.u
        else:
            t[0] += self.drive_torque(y)
        return t

    def slip_friction(self, w: float, s: int) -> float:
        mu = mu_kinetic(self.ch.fric, w, self.law)
        return s * (self.rN * mu + self.tc_last) + self.rN * self.mu_v * w

    def smooth_friction(self, w: float, z: float) -> tuple[float, float]:
        f = self.ch.fric
        if self.law == "lugre":
            g = mu_kinetic(f, w, self.law)
            dz = w - f.sigma0 * abs(w) * z / g
            return self.rN * (f.sigma0 * z + f.sigma1 * dz + f.mu_v * w), dz
        mu = math.tanh(w / self.tanh_eps) * mu_kinetic(f, w, self.law) + f.mu_v * w
        return self.rN * mu, 0.0

    def rhs(self, mode: int) -> Callable[[float, np.ndarray], np.ndarray]:
        n, last = self.n, self.n - 1

        def f(_t: float, y: np.ndarray) -> np.ndarray:
            dy = np.zeros_like(y)
            t = self.torques(y)
            dz = 0.0
            if self.smooth:
                tf, dz = self.smooth_friction(y[n + last], y[self.i_z])
                t[last] -= tf
            elif mode != 0:
                t[last] -= self.slip_friction(y[n + last], mode)
            dy[:n] = y[n : 2 * n]
            dy[n : 2 * n] = t * self.Jinv
            if mode == 0 and not self.smooth:  # stuck: last inertia held
                dy[last] = 0.0
                dy[n + last] = 0.0
            dy[self.i_extra] = self.extra_rate(y)
            dy[self.i_z] = dz
            return dy

        return f

    def applied(self, y: np.ndarray) -> float:
        return float(self.torques(y)[self.n - 1])

    def friction_torque(self, y: np.ndarray, mode: int) -> float:
        w = y[2 * self.n - 1]
        if self.smooth:
            return self.smooth_friction(w, y[self.i_z])[0]
        if mode == 0:
            return self.applied(y)
        return self.slip_friction(w, mode)


def simulate(
    params: Any,
    u: float,
    normal: float,
    t_eval: np.ndarray,
    settings: SimSettings | None = None,
    method: str = "DOP853",
    rtol: float = 1e-10,
    atol: float = 1e-10,
    y0: np.ndarray | None = None,
    max_step: float = np.inf,
) -> dict[str, Any]:
    """Simulate from rest (or y0) with constant inputs; sample at t_eval (s).

    Args:
        params: RigParams, DS2Params, DSNParams, ChainParams or RefChain.
        u: drive input (duty, speed rad/s or torque N m, as for Model.set_input).
        normal: normal force / weight on bit, N.
        t_eval: ascending output times, s (>= 0).
        settings: w_eps, stick_mode and tanh_eps are used (SimSettings() if None).
        method, rtol, atol, max_step: passed to scipy.integrate.solve_ivp.
        y0: initial state [theta (n), w (n), extra, z]; zero if None.

    Returns a dict like Model.run(): t, w (R, n), w_last, theta_all (R, n)
    absolute angles, theta (angle of the last inertia), phi (R, n) twists,
    current, pi_int, z, stuck (bool), friction_torque; plus ``events``: list of
    (time, kind) with kind "stick", "slip+" / "slip-" (break-away or reversal),
    and ``n_rhs`` (right-hand side evaluations).
    """
    ch = chain_from_params(params)
    sys_ = _System(ch, u, normal, settings if settings is not None else SimSettings())
    n, last = sys_.n, sys_.n - 1
    t_eval = np.asarray(t_eval, dtype=np.float64)
    t_end = float(t_eval[-1]) if t_eval.size else 0.0
    y = np.zeros(sys_.nx) if y0 is None else np.array(y0, dtype=np.float64)
    out = np.full((t_eval.size, sys_.nx), np.nan)
    modes = np.zeros(t_eval.size, dtype=np.int8)
    events: list[tuple[float, str]] = []

    def initial_mode(y: np.ndarray) -> int:
        w = y[n + last]
        if sys_.smooth:
            return 1
        if w != 0.0:
            return 1 if w > 0 else -1
        ta = sys_.applied(y)
        if abs(ta) <= sys_.T_static:
            return 0
        return 1 if ta > 0 else -1

    mode = initial_mode(y)
    t = 0.0
    n_rhs = 0
    stalls = 0
    while t < t_end:
        if sys_.smooth:
            ev: list[Callable[..., float]] = []
        elif mode == 0:

            def breakaway(_t: float, yy: np.ndarray) -> float:
                return abs(sys_.applied(yy)) - sys_.T_static

            breakaway.terminal = True  # type: ignore[attr-defined]
            breakaway.direction = 1  # type: ignore[attr-defined]
            ev = [breakaway]
        else:
            s = mode

            def stop(_t: float, yy: np.ndarray) -> float:
                return s * yy[n + last]

            stop.terminal = True  # type: ignore[attr-defined]
            stop.direction = -1  # type: ignore[attr-defined]
            ev = [stop]
        sol = solve_ivp(
            sys_.rhs(mode),
            (t, t_end),
            y,
            method=method,
            rtol=rtol,
            atol=atol,
            events=ev or None,
            dense_output=True,
            max_step=max_step,
        )
        if not sol.success:
            raise RuntimeError(f"reference integration failed at t={t}: {sol.message}")
        n_rhs += int(sol.nfev)
        t_stop = float(sol.t[-1])
        sel = (t_eval >= t) & (t_eval <= t_stop)
        if sel.any():
            out[sel] = sol.sol(t_eval[sel]).T
            modes[sel] = mode
        if sol.status != 1:
            break
        t_ev = float(sol.t_events[0][0])
        y = np.array(sol.y_events[0][0], dtype=np.float64)
        stalls = stalls + 1 if t_ev <= t else 0
        if stalls > 50:
            raise RuntimeError(f"reference: no progress at t={t} (chattering events)")
        if mode == 0:
            ta = sys_.applied(y)
            mode = 1 if ta > 0 else -1
            events.append((t_ev, "slip+" if mode > 0 else "slip-"))
        else:
            y[n + last] = 0.0
            ta = sys_.applied(y)
            if abs(ta) <= sys_.T_static:
                mode = 0
                events.append((t_ev, "stick"))
            else:
                mode = 1 if ta > 0 else -1
                events.append((t_ev, "slip+" if mode > 0 else "slip-"))
        t = t_ev

    # stuck samples: the held inertia is exactly at rest
    stuck = modes == 0 if not sys_.smooth else np.zeros(t_eval.size, dtype=bool)
    out[stuck, n + last] = 0.0
    theta_all = out[:, :n]
    w = out[:, n : 2 * n]
    phi = np.zeros_like(theta_all)
    phi[:, 1:] = theta_all[:, :-1] - theta_all[:, 1:]
    if ch.drive == "speed":
        phi[:, 0] = out[:, sys_.i_extra] - theta_all[:, 0]
    tf = np.array([sys_.friction_torque(out[i], int(modes[i])) for i in range(t_eval.size)])
    return {
        "t": t_eval.copy(),
        "w": w,
        "w_last": w[:, last].copy(),
        "theta_all": theta_all,
        "theta": theta_all[:, last].copy(),
        "phi": phi,
        "current": out[:, sys_.i_extra].copy() if ch.drive == "dcmotor" else np.zeros(t_eval.size),
        "pi_int": out[:, sys_.i_extra].copy() if ch.drive == "pi" else np.zeros(t_eval.size),
        "z": out[:, sys_.i_z].copy(),
        "stuck": stuck,
        "friction_torque": tf,
        "events": events,
        "n_rhs": n_rhs,
    }


def simulate_schedule(
    params: Any,
    inputs: list[tuple[float, float, float]],
    t_eval: np.ndarray,
    settings: SimSettings | None = None,
    **solver: Any,
) -> dict[str, Any]:
    """:func:`simulate` with piecewise-constant inputs, from rest.

    Args:
        inputs: (t_start, u, normal) in ascending t_start; the first applies from
            t = 0 (or from its t_start, with zero inputs before it).
        t_eval: ascending output times, s.
        solver: method, rtol, atol, max_step as for :func:`simulate`.

    Each segment starts from the exact end state of the one before (stuck
    inertias exactly at rest), so the stick/slip events stay exact.
    Returns the dict of :func:`simulate` over all of t_eval (events with
    absolute times).
    """
    ch = chain_from_params(params)
    n = ch.n
    t_eval = np.asarray(t_eval, dtype=np.float64)
    segs = sorted((float(t), float(u), float(nf)) for t, u, nf in inputs)
    if not segs or segs[0][0] > 0.0:
        segs.insert(0, (0.0, 0.0, 0.0))
    t_end = float(t_eval[-1]) if t_eval.size else 0.0
    parts: list[dict[str, Any]] = []
    events: list[tuple[float, str]] = []
    n_rhs = 0
    y = np.zeros(2 * n + 2)
    for i, (t0, u, nf) in enumerate(segs):
        t1 = segs[i + 1][0] if i + 1 < len(segs) else t_end
        if t1 <= t0 and i + 1 < len(segs):
            continue
        sel = (t_eval >= t0) & ((t_eval < t1) if i + 1 < len(segs) else (t_eval <= t1))
        rel = np.append(t_eval[sel] - t0, max(t1 - t0, 0.0))
        out = simulate(ch, u, nf, rel, settings, y0=y, **solver)
        events += [(t0 + te, kind) for te, kind in out["events"]]
        n_rhs += out["n_rhs"]
        extra = {"dcmotor": out["current"], "pi": out["pi_int"],
                 "speed": out["phi"][:, 0] + out["theta_all"][:, 0]}.get(ch.drive, out["z"] * 0.0)
        y = np.concatenate([out["theta_all"][-1], out["w"][-1], [extra[-1], out["z"][-1]]])
        parts.append({k: v[:-1] for k, v in out.items() if isinstance(v, np.ndarray)})
        if t1 >= t_end:
            break
    res = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    res["t"] = t_eval[: len(res["t"])].copy()
    res["events"] = events
    res["n_rhs"] = n_rhs
    return res

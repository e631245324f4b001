"""Parameter sets of the C model as dataclasses.

Field names are the C struct member names (``ss_rig_params`` -> RigParams, ...);
a test checks them against the compiled binding. Every field left out takes
the value of the C ``ss_*_defaults`` function (read through the double-precision
binding at construction; no default number is re-typed here). Enum-valued
fields (``law``, ``drive``, ``integrator``, ``stick_mode``) accept the C value or
its name, e.g. ``law="stribeck"`` or ``drive="SS_DRIVE_PI"``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from ._binding import dataclass_from_dict, load, resolve_enum, struct_to_dict


class _CDefault:
    """Marker: take this field from the C defaults function."""

    def __repr__(self) -> str:
        return "<C default>"


#: Default of every parameter field: filled from C at construction.
C_DEFAULT: Any = _CDefault()

# enum-valued members: C enum type and name prefix
_ENUM_FIELDS: dict[str, tuple[str, str]] = {
    "law": ("ss_fric_law", "SS_FRIC_"),
    "drive": ("ss_drive_kind", "SS_DRIVE_"),
    "integrator": ("ss_integrator", "SS_INT_"),
    "stick_mode": ("ss_stick_mode", "SS_STICK_"),
}


def _eq(a: Any, b: Any) -> bool:
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return bool(np.array_equal(np.asarray(a), np.asarray(b)))
    return bool(a == b)


class CParams:
    """Base of the parameter dataclasses (C struct ``_ctype``)."""

    _ctype: ClassVar[str] = ""
    _defaults_fn: ClassVar[str] = ""
    _nested: ClassVar[dict[str, type]] = {}
    _arrays: ClassVar[tuple[str, ...]] = ()

    def __post_init__(self) -> None:
        names = [f.name for f in dataclasses.fields(self)]  # type: ignore[arg-type]
        missing = [n for n in names if getattr(self, n) is C_DEFAULT]
        if missing:
            defaults = self._c_defaults()
            for n in missing:
                sub = self._nested.get(n)
                v = defaults[n]
                setattr(self, n, dataclass_from_dict(sub, v) if sub is not None else v)
        self._normalise()

    def _c_defaults(self) -> dict[str, Any]:
        b = load("double")
        p = b.ffi.new(f"{self._ctype} *")
        getattr(b.lib, self._defaults_fn)(p)
        return struct_to_dict(b.ffi, p[0], self._ctype)

    def _normalise(self) -> None:
        b = None
        for f in dataclasses.fields(self):  # type: ignore[arg-type]
            v = getattr(self, f.name)
            if f.name in self._arrays:
                setattr(self, f.name, np.array(v, dtype=np.float64).ravel())
            elif f.name in _ENUM_FIELDS and isinstance(v, str):
                b = b or load("double")
                ctype, prefix = _ENUM_FIELDS[f.name]
                setattr(self, f.name, resolve_enum(b.ffi, ctype, prefix, v))
            elif f.name in self._nested and isinstance(v, dict):
                setattr(self, f.name, self._nested[f.name](**v))

    def to_dict(self) -> dict[str, Any]:
        """Plain dict (nested sets as dicts, arrays as lists)."""
        out: dict[str, Any] = {}
        for f in dataclasses.fields(self):  # type: ignore[arg-type]
            v = getattr(self, f.name)
            if isinstance(v, CParams):
                out[f.name] = v.to_dict()
            elif isinstance(v, np.ndarray):
                out[f.name] = v.tolist()
            else:
                out[f.name] = v
        return out

    def __eq__(self, other: object) -> bool:
        if type(other) is not type(self):
            return NotImplemented
        return all(
            _eq(getattr(self, f.name), getattr(other, f.name))
            for f in dataclasses.fields(self)  # type: ignore[arg-type]
        )

    __hash__ = None  # type: ignore[assignment]


@dataclass(eq=False)
class FrictionParams(CParams):
    """Friction law of the friction element (C ``ss_fric_params``).

    The element's torque is ``r_eff * mu(w) * normal`` (pad radius x pad force on
    the rig, bit radius x weight on bit on a drill string).

    Attributes:
        law: ``ss_fric_law``: coulomb, viscous, stribeck, piecewise, lugre or
            elastoplastic.
        n_points: piecewise: points used, 2..SS_PWL_MAX.
        mu_s: static coefficient, -.
        mu_c: kinetic (Coulomb) coefficient, -.
        w_s: Stribeck speed, rad/s.
        delta: Stribeck exponent, - (1: exponential decay, 2: Gaussian).
        mu_v: viscous coefficient, s/rad (added to every law).
        pw_w: piecewise: slip speeds, rad/s, pw_w[0] = 0, ascending (SS_PWL_MAX values).
        pw_mu: piecewise: mu at those speeds, -; pw_mu[0] is the static value.
        sigma0: LuGre bristle stiffness, 1/rad.
        sigma1: LuGre bristle damping, s/rad.

    Defaults: ``ss_fric_defaults(p, law)`` for the given ``law`` (Stribeck when
    ``law`` is left out).
    """

    _ctype: ClassVar[str] = "ss_fric_params"
    _arrays: ClassVar[tuple[str, ...]] = ("pw_w", "pw_mu")

    law: int = C_DEFAULT
    n_points: int = C_DEFAULT
    mu_s: float = C_DEFAULT
    mu_c: float = C_DEFAULT
    w_s: float = C_DEFAULT
    delta: float = C_DEFAULT
    mu_v: float = C_DEFAULT
    pw_w: np.ndarray = C_DEFAULT
    pw_mu: np.ndarray = C_DEFAULT
    sigma0: float = C_DEFAULT
    sigma1: float = C_DEFAULT

    def _c_defaults(self) -> dict[str, Any]:
        b = load("double")
        law = self.law
        if law is C_DEFAULT:
            law = b.lib.SS_FRIC_STRIBECK
        elif isinstance(law, str):
            law = resolve_enum(b.ffi, "ss_fric_law", "SS_FRIC_", law)
        p = b.ffi.new("ss_fric_params *")
        b.lib.ss_fric_defaults(p, int(law))
        return struct_to_dict(b.ffi, p[0], self._ctype)


@dataclass(eq=False)
class RigParams(CParams):
    """The reduced-scale rig (C ``ss_rig_params``): DC motor -> shaft 1 -> rotor 2
    -> shaft 2 -> rotor 1 with the brake pad on rotor 1. Inputs: duty -1..1 and
    pad normal force, N.

    Attributes:
        motor_R: armature resistance, ohm.
        motor_L: armature inductance, H.
        motor_Ke: back-EMF constant at the output shaft, V s/rad.
        motor_Kt: torque constant at the output shaft, N m/A.
        v_supply: H-bridge supply, V.
        J_motor: motor (reflected through its gearbox) + coupling, kg m^2.
        J_rotor2: intermediate rotor, kg m^2.
        J_rotor1: end rotor carrying the brake disc, kg m^2.
        k_shaft1: shaft segment motor -> rotor 2, N m/rad.
        c_shaft1: its structural damping, N m s/rad.
        k_shaft2: shaft segment rotor 2 -> rotor 1, N m/rad.
        c_shaft2: its structural damping, N m s/rad.
        b_motor, b_rotor2, b_rotor1: bearing viscous losses, N m s/rad.
        tc_motor, tc_rotor2, tc_rotor1: bearing Coulomb losses, N m.
        r_brake: effective pad radius, m.
        normal_max: largest pad normal force, N.
        w_max: largest rotor speed, rad/s.
        fric: pad friction law (FrictionParams).
    """

    _ctype: ClassVar[str] = "ss_rig_params"
    _defaults_fn: ClassVar[str] = "ss_rig_defaults"
    _nested: ClassVar[dict[str, type]] = {"fric": FrictionParams}

    motor_R: float = C_DEFAULT
    motor_L: float = C_DEFAULT
    motor_Ke: float = C_DEFAULT
    motor_Kt: float = C_DEFAULT
    v_supply: float = C_DEFAULT
    J_motor: float = C_DEFAULT
    J_rotor2: float = C_DEFAULT
    J_rotor1: float = C_DEFAULT
    k_shaft1: float = C_DEFAULT
    c_shaft1: float = C_DEFAULT
    k_shaft2: float = C_DEFAULT
    c_shaft2: float = C_DEFAULT
    b_motor: float = C_DEFAULT
    b_rotor2: float = C_DEFAULT
    b_rotor1: float = C_DEFAULT
    tc_motor: float = C_DEFAULT
    tc_rotor2: float = C_DEFAULT
    tc_rotor1: float = C_DEFAULT
    r_brake: float = C_DEFAULT
    normal_max: float = C_DEFAULT
    w_max: float = C_DEFAULT
    fric: FrictionParams = C_DEFAULT


@dataclass(eq=False)
class DS2Params(CParams):
    """Full-scale 2-DOF drill string (C ``ss_ds2_params``): top drive and
    bottom-hole assembly joined by the drill pipe's torsional spring. With
    ``drive = SS_DRIVE_SPEED`` the top drive turns at the set-point (J_td, b_td
    unused); with ``SS_DRIVE_PI`` a speed PI drives it. Inputs: surface speed,
    rad/s, and weight on bit, N.

    Attributes:
        drive: ``ss_drive_kind``: speed or pi.
        J_td: top drive / rotary table, kg m^2.
        J_bha: bottom-hole assembly, kg m^2.
        k: drill pipe torsional stiffness, N m/rad.
        c: drill pipe torsional damping, N m s/rad.
        b_td: top drive viscous loss, N m s/rad.
        b_bha: BHA viscous loss (mud), N m s/rad.
        r_bit: bit radius, m (torque on bit = r_bit * mu * WOB).
        pi_kp: PI proportional gain, N m s/rad.
        pi_ki: PI integral gain, N m/rad.
        pi_tmax: PI torque limit, N m.
        wob_max: largest weight on bit, N.
        w_max: largest speed, rad/s.
        fric: bit-rock friction law (FrictionParams).
    """

    _ctype: ClassVar[str] = "ss_ds2_params"
    _defaults_fn: ClassVar[str] = "ss_ds2_defaults"
    _nested: ClassVar[dict[str, type]] = {"fric": FrictionParams}

    drive: int = C_DEFAULT
    J_td: float = C_DEFAULT
    J_bha: float = C_DEFAULT
    k: float = C_DEFAULT
    c: float = C_DEFAULT
    b_td: float = C_DEFAULT
    b_bha: float = C_DEFAULT
    r_bit: float = C_DEFAULT
    pi_kp: float = C_DEFAULT
    pi_ki: float = C_DEFAULT
    pi_tmax: float = C_DEFAULT
    wob_max: float = C_DEFAULT
    w_max: float = C_DEFAULT
    fric: FrictionParams = C_DEFAULT


@dataclass(eq=False)
class DSNParams(CParams):
    """Full-scale N-DOF drill string lumped from geometry (C ``ss_dsn_params``):
    drill pipe then BHA, ``n_dof`` inertias (plus the kinematic top drive with
    SS_DRIVE_SPEED; with SS_DRIVE_PI the top drive is inertia 0). Elements are
    split between pipe and BHA in proportion to length (at least one each); each
    element's inertia is shared half-and-half between its end nodes.

    Attributes:
        drive: ``ss_drive_kind``: speed or pi.
        n_dof: lumped inertias, 2..SS_MAX_DOF (3.. with the PI drive).
        L_pipe, od_pipe, id_pipe: drill pipe length, outer and inner diameter, m.
        L_bha, od_bha, id_bha: BHA length, outer and inner diameter, m.
        shear_modulus: G, Pa.
        density: rho, kg/m^3.
        beta: stiffness-proportional damping c = beta k, s.
        b_per_length: viscous drag of the mud on the string, N m s/rad per m.
        J_td: top drive (PI drive), kg m^2.
        b_td: top drive viscous loss, N m s/rad.
        r_bit: bit radius, m.
        pi_kp, pi_ki, pi_tmax: PI gains N m s/rad, N m/rad and torque limit N m.
        wob_max: largest weight on bit, N.
        w_max: largest speed, rad/s.
        fric: bit-rock friction law (FrictionParams).
    """

    _ctype: ClassVar[str] = "ss_dsn_params"
    _defaults_fn: ClassVar[str] = "ss_dsn_defaults"
    _nested: ClassVar[dict[str, type]] = {"fric": FrictionParams}

    drive: int = C_DEFAULT
    n_dof: int = C_DEFAULT
    L_pipe: float = C_DEFAULT
    od_pipe: float = C_DEFAULT
    id_pipe: float = C_DEFAULT
    L_bha: float = C_DEFAULT
    od_bha: float = C_DEFAULT
    id_bha: float = C_DEFAULT
    shear_modulus: float = C_DEFAULT
    density: float = C_DEFAULT
    beta: float = C_DEFAULT
    b_per_length: float = C_DEFAULT
    J_td: float = C_DEFAULT
    b_td: float = C_DEFAULT
    r_bit: float = C_DEFAULT
    pi_kp: float = C_DEFAULT
    pi_ki: float = C_DEFAULT
    pi_tmax: float = C_DEFAULT
    wob_max: float = C_DEFAULT
    w_max: float = C_DEFAULT
    fric: FrictionParams = C_DEFAULT


@dataclass(eq=False)
class ChainParams(CParams):
    """The torsional chain every model is (C ``ss_chain_params``)::

        driver ==k0== J0 ==k1== J1 == ... ==k(n-1)== J(n-1) ]| friction element

    Spring j (k[j], c[j]) joins inertia j-1 to inertia j; spring 0 exists only
    with the ideal speed drive. Arrays hold the first ``n`` entries (the C arrays
    are SS_MAX_DOF long, the rest is zero). Defaults: the chain C builds from the
    default rig (``ss_rig_chain`` of ``ss_rig_defaults``).

    Attributes:
        n: inertias, 1..SS_MAX_DOF.
        drive: ``ss_drive_kind``: speed, torque, pi or dcmotor.
        J: inertias, kg m^2.
        k: spring stiffnesses, N m/rad (k[0]: speed drive only).
        c: spring damping, N m s/rad.
        b: bearing viscous losses, N m s/rad.
        tc: bearing Coulomb losses, N m.
        motor_R, motor_L, motor_Ke, motor_Kt, v_supply: DC motor: ohm, H, V s/rad,
            N m/A, V.
        pi_kp, pi_ki, pi_tmax: speed PI: N m s/rad, N m/rad, N m.
        r_eff: friction element radius, m (torque = r_eff * mu * F_normal).
        normal_max: largest normal force accepted, N.
        w_max: largest speed the model is meant for, rad/s.
        fric: friction law (FrictionParams).
    """

    _ctype: ClassVar[str] = "ss_chain_params"
    _nested: ClassVar[dict[str, type]] = {"fric": FrictionParams}
    _arrays: ClassVar[tuple[str, ...]] = ("J", "k", "c", "b", "tc")

    n: int = C_DEFAULT
    drive: int = C_DEFAULT
    J: np.ndarray = C_DEFAULT
    k: np.ndarray = C_DEFAULT
    c: np.ndarray = C_DEFAULT
    b: np.ndarray = C_DEFAULT
    tc: np.ndarray = C_DEFAULT
    motor_R: float = C_DEFAULT
    motor_L: float = C_DEFAULT
    motor_Ke: float = C_DEFAULT
    motor_Kt: float = C_DEFAULT
    v_supply: float = C_DEFAULT
    pi_kp: float = C_DEFAULT
    pi_ki: float = C_DEFAULT
    pi_tmax: float = C_DEFAULT
    r_eff: float = C_DEFAULT
    normal_max: float = C_DEFAULT
    w_max: float = C_DEFAULT
    fric: FrictionParams = C_DEFAULT

    def _c_defaults(self) -> dict[str, Any]:
        b = load("double")
        rig = b.ffi.new("ss_rig_params *")
        b.lib.ss_rig_defaults(rig)
        chain = b.ffi.new("ss_chain_params *")
        fault = b.ffi.new("ss_fault *")
        if b.lib.ss_rig_chain(rig, chain, fault) != 0:  # pragma: no cover - C defaults invalid
            raise RuntimeError("the C rig defaults do not build a chain")
        d = struct_to_dict(b.ffi, chain[0], self._ctype)
        n = int(self.n) if self.n is not C_DEFAULT else int(d["n"])
        for name in self._arrays:
            d[name] = d[name][:n]
        return d


@dataclass(eq=False)
class SimSettings(CParams):
    """Integration settings (C ``ss_sim_settings``).

    Attributes:
        h: fixed step, s (at most Model.max_stable_step()).
        integrator: ``ss_integrator``: euler (semi-implicit) or rk4.
        stick_mode: ``ss_stick_mode``: switch (Karnopp stick) or tanh (smoothed).
        tanh_eps: smoothing speed of the tanh mode, rad/s.
        w_eps: bearing Coulomb losses are linear within +-w_eps, rad/s.
    """

    _ctype: ClassVar[str] = "ss_sim_settings"
    _defaults_fn: ClassVar[str] = "ss_sim_defaults"

    h: float = C_DEFAULT
    integrator: int = C_DEFAULT
    stick_mode: int = C_DEFAULT
    tanh_eps: float = C_DEFAULT
    w_eps: float = C_DEFAULT


#: C struct of each parameter class (for tests and the binding).
C_STRUCTS: dict[type, str] = {
    FrictionParams: "ss_fric_params",
    RigParams: "ss_rig_params",
    DS2Params: "ss_ds2_params",
    DSNParams: "ss_dsn_params",
    ChainParams: "ss_chain_params",
    SimSettings: "ss_sim_settings",
}

#: Set name used in ParameterError.field (from the ss_field enum) -> class.
FIELD_SETS: dict[str, type] = {
    "rig": RigParams,
    "ds2": DS2Params,
    "dsn": DSNParams,
    "fric": FrictionParams,
    "chain": ChainParams,
    "sim": SimSettings,
}

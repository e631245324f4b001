"""Thin typed wrapper of the C model (sim_c) through the cffi binding.

Example::

    from stickslip.sim import Model, RigParams, SimSettings

    m = Model(RigParams(), SimSettings(h=2e-4), precision="double")
    m.set_input(0.38, 7.5)              # duty, pad normal force (N)
    rec = m.run(50_000, record_every=10)
    rec["t"], rec["w"][:, -1]           # time (s), speed of rotor 1 (rad/s)

Validation errors of the C code become :class:`ParameterError`.
"""

from __future__ import annotations

import copy
import dataclasses
from typing import Any

import numpy as np

from ._binding import Binding, dataclass_from_dict, enum_name, fill_struct, load, struct_to_dict
from .params import (
    C_DEFAULT,
    C_STRUCTS,
    FIELD_SETS,
    ChainParams,
    CParams,
    DS2Params,
    DSNParams,
    FrictionParams,
    RigParams,
    SimSettings,
)

__all__ = [
    "C_DEFAULT",
    "ChainParams",
    "DS2Params",
    "DSNParams",
    "FrictionParams",
    "Model",
    "ParameterError",
    "RigParams",
    "SimSettings",
    "field_name",
]

# params class -> C function building the chain from it
_CHAIN_FN: dict[type, str] = {
    RigParams: "ss_rig_chain",
    DS2Params: "ss_ds2_chain",
    DSNParams: "ss_dsn_chain",
}
_INPUT_FIELDS = ("u", "normal")


class ParameterError(ValueError):
    """A parameter, setting or input rejected by the C validation.

    Attributes:
        code: the ss_err enum name, e.g. ``"SS_E_INERTIA"``.
        field: dotted field name derived from the ss_field enum name
            (SS_F_RIG_J_MOTOR -> ``"rig.J_motor"``), None for SS_F_NONE.
        index: element index for array fields (inertia, spring, table point).
        lo, hi: allowed range, lo <= value <= hi (as the C code holds them).
        value: the rejected value when it is known, else None.
    """

    def __init__(
        self,
        code: str,
        field: str | None,
        index: int,
        lo: float,
        hi: float,
        value: float | None = None,
        array: bool = False,
    ) -> None:
        self.code = code
        self.field = field
        self.index = index
        self.lo = lo
        self.hi = hi
        self.value = value
        label = field if field is not None else "parameter"
        if array:
            label += f"[{index}]"
        val = f" = {value:g}" if isinstance(value, (int, float)) else ""
        super().__init__(f"{label}{val} is out of range [{lo:g}, {hi:g}] ({code})")


def field_name(c_name: str) -> str | None:
    """Dotted field name of an ss_field enum name: SS_F_RIG_J_MOTOR -> "rig.J_motor".

    The member is matched case-insensitively against the dataclass field names
    of the set (rig, ds2, dsn, fric, chain, sim; input: u, normal)."""
    if c_name in ("SS_F_NONE", "SS_F_COUNT") or not c_name.startswith("SS_F_"):
        return None
    set_tok, _, member = c_name[len("SS_F_") :].partition("_")
    set_name = set_tok.lower()
    cls = FIELD_SETS.get(set_name)
    names = [f.name for f in dataclasses.fields(cls)] if cls else list(_INPUT_FIELDS)
    for n in names:
        if n.lower() == member.lower():
            return f"{set_name}.{n}"
    return f"{set_name}.{member.lower()}"


def _lookup(obj: Any, member: str, index: int) -> tuple[float | None, bool]:
    """(value, is_array) of obj.member[index]; (None, False) if unknown."""
    if obj is None:
        return None, False
    v = obj.get(member) if isinstance(obj, dict) else getattr(obj, member, None)
    if v is None or isinstance(v, CParams):
        return None, False
    if isinstance(v, np.ndarray):
        return (float(v[index]) if index < v.size else None), True
    try:
        return float(v), False
    except (TypeError, ValueError):
        return None, False


class Model:
    """One instance of the C model (``ss_model``) built from a parameter set.

    Args:
        params: RigParams, DS2Params, DSNParams or ChainParams (copied).
        settings: integration settings; SimSettings() (the C defaults) if None.
        precision: ``"float"`` (the board's arithmetic, bit-comparable) or
            ``"double"``.

    Raises:
        ParameterError: the C validation rejected a parameter or the step.
    """

    def __init__(
        self,
        params: RigParams | DS2Params | DSNParams | ChainParams,
        settings: SimSettings | None = None,
        precision: str = "double",
    ) -> None:
        self._b: Binding = load(precision)
        self.params = copy.deepcopy(params)
        self.settings = copy.deepcopy(settings) if settings is not None else SimSettings()
        ffi, lib = self._b.ffi, self._b.lib
        self._fault = ffi.new("ss_fault *")
        self._chain_c = ffi.new("ss_chain_params *")
        self._settings_c = ffi.new("ss_sim_settings *")
        self._m = ffi.new("ss_model *")
        fill_struct(ffi, self._settings_c, self.settings)
        if isinstance(self.params, ChainParams):
            fill_struct(ffi, self._chain_c, self.params)
        else:
            fn = _CHAIN_FN.get(type(self.params))
            if fn is None:
                raise TypeError(f"unsupported parameter set {type(self.params).__name__}")
            cp = ffi.new(f"{C_STRUCTS[type(self.params)]} *")
            fill_struct(ffi, cp, self.params)
            self._check(getattr(lib, fn)(cp, self._chain_c, self._fault))
        self._check(lib.ss_model_init(self._m, self._chain_c, self._settings_c, self._fault))

    # ---- errors -------------------------------------------------------------

    def _sets(self, inputs: dict[str, float] | None = None) -> dict[str, Any]:
        p = self.params
        sets: dict[str, Any] = {"sim": self.settings, "fric": getattr(p, "fric", None)}
        for name, cls in FIELD_SETS.items():
            if isinstance(p, cls):
                sets[name] = p
        if "chain" not in sets:
            sets["chain"] = self.chain
        if inputs is not None:
            sets["input"] = inputs
        return sets

    def _error(self, inputs: dict[str, float] | None = None) -> ParameterError:
        ffi, f = self._b.ffi, self._fault
        code = enum_name(ffi, "ss_err", f.code)
        name = field_name(enum_name(ffi, "ss_field", f.field))
        value, array = None, False
        if name is not None:
            set_name, member = name.split(".", 1)
            sets = self._sets(inputs)
            value, array = _lookup(sets.get(set_name), member, int(f.index))
            if value is None and isinstance(self.params, ChainParams):
                value, array = _lookup(self.params, member, int(f.index))
        return ParameterError(code, name, int(f.index), float(f.lo), float(f.hi), value, array)

    def _check(self, rc: int, inputs: dict[str, float] | None = None) -> None:
        if rc != 0:
            raise self._error(inputs)

    # ---- properties ---------------------------------------------------------

    @property
    def precision(self) -> str:
        return self._b.precision

    @property
    def ffi(self) -> Any:
        """The cffi ffi of this model's precision (advanced use)."""
        return self._b.ffi

    @property
    def lib(self) -> Any:
        """The cffi lib of this model's precision (advanced use)."""
        return self._b.lib

    @property
    def cdata(self) -> Any:
        """The underlying ``ss_model *`` (advanced use)."""
        return self._m

    @property
    def chain(self) -> ChainParams:
        """The chain C built from the parameters (arrays of length n)."""
        d = struct_to_dict(self._b.ffi, self._chain_c[0], "ss_chain_params")
        n = int(d["n"])
        for name in ChainParams._arrays:
            d[name] = d[name][:n]
        return dataclass_from_dict(ChainParams, d)

    @property
    def n(self) -> int:
        """Number of inertias."""
        return int(self._m.n)

    @property
    def nx(self) -> int:
        """Length of the state vector, 2 n + 4."""
        return 2 * self.n + 4

    @property
    def h(self) -> float:
        """Step of the model, s (as the C model holds it)."""
        return float(self._m.h)

    @property
    def steps(self) -> int:
        return int(self._m.steps)

    @property
    def time(self) -> float:
        """steps * h, s."""
        return self.steps * self.h

    @property
    def stuck(self) -> bool:
        """The last inertia is held by static friction."""
        return bool(self._m.stuck)

    @property
    def turns(self) -> int:
        return int(self._m.turns)

    @property
    def u(self) -> float:
        return float(self._m.u)

    @property
    def normal(self) -> float:
        return float(self._m.normal)

    @property
    def state(self) -> np.ndarray:
        """Copy of the state x (length 2n + 4; layout in ss_model.h): twists
        x[0:n] (rad), speeds x[n:2n] (rad/s), current x[2n] (A), PI integral
        x[2n+1] (rad), LuGre z x[2n+2] (rad), last angle x[2n+3] (rad, wrapped)."""
        return np.array(self._b.ffi.unpack(self._m.x, self.nx), dtype=np.float64)

    @state.setter
    def state(self, x: np.ndarray) -> None:
        arr = np.asarray(x, dtype=np.float64).ravel()
        if arr.size != self.nx:
            raise ValueError(f"state has {self.nx} entries, not {arr.size}")
        for i, v in enumerate(arr):
            self._m.x[i] = float(v)

    def load_state(self, x: np.ndarray, *, stuck: bool, slip_dir: int, turns: int,
                   steps: int | None = None) -> None:
        """Put the model exactly where another instance was (e.g. the board in HIL
        mode): state x, stick flags, turn count and, if given, the step counter."""
        self.state = x
        self._m.stuck = int(bool(stuck))
        self._m.slip_dir = int(slip_dir)
        self._m.turns = int(turns)
        if steps is not None:
            self._m.steps = int(steps)

    def encoder_count(self, j: int, cpr: int) -> int:
        """What an ideal x4 encoder with cpr counts/rev on inertia j reads
        (ss_model_encoder_count: the board's synthesized encoder in HIL mode)."""
        if not 0 <= j < self.n:
            raise IndexError(j)
        return int(self._b.lib.ss_model_encoder_count(self._m, j, int(cpr)))

    # ---- operations ---------------------------------------------------------

    def reset(self) -> None:
        """Zero the state, inputs and counters (re-initialise the C model)."""
        self._check(
            self._b.lib.ss_model_init(self._m, self._chain_c, self._settings_c, self._fault)
        )

    def set_input(self, u: float, normal: float) -> None:
        """Drive input u (duty -1..1, speed rad/s or torque N m, see ss_drive_kind)
        and normal force / weight on bit (N, 0..normal_max). Rejected inputs
        raise ParameterError and leave the model unchanged."""
        rc = self._b.lib.ss_model_set_input(self._m, float(u), float(normal), self._fault)
        self._check(rc, {"u": float(u), "normal": float(normal)})

    def set_play(self, play: float) -> None:
        """Free play (total, rad, 0..SS_PLAY_MAX) in spring 1, the coupling
        between inertias 0 and 1 (ss_model_set_play): a backlash. Rejected values
        raise ParameterError and leave the model unchanged."""
        rc = self._b.lib.ss_model_set_play(self._m, float(play), self._fault)
        self._check(rc, {"play": float(play), "n": self.n})

    def step(self) -> None:
        """Advance one step h."""
        self._b.lib.ss_model_step(self._m)

    def advance(self, n_steps: int) -> None:
        """Advance n_steps without recording."""
        self._b.lib.ss_model_run(self._m, int(n_steps))

    def run_inputs(self, u: np.ndarray, normal: np.ndarray, every: int
                   ) -> tuple[np.ndarray, np.ndarray]:
        """Hold inputs (u[k], normal[k]) for ``every`` steps each, in C; return the
        speeds of all inertias after each sample ((K, n), rad/s) and the stick
        flag ((K,), bool). A refused input raises ParameterError naming the
        sample; the samples before it have run."""
        if every < 1:
            raise ValueError("every must be >= 1")
        out = self.run_modified(u, normal, every, 0.0)
        return out["w"], out["stuck"]

    def run_modified(self, u: np.ndarray, normal: np.ndarray, every: int,
                     sample_dt: float, *, pos_amp: float = 0.0, pos_phase: float = 0.0,
                     pos_add: float = 0.0, dir_asym: float = 0.0, drift_rate: float = 0.0,
                     drift_step: float = 0.0, drift_tau: float = 0.0,
                     mem_tau: float = 0.0, pos_harmonics: tuple[float, float, float, float]
                     = (0.0, 0.0, 0.0, 0.0), pos_add2: tuple[float, float] = (0.0, 0.0),
                     reset_at: np.ndarray | None = None,
                     reset_state: np.ndarray | None = None,
                     sensed: int | None = None,
                     r_scale: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """As :meth:`run_inputs`, with each sample's normal force scaled from the
        state at its start (ss_host_run_modified): plus pos_add cos(theta -
        pos_phase) + a2 cos 2 theta + b2 sin 2 theta N (``pos_add2`` = (a2, b2))
        of the last inertia's angle, times 1 + pos_amp cos(theta -
        pos_phase) + c2 cos 2 theta + s2 sin 2 theta + c3 cos 3 theta + s3 sin 3
        theta (``pos_harmonics`` = (c2, s2, c3, s3)), 1 +- dir_asym by its
        direction, 1 + drift_rate t + drift_step
        exp(-t / drift_tau) (t in s, sample_dt per sample; no step for drift_tau
        0), and, with mem_tau > 0, the sliding curve's ratio at a lagged slip
        speed to the present one (friction with memory). Friction
        effects the chain does not have, tried at the sample rate (the
        diagnosis' candidates).

        Multiple shooting: before sample ``reset_at[i]`` (ascending) the state
        is restarted from ``reset_state[i]`` = (first inertia's speed, the
        sensed inertia's speed, twist from the first to the sensed inertia,
        the sensed inertia's unwrapped angle), NaN keeping that state; the
        spring into the sensed inertia takes up the twist beyond the other
        springs'. ``sensed`` (1..n-1, default the last): the inertia the
        measured state is of; those beyond it keep their speeds relative to it
        and their twists (a friction body behind a compliance).

        ``r_scale`` (K,): each sample's armature resistance as a factor of the
        model's motor_R (a winding that warms; None: constant).

        Returns w (K, n) rad/s, stuck (K,), theta (K,) rad, twist (K, n) rad."""
        u = np.ascontiguousarray(u, dtype=np.float64)
        r_at = np.ascontiguousarray(np.zeros(0) if reset_at is None else reset_at, dtype=np.uint32)
        r_x = np.ascontiguousarray(np.zeros((0, 4)) if reset_state is None else reset_state,
                                   dtype=np.float64)
        if r_x.shape != (r_at.size, 4) or np.any(np.diff(r_at.astype(np.int64)) <= 0):
            raise ValueError("reset_state must be (len(reset_at), 4), reset_at ascending")
        sensed = self.n - 1 if sensed is None else sensed
        if not 1 <= sensed <= self.n - 1:
            raise ValueError(f"sensed = {sensed}: allowed 1..{self.n - 1} (an inertia after "
                             "the first)")
        normal = np.ascontiguousarray(np.broadcast_to(normal, u.shape), dtype=np.float64)
        ffi, lib = self._b.ffi, self._b.lib
        if r_scale is None:
            r_ptr = ffi.NULL
        else:
            r_scale = np.ascontiguousarray(r_scale, dtype=np.float64)
            if r_scale.shape != u.shape or not np.all(np.isfinite(r_scale)) \
                    or np.any(r_scale <= 0.0):
                raise ValueError(f"r_scale must be {u.shape[0]} finite factors > 0")
            r_ptr = ffi.cast("double *", r_scale.ctypes.data)
        fx = ffi.new("ss_host_fric_mod *", {"pos_amp": pos_amp, "pos_phase": pos_phase,
                                             "pos_add": pos_add, "dir_asym": dir_asym,
                                             "drift_rate": drift_rate, "drift_step": drift_step,
                                             "drift_tau": drift_tau, "mem_tau": mem_tau,
                                             "pos_c2": pos_harmonics[0],
                                             "pos_s2": pos_harmonics[1],
                                             "pos_c3": pos_harmonics[2],
                                             "pos_s3": pos_harmonics[3],
                                             "pos_add_c2": pos_add2[0],
                                             "pos_add_s2": pos_add2[1]})
        k = u.size
        w = np.zeros((k, self.n))
        twist = np.zeros((k, self.n))
        theta = np.zeros(k)
        stuck = np.zeros(k, dtype=np.uint8)
        bad = lib.ss_host_run_modified(self._m, k, int(every), ffi.cast("double *", u.ctypes.data),
                                       ffi.cast("double *", normal.ctypes.data), fx,
                                       float(sample_dt),
                                       ffi.cast("uint32_t *", r_at.ctypes.data),
                                       ffi.cast("double *", r_x.ctypes.data), int(r_at.size),
                                       int(sensed), r_ptr,
                                       ffi.cast("double *", w.ctypes.data),
                                       ffi.cast("uint8_t *", stuck.ctypes.data),
                                       ffi.cast("double *", theta.ctypes.data),
                                       ffi.cast("double *", twist.ctypes.data))
        if bad >= 0:
            try:
                self.set_input(float(u[bad]), float(normal[bad]))
            except ParameterError as e:
                e.add_note(f"at sample {bad}")
                raise
        return {"w": w, "stuck": stuck.astype(bool), "theta": theta, "twist": twist}

    def run(self, n_steps: int, record_every: int = 1) -> dict[str, np.ndarray]:
        """Advance n_steps, recording after every ``record_every``-th step.

        The stepping and the copies run in C (ss_model_run in chunks of
        record_every). Steps beyond the last full chunk run unrecorded.

        Returns a dict of numpy arrays (R records, all float64 except where noted):
            t: time, s (steps * h); steps: step counter (uint32);
            w: (R, n) speeds of the inertias, rad/s; w_last: (R,) last inertia;
            phi: (R, n) twists, rad (phi[:, 0] only with the speed drive);
            theta: angle of the last inertia, rad (unwrapped with the turn count);
            current: motor current, A; pi_int: PI speed-error integral, rad;
            z: LuGre bristle deflection, rad; stuck: (R,) bool;
            friction_torque: friction element torque on the last inertia, N m;
            x: (R, 2n+4) full state.
        """
        if n_steps < 0 or record_every < 1:
            raise ValueError("n_steps must be >= 0 and record_every >= 1")
        ffi, lib, n, nx = self._b.ffi, self._b.lib, self.n, self.nx
        n_rec = int(n_steps) // int(record_every)
        dt = np.float64 if self.precision == "double" else np.float32
        xs = np.zeros((n_rec, nx), dtype=dt)
        stuck = np.zeros(n_rec, dtype=np.uint8)
        tf = np.zeros(n_rec, dtype=dt)
        turns = np.zeros(n_rec, dtype=np.int32)
        steps = np.zeros(n_rec, dtype=np.uint32)
        if n_rec:
            lib.ss_host_record(
                self._m,
                n_rec,
                int(record_every),
                ffi.from_buffer("ss_real[]", xs),
                ffi.from_buffer("uint8_t[]", stuck),
                ffi.from_buffer("ss_real[]", tf),
                ffi.from_buffer("int32_t[]", turns),
                ffi.from_buffer("uint32_t[]", steps),
            )
        rest = int(n_steps) - n_rec * int(record_every)
        if rest:
            lib.ss_model_run(self._m, rest)
        x = xs.astype(np.float64)
        w = x[:, n : 2 * n]
        return {
            "t": steps.astype(np.float64) * self.h,
            "steps": steps,
            "w": w,
            "w_last": w[:, n - 1].copy(),
            "phi": x[:, :n],
            "theta": x[:, 2 * n + 3] + 2.0 * np.pi * turns,
            "current": x[:, 2 * n].copy(),
            "pi_int": x[:, 2 * n + 1].copy(),
            "z": x[:, 2 * n + 2].copy(),
            "stuck": stuck.astype(bool),
            "friction_torque": tf.astype(np.float64),
            "x": x,
        }

    def natural_freqs(self) -> np.ndarray:
        """Undamped linear natural frequencies of the chain, rad/s, ascending
        (ss_chain_natural_freqs: the drive is the boundary)."""
        buf = self._b.ffi.new("ss_real[]", max(self.n, 1))
        k = self._b.lib.ss_chain_natural_freqs(self._chain_c, buf)
        return np.array([buf[i] for i in range(k)], dtype=np.float64)

    def max_stable_step(self, settings: SimSettings | None = None) -> float:
        """Largest stable step, s, for this chain and these (or the model's) settings."""
        s = self._settings_c
        if settings is not None:
            s = self._b.ffi.new("ss_sim_settings *")
            fill_struct(self._b.ffi, s, settings)
        return float(self._b.lib.ss_chain_max_stable_step(self._chain_c, s))

    def energy(self) -> float:
        """Mechanical energy, kinetic + spring potential, J."""
        return float(self._b.lib.ss_model_energy(self._m))

    def friction_torque(self) -> float:
        """Friction element torque on the last inertia at the current state, N m."""
        return float(self._b.lib.ss_model_friction_torque(self._m))

    def external_torque(self) -> float:
        """Torque on the last inertia from everything but its friction element, N m."""
        return float(self._b.lib.ss_model_external_torque(self._m, self._m.x))

    def angle(self, j: int) -> float:
        """Absolute angle of inertia j, rad."""
        if not 0 <= j < self.n:
            raise IndexError(j)
        return float(self._b.lib.ss_model_angle(self._m, j))

    @property
    def slip_dir(self) -> int:
        """Stick-switch mode of the last step: +1/-1 slipping forward/backward,
        0 held at rest (ss_model.slip_dir)."""
        return int(self._m.slip_dir)

    def deriv(self, x: np.ndarray | None = None, slip_dir: int | None = None) -> np.ndarray:
        """State derivative dx/dt at x (default: the current state) for the
        stick-switch mode slip_dir (+1/-1 slipping, 0 held; default: the model's
        current mode), via ss_model_deriv."""
        ffi, nx = self._b.ffi, self.nx
        xs = self.state if x is None else np.asarray(x, dtype=np.float64).ravel()
        if len(xs) != nx:
            raise ValueError(f"state has {nx} entries, not {len(xs)}")
        xin = ffi.new("ss_real[]", [float(v) for v in xs])
        dx = ffi.new("ss_real[]", nx)
        mode = self.slip_dir if slip_dir is None else int(slip_dir)
        self._b.lib.ss_model_deriv(self._m, xin, mode, dx)
        return np.array(ffi.unpack(dx, nx), dtype=np.float64)

    def __repr__(self) -> str:
        return (
            f"Model({type(self.params).__name__}, n={self.n}, h={self.h:g}, "
            f"precision={self.precision!r}, t={self.time:g})"
        )

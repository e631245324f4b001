"""The virtual rig run directly from the host: the simulated board's plant
(``hil/plant``: sim_c's rig model plus the real-world effects, in C) without
the firmware in between, for datasets that need many runs (estimation tests,
blind checks of the diagnosis).

Inputs are what the Uno would drive: a motor duty (-1..1, the sign picks the
H-bridge direction) and a brake-servo pulse per sample, held over the sample.
Outputs are what its sensors give (encoder counts, the force amplifier voltage
read through a 10-bit ADC) and the plant's true state for checking.

>>> vr = VirtualRig(effects="[sensor]\\nenabled = true\\nnoise_v = 0.01\\n")
>>> run = vr.run(duty=np.full(2000, 0.3), servo_us=np.full(2000, vr.servo_us_for(5.0)))
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ._binding import fill_struct
from .sim import RigParams

COLUMNS = ("t", "theta_motor", "theta_rotor2", "theta_rotor1", "w_motor", "w_rotor2",
           "w_rotor1", "current", "normal", "force_v", "mu_scale", "stuck")
ADC_COUNTS = 1024
ADC_VREF = 5.0


class VirtualRigError(ValueError):
    """A configuration the plant refuses (its message names the key and range)."""


def _lib():
    from . import _plant  # built with the package (setup.py cffi_modules)

    return _plant.ffi, _plant.lib


@dataclass
class VirtualRigRun:
    """One run of the virtual rig, sampled at ``rate_hz``.

    Measured (what a rig's sensors give): ``count_motor``, ``count_rotor1``
    (encoder counts, x4), ``force_adc`` (ADC counts), ``force_n`` (the ADC
    reading through ``force_gain`` N/count, as the firmware reads it). Inputs: ``duty``, ``servo_us``.
    True state (``true_*``): angles rad, speeds rad/s, normal force N, stuck.
    """

    rate_hz: float
    t: np.ndarray
    duty: np.ndarray
    servo_us: np.ndarray
    count_motor: np.ndarray
    count_rotor1: np.ndarray
    cpr_motor: int
    cpr_rotor1: int
    force_adc: np.ndarray
    force_gain: float
    force_n: np.ndarray
    servo_contact_us: float   # pulse at which the pad touches the disc
    true: dict[str, np.ndarray]

    def angle(self, which: str) -> np.ndarray:
        """Encoder angle, rad, at the middle of the count (unbiased quantisation)."""
        c, cpr = ((self.count_motor, self.cpr_motor) if which == "motor"
                  else (self.count_rotor1, self.cpr_rotor1))
        return (c.astype(np.float64) + 0.5) * (2.0 * np.pi / cpr)


class VirtualRig:
    """One plant instance. ``rig``: the true parameters (sim_c defaults if None);
    ``effects``: INI text or a path (hil/plant/README.md), None for all off;
    ``dt``: plant step, s; ``force_gain``: N per ADC count, as the firmware's
    FORCE_GAIN default (the plant's sensor scale matches it)."""

    def __init__(self, rig: RigParams | None = None, effects: str | os.PathLike | None = None,
                 *, dt: float = 1e-4, cpr_motor: int = 2048, cpr_rotor1: int = 2048,
                 force_gain: float = 0.05) -> None:
        ffi, lib = _lib()
        self._ffi, self._lib = ffi, lib
        self.cfg = ffi.new("plant_config *")
        lib.plant_config_defaults(self.cfg)
        if rig is not None:
            rig = dataclasses.replace(rig)
            # the plant's own headroom on the pad force (plant_config_defaults)
            rig.normal_max = max(float(rig.normal_max), float(self.cfg.rig.normal_max))
            fill_struct(ffi, ffi.addressof(self.cfg, "rig"), rig)
        self.cfg.dt = dt
        self.cfg.cpr_motor = cpr_motor
        self.cfg.cpr_rotor1 = cpr_rotor1
        if effects is not None:
            text, name = self._effects_text(effects)
            err = ffi.new("char[]", 512)
            if lib.plant_effects_parse(text.encode(), name.encode(), ffi.addressof(self.cfg, "fx"),
                                       err, 512) != 0:
                raise VirtualRigError(ffi.string(err).decode())
        self.dt = float(dt)
        self.force_gain = float(force_gain)
        self._p = ffi.new("plant *")
        self.reset()

    @staticmethod
    def _effects_text(effects: str | os.PathLike) -> tuple[str, str]:
        if isinstance(effects, Path) or (isinstance(effects, str) and "\n" not in effects
                                          and effects.endswith(".ini")):
            p = Path(effects)
            return p.read_text(), str(p)
        return str(effects), "<effects>"

    def reset(self) -> None:
        """Back to rest at t = 0 (the noise generator restarts from its seed)."""
        err = self._ffi.new("char[]", 512)
        if self._lib.plant_init(self._p, self.cfg, err, 512) != 0:
            raise VirtualRigError(self._ffi.string(err).decode())

    def servo_us_for(self, force_n: float) -> float:
        """Pulse that gives ``force_n`` at rest without effects (the ideal map
        inverted: pad position linear in the pulse, force linear in penetration)."""
        c = self.cfg
        if force_n <= 0.0:
            return float(c.servo_us_released)
        pos_mm = c.pad_contact_mm + force_n / c.pad_k
        if pos_mm > c.pad_travel_mm:
            raise VirtualRigError(f"force_n = {force_n:g}: allowed 0..{self.max_force_n():g} N "
                                  "(the pad's travel)")
        return float(c.servo_us_released + pos_mm / c.pad_travel_mm
                     * (c.servo_us_full - c.servo_us_released))

    def force_for(self, servo_us: np.ndarray) -> np.ndarray:
        """The force a pulse asks for (the ideal map of :meth:`servo_us_for`), N."""
        c = self.cfg
        pos = ((np.asarray(servo_us, float) - c.servo_us_released)
               / (c.servo_us_full - c.servo_us_released) * c.pad_travel_mm)
        return np.clip(pos - c.pad_contact_mm, 0.0, c.pad_travel_mm - c.pad_contact_mm) * c.pad_k

    def max_force_n(self) -> float:
        c = self.cfg
        return float((c.pad_travel_mm - c.pad_contact_mm) * c.pad_k)

    def run(self, duty: np.ndarray, servo_us: np.ndarray, rate_hz: float = 1000.0
            ) -> VirtualRigRun:
        """Continue from the current state for len(duty) samples at ``rate_hz``."""
        duty = np.ascontiguousarray(duty, dtype=np.float64)
        servo = np.ascontiguousarray(np.broadcast_to(servo_us, duty.shape), dtype=np.float64)
        if duty.ndim != 1:
            raise ValueError("duty: a 1-D array of samples")
        bad = ~np.isfinite(duty) | (np.abs(duty) > 1.0)
        if bad.any():
            i = int(np.argmax(bad))
            raise VirtualRigError(f"duty[{i}] = {float(duty[i])!r}: allowed -1..1")
        sub = round(1.0 / (rate_hz * self.dt))
        if sub < 1 or abs(sub * self.dt * rate_hz - 1.0) > 1e-9:
            raise VirtualRigError(f"rate_hz = {rate_hz!r}: allowed a rate whose period is a whole "
                                  f"number of plant steps (dt = {self.dt:g} s)")
        n = duty.size
        out = np.zeros((n, len(COLUMNS)), dtype=np.float64)
        counts = np.zeros((n, 2), dtype=np.int64)
        ffi = self._ffi
        rc = self._lib.plant_host_run(self._p, self.dt, sub, n,
                                      ffi.cast("double *", duty.ctypes.data),
                                      ffi.cast("double *", servo.ctypes.data),
                                      ffi.cast("double *", out.ctypes.data),
                                      ffi.cast("int64_t *", counts.ctypes.data))
        if rc != 0:
            raise VirtualRigError(f"plant step failed ({rc}): dt above the stable step?")
        true = {name: out[:, i].copy() for i, name in enumerate(COLUMNS)}
        adc = np.clip(np.floor(true["force_v"] / ADC_VREF * ADC_COUNTS), 0, ADC_COUNTS - 1)
        return VirtualRigRun(rate_hz, true["t"], duty, servo, counts[:, 0].copy(),
                             counts[:, 1].copy(), int(self.cfg.cpr_motor),
                             int(self.cfg.cpr_rotor1), adc.astype(np.int32),
                             self.force_gain, adc * self.force_gain,
                             self.servo_us_for(0.0) + self.cfg.pad_contact_mm
                             / self.cfg.pad_travel_mm * (self.cfg.servo_us_full
                                                         - self.cfg.servo_us_released), true)


__all__ = ["COLUMNS", "VirtualRig", "VirtualRigError", "VirtualRigRun"]

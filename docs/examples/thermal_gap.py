"""A model that is not ours, diagnosed with stickslip.gap: a heated block.

    C dT/dt = P u - (T - T_amb) / R         u: heater command 0..1, T: temperature

The base model has C and R (bounded); two candidate effects: the heater
saturates above a command (``heater_saturation``), the thermometer reads late
(``sensor_delay``). The model is compared restarted from the measured
temperature every ``shoot_s`` seconds (``predict``, with
:func:`stickslip.gap_shooting.restarted`), and says how it measures
(``synthesize``), so that the noise floor counts what restarting from noisy
readings costs. ``make_runs`` fakes measurements with a sensor delay and
noise; ``python docs/examples/thermal_gap.py [OUT]`` diagnoses them and
writes the report (report.md, figures, diagnosis.json) into OUT.
"""

from __future__ import annotations

import argparse
import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from scipy.ndimage import uniform_filter1d

from stickslip import gap as G
from stickslip import gap_report
from stickslip.gap_shooting import restarted

RATE = 10.0          # samples per second
P_W = 50.0           # heater power at u = 1, W
T_AMB = 20.0         # deg C
#: Restart interval of predict, s: a segment much shorter than the time constant
#: R C (600 s) hardly shows R (the block's gain), and a fit could then trade R
#: for a thermometer's delay.
SHOOT_S = 180.0
READ_S = 5.0         # the restart state: the readings' mean over this long, s


def block_temperature(u: np.ndarray, c: float, r: float, sat: float = 1.0,
                      x0: float = T_AMB) -> np.ndarray:
    """The block's temperature after each sample, from ``x0`` before the
    first: the exact discretisation of the first-order block for a held
    command."""
    a = np.exp(-1.0 / (RATE * r * c))
    t = np.empty(len(u))
    x = x0
    for k, uk in enumerate(np.minimum(u, sat)):
        x = T_AMB + P_W * uk * r + (x - T_AMB - P_W * uk * r) * a
        t[k] = x
    return t


def thermometer(t: np.ndarray, delay_s: float) -> np.ndarray:
    """What the thermometer reads of the temperatures ``t``: ``delay_s`` late,
    a fractional delay (interpolated, so that the fit sees a smooth cost),
    ambient before the block's first sample reaches it."""
    k = np.arange(len(t), dtype=float)
    return np.interp(k - delay_s * RATE, k, t, left=T_AMB)


def simulate(u: np.ndarray, c: float, r: float, sat: float = 1.0, delay_s: float = 0.0
             ) -> np.ndarray:
    """The thermometer's readings of a free run from ambient."""
    return thermometer(block_temperature(u, c, r, sat), delay_s)


@dataclass
class Block:
    """The base model: heat capacity C (J/K) and loss resistance R (K/W)."""

    extra: list[G.Param] = field(default_factory=list)
    name: str = "heated block"
    outputs: tuple[str, ...] = ("T",)
    shoot_s: float = SHOOT_S

    def params(self) -> list[G.Param]:
        return [G.Param("C", 400.0, 100.0, 2000.0, "J/K"),
                G.Param("R", 1.0, 0.2, 5.0, "K/W")] + self.extra

    def simulate(self, values: dict[str, float], run: G.GapRun) -> dict[str, np.ndarray]:
        return {"T": simulate(run.inputs["u"], values["C"], values["R"],
                              values.get("sat", 1.0), values.get("delay_s", 0.0))}

    def predict(self, values: dict[str, float], run: G.GapRun) -> dict[str, np.ndarray]:
        """The thermometer's readings of the block restarted every ``shoot_s``
        from the measured temperature."""
        u, delay_s = run.inputs["u"], values.get("delay_s", 0.0)
        # one reading's noise would be carried through the whole segment: the
        # readings' centred mean (the block hardly bends within READ_S)
        measured = uniform_filter1d(run.outputs["T"], round(READ_S * RATE), mode="nearest")
        samples = np.arange(run.n, dtype=float)

        def step_from(start: int, stop: int, state: np.ndarray | None
                      ) -> tuple[dict[str, np.ndarray], np.ndarray]:
            x0 = T_AMB if state is None else float(state[0])
            t = block_temperature(u[start:stop], values["C"], values["R"],
                                  values.get("sat", 1.0), x0)
            return {"T": t}, t[-1:]

        def state_at(k: int) -> np.ndarray:
            # the block's temperature after sample k - 1 is what the thermometer
            # reads delay_s later; NaN past the run's end (the model carries on)
            return np.interp([k - 1 + delay_s * RATE], samples, measured, right=np.nan)

        t = restarted(step_from, run, self.shoot_s, state_at)["T"]
        return {"T": thermometer(t, delay_s)}

    def synthesize(self, values: dict[str, float], run: G.GapRun,
                   rng: np.random.Generator) -> G.GapRun:
        """A recording the block would make of the run's inputs: its free run
        read with the run's declared thermometer noise."""
        t = self.simulate(values, run)["T"]
        return dataclasses.replace(
            run, outputs={"T": t + run.noise.get("T", 0.0) * rng.standard_normal(run.n)})


@dataclass
class Candidate:
    """An effect = extra parameters the model's simulate() understands."""

    name: str
    description: str
    extra: list[G.Param]

    def params(self) -> list[G.Param]:
        return self.extra

    def extend(self, model: Block) -> Block:
        return dataclasses.replace(model, extra=model.extra + self.extra,
                                   name=f"{model.name} + {self.name}")


CANDIDATES = [
    Candidate("heater_saturation", "the heater gives no more above a command",
              [G.Param("sat", 0.999, 0.3, 1.0)]),
    Candidate("sensor_delay", "the thermometer reads late",
              [G.Param("delay_s", 0.0, 0.0, 60.0, "s")]),
]


def make_runs(n: int = 6, seed: int = 0, delay_s: float = 20.0) -> list[G.GapRun]:
    """'Measurements': C = 500, R = 1.2, a thermometer 20 s late, 0.05 K noise."""
    g = np.random.default_rng(seed)
    runs = []
    for i in range(n):
        u = np.repeat(g.uniform(0.0, 1.0, 6), int(120 * RATE))
        t = simulate(u, 500.0, 1.2, delay_s=delay_s) + g.normal(0.0, 0.05, len(u))
        runs.append(G.GapRun(f"run{i}", RATE, {"u": u}, {"T": t}, noise={"T": 0.05}))
    return runs


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description="diagnose the heated block's faked runs and "
                                             "write the report")
    ap.add_argument("out", nargs="?", type=Path, default=Path("out/examples/thermal_gap"),
                    help="report directory (default: %(default)s)")
    args = ap.parse_args(argv)
    base, runs = Block(), make_runs()
    d = G.diagnose(base, runs, CANDIDATES)
    print(d.summary())
    for c in d.candidates:
        print(f"  {c.name}: shrink {c.shrink:.2f} {c.effect_values}")
    report, _ = gap_report.write(d, base, runs, CANDIDATES, args.out,
                                 title="heated block: sim-to-real gap diagnosis")
    print(f"report: {report}")


if __name__ == "__main__":
    main()

"""A model that is not ours, diagnosed with stickslip.gap: a heated block.

    C dT/dt = P u - (T - T_amb) / R         u: heater command 0..1, T: temperature

The base model has C and R (bounded); two candidate effects: the heater
saturates above a command (``HeaterSaturation``), the thermometer reads late
(``SensorDelay``). ``make_runs`` fakes measurements with a sensor delay and
noise; ``python docs/examples/thermal_gap.py`` diagnoses them.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from stickslip import gap as G

RATE = 10.0          # samples per second
P_W = 50.0           # heater power at u = 1, W
T_AMB = 20.0         # deg C


def simulate(u: np.ndarray, c: float, r: float, sat: float = 1.0, delay_s: float = 0.0
             ) -> np.ndarray:
    """Exact discretisation of the first-order block for a held command."""
    a = np.exp(-1.0 / (RATE * r * c))
    t = np.empty(len(u))
    x = T_AMB
    for k, uk in enumerate(np.minimum(u, sat)):
        x = T_AMB + P_W * uk * r + (x - T_AMB - P_W * uk * r) * a
        t[k] = x
    # a fractional delay (interpolated), so that the fit sees a smooth cost
    k = np.arange(len(t), dtype=float)
    return np.interp(k - delay_s * RATE, k, t, left=T_AMB)


@dataclass
class Block:
    """The base model: heat capacity C (J/K) and loss resistance R (K/W)."""

    extra: list[G.Param] = field(default_factory=list)
    name: str = "heated block"
    outputs: tuple[str, ...] = ("T",)

    def params(self) -> list[G.Param]:
        return [G.Param("C", 400.0, 100.0, 2000.0, "J/K"),
                G.Param("R", 1.0, 0.2, 5.0, "K/W")] + self.extra

    def simulate(self, values: dict[str, float], run: G.GapRun) -> dict[str, np.ndarray]:
        return {"T": simulate(run.inputs["u"], values["C"], values["R"],
                              values.get("sat", 1.0), values.get("delay_s", 0.0))}


@dataclass
class Candidate:
    """An effect = extra parameters the model's simulate() understands."""

    name: str
    description: str
    extra: list[G.Param]

    def params(self) -> list[G.Param]:
        return self.extra

    def extend(self, model: Block) -> Block:
        return Block(model.extra + self.extra, f"{model.name} + {self.name}")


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


if __name__ == "__main__":
    d = G.diagnose(Block(), make_runs(), CANDIDATES)
    print(d.summary())
    for c in d.candidates:
        print(f"  {c.name}: shrink {c.shrink:.2f} {c.effect_values}")

"""Multiple shooting for a model's ``predict`` (:mod:`stickslip.gap`): the model
restarted every ``shoot_s`` seconds from the measured state, so that a fit or a
held-out score compares each segment before the model can drift away from the
run (a phase that wanders, a slow mode that integrates an error).

The user supplies two functions; :func:`restarted` does the bookkeeping (the
segments, the last partial one, states that were not measured):

* ``step_from(start, stop, state)``: the model over samples ``start..stop - 1``
  from ``state`` (None: the model's own initial state, at sample 0); returns
  its outputs over those samples (name -> array of ``stop - start``) and its
  state after the last of them.
* ``state_at(k)``: the measured state before sample ``k`` (at the end of sample
  ``k - 1``), an array shaped as the model's state; NaN where a component was
  not measured (the model carries on with its own), or None for none at all.

Example, a first-order lag restarted from its measured output every 2 s::

    def predict(self, values, run):
        a = np.exp(-1.0 / (run.rate_hz * values["tau"]))
        u, y = run.inputs["u"], run.outputs["y"]

        def step_from(start, stop, state):
            x = 0.0 if state is None else float(state[0])
            out = np.empty(stop - start)
            for j, uj in enumerate(u[start:stop]):
                x = uj + (x - uj) * a
                out[j] = x
            return {"y": out}, np.array([x])

        return restarted(step_from, run, 2.0, lambda k: y[k - 1:k])
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from .gap import GapRun

__all__ = ["StateAt", "StepFrom", "restart_samples", "restarted"]

#: step_from(start, stop, state) -> (outputs over start..stop - 1, state after them)
StepFrom = Callable[[int, int, np.ndarray | None], tuple[dict[str, np.ndarray], np.ndarray]]
#: state_at(k) -> the measured state before sample k (NaN: not measured), or None
StateAt = Callable[[int], np.ndarray | None]


def restart_samples(run: GapRun, shoot_s: float) -> np.ndarray:
    """The samples the model restarts before: every ``shoot_s`` seconds (at
    least every sample) after the first; none for ``shoot_s <= 0`` (a free run)."""
    if shoot_s <= 0:
        return np.zeros(0, dtype=int)
    every = max(1, round(shoot_s * run.rate_hz))
    return np.arange(every, run.n, every)


def restarted(step_from: StepFrom, run: GapRun, shoot_s: float, state_at: StateAt
              ) -> dict[str, np.ndarray]:
    """The model's outputs over ``run``, restarted before each of
    :func:`restart_samples` from ``state_at`` (see the module docstring), the
    segments' outputs concatenated (the last segment may be shorter)."""
    edges = np.concatenate([[0], restart_samples(run, shoot_s), [run.n]])
    pieces: list[dict[str, np.ndarray]] = []
    state: np.ndarray | None = None
    for start, stop in zip(edges[:-1], edges[1:]):
        if start > 0:
            state = _restart_state(state, state_at(int(start)))
        out, state = step_from(int(start), int(stop), state)
        pieces.append(out)
    return {k: np.concatenate([p[k] for p in pieces]) for k in pieces[0]}


def _restart_state(own: np.ndarray, measured: np.ndarray | None) -> np.ndarray:
    """The measured state where it is finite, the model's own elsewhere."""
    own = np.asarray(own, dtype=np.float64)
    if measured is None:
        return own
    measured = np.asarray(measured, dtype=np.float64)
    if measured.shape != own.shape:
        raise ValueError(f"measured state of shape {measured.shape}, the model's is {own.shape}")
    return np.where(np.isfinite(measured), measured, own)

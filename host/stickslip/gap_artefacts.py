"""Sensor artefacts in measured outputs: stretches that are the sensor's, not
the rig's, found so that the diagnosis can report them and leave them out of
its fits and of the Where analysis (:mod:`stickslip.gap_where`).

* spike: at most a few samples far beyond both neighbours on one side (a speed
  from encoder counts over a window cannot jump and fall back within a few
  samples, nor can a pad force);
* rest_oscillation: a reading that oscillates with zero mean while the drive
  input is 0 and the other speeds say the rig is at rest.

Thresholds: :class:`ArtefactLimits`. Pure functions on numpy arrays.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np
from scipy.ndimage import maximum_filter1d, uniform_filter1d

__all__ = ["ARTEFACT_KINDS", "Artefact", "ArtefactLimits", "artefact_mask", "artefacts",
           "mask_artefacts", "true_runs"]

#: The kinds of sensor artefact, in report order.
ARTEFACT_KINDS = ("spike", "rest_oscillation")


def true_runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """The runs [start, end) of True in a boolean array."""
    d = np.diff(np.concatenate([[0], np.asarray(mask).astype(np.int8), [0]]))
    return [(int(a), int(b)) for a, b in zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1))]




@dataclass(frozen=True)
class ArtefactLimits:
    """Thresholds of :func:`artefacts`. A reading's *noise* is the robust sd of
    its successive differences / sqrt 2 (1.4826 x their median absolute
    deviation), its *step* its resolution, the smallest change it makes (a speed
    from encoder counts over 10 ms moves by 0.31 rad/s at 2048 counts/rev, a
    load cell reading by its ADC count, 0.05 N).

    Attributes:
        spike_samples: the longest spike, samples.
        spike_noise: a spike stands out from both neighbouring samples by more
            than this many noise sds of its neighbourhood (its block of block_s
            and the two next to it), ...
        spike_steps: ... than this many steps, ...
        spike_range: ... and than this share of the reading's range (1st to
            99th percentile), for a reading with neither noise nor steps.
        block_s: block of the local noise, s.
        rest_speed_rad_s: a speed is at rest while its RMS over window_s is
            below this (a speed from counts at rest reads 0 or one count).
        input_step: an input steps where it moves by more than this share of its
            range (a force loop's pulse jitter is no step).
        window_s: window of an oscillation's RMS and of a speed at rest, s.
        oscillation_noise, oscillation_steps: an oscillation's RMS over window_s
            reaches this many noise sds (of the whole record) and steps, ...
        oscillation_s: ... for at least this long, s, ...
        crossings: ... with at least this many sign changes ...
        mean_ratio: ... and zero mean: |mean| <= mean_ratio x RMS.
        settle_s: an oscillation at rest is the sensor's when it is the first in
            its rest and starts at least this long into it (a real one, a shaft
            ringing after a release, starts with the input step or the motion
            before the rest), or, for a reading other than a speed, at any time
            while the pad is released (nothing to read).
    """

    spike_samples: int = 3
    spike_noise: float = 8.0
    spike_steps: float = 5.0
    spike_range: float = 0.05
    block_s: float = 0.25
    rest_speed_rad_s: float = 0.5
    input_step: float = 0.02
    window_s: float = 0.05
    oscillation_noise: float = 4.0
    oscillation_steps: float = 3.0
    oscillation_s: float = 0.1
    crossings: int = 6
    mean_ratio: float = 0.3
    settle_s: float = 0.1


@dataclass(frozen=True)
class Artefact:
    """A stretch of one output that is its sensor's, not the rig's.

    Attributes:
        signal: the output.
        kind: one of ARTEFACT_KINDS: "spike", at most a few samples far beyond
            both neighbours on one side; "rest_oscillation", a reading that
            oscillates with zero mean while the drive input is 0 and the other
            speeds are at rest.
        start, end: its samples [start, end) in the run.
        count: the samples it covers, end - start.
        description: what was found, in words and numbers.
    """

    signal: str
    kind: str
    start: int
    end: int
    count: int
    description: str


def artefacts(run_outputs: Mapping[str, np.ndarray], inputs: Mapping[str, np.ndarray],
              rate_hz: float, *, speeds: Sequence[str] = ("w_motor", "w_rotor1"),
              drive: str = "duty", pad: str = "force_cmd",
              limits: ArtefactLimits = ArtefactLimits()) -> list[Artefact]:
    """The sensor artefacts of one run's measured outputs ((N,) arrays, as long
    as the inputs), by signal and start; thresholds: ArtefactLimits.

    * spike: 1..spike_samples samples that all stand out from both neighbouring
      samples on one side by more than the noise, steps and range limits, with
      no such burst of the other sign within spike_samples (a two-sided swing
      is no one-sided spike). A speed from encoder counts over a window cannot
      jump and fall back within a few samples, nor can a pad force.
    * rest_oscillation: while ``drive`` is 0, no input steps and the other
      ``speeds`` are at rest, a reading (a speed: about 0; another: about its
      median over the rest) whose RMS over window_s exceeds the oscillation
      limits for oscillation_s, with zero mean and ``crossings`` sign changes,
      the first in its rest and settle_s into it, or any time for a non-speed
      reading while ``pad`` <= 0 (released). Needs the ``drive`` input.

    NaN samples are in no artefact."""
    found = [a for name, x in run_outputs.items()
             for a in _spikes(name, np.asarray(x, dtype=np.float64), rate_hz, limits)]
    if drive in inputs:
        found += _rest_oscillations(run_outputs, inputs, rate_hz, speeds, drive, pad, limits)
    return sorted(found, key=lambda a: (a.signal, a.start, a.kind))


def artefact_mask(run_outputs: Mapping[str, np.ndarray], found: Sequence[Artefact]
                  ) -> dict[str, np.ndarray]:
    """Per output, True at the samples of its artefacts: the samples to leave out."""
    masks = {k: np.zeros(len(v), dtype=bool) for k, v in run_outputs.items()}
    for a in found:
        if a.signal in masks:
            masks[a.signal][a.start:a.end] = True
    return masks


def mask_artefacts(outputs: Mapping[str, np.ndarray], masks: Mapping[str, np.ndarray]
                   ) -> dict[str, np.ndarray]:
    """Copies of the outputs with NaN at the masked samples (gap.residuals and
    localize ignore non-finite samples); outputs without a mask copied as they are."""
    out = {}
    for k, v in outputs.items():
        x = np.array(v, dtype=np.float64)
        if k in masks:
            x[np.asarray(masks[k], dtype=bool)] = np.nan
        out[k] = x
    return out


def _diff_sd(d: np.ndarray) -> np.ndarray:
    """Robust sd of single readings from their successive differences d (last
    axis; NaN ignored): 1.4826 MAD / sqrt 2."""
    with warnings.catch_warnings():     # all-NaN rows (before a filter has started)
        warnings.simplefilter("ignore", RuntimeWarning)
        med = np.nanmedian(d, axis=-1, keepdims=True)
        return 1.4826 * np.nanmedian(np.abs(d - med), axis=-1) / math.sqrt(2.0)


def _local_noise(x: np.ndarray, block: int) -> np.ndarray:
    """Per sample, the noise of its block of samples or of the two next to it,
    the largest (a block without changes, a speed at rest, has none)."""
    d = np.diff(x)
    nb = -(-d.size // block)
    rows = np.full(nb * block, np.nan)
    rows[:d.size] = d
    sd = maximum_filter1d(np.nan_to_num(_diff_sd(rows.reshape(nb, block))), 3)
    return sd[np.minimum(np.arange(x.size) // block, nb - 1)]


def _step(x: np.ndarray) -> float:
    """The reading's resolution: its smallest change above rounding errors (for
    a reading that is not quantised, a tiny one)."""
    fin = x[np.isfinite(x)]
    if fin.size < 2:
        return 0.0
    d = np.abs(np.diff(fin))
    d = d[d > 1e-9 * float(np.max(np.abs(fin)))]
    return float(d.min()) if d.size else 0.0


def _spikes(name: str, x: np.ndarray, rate_hz: float, lim: ArtefactLimits) -> list[Artefact]:
    """The one-sided spikes of one reading (see artefacts)."""
    fin = x[np.isfinite(x)]
    if fin.size < lim.spike_samples + 2:
        return []
    p1, p99 = np.percentile(fin, [1.0, 99.0])
    thr = np.fmax(lim.spike_noise * _local_noise(x, max(1, round(lim.block_s * rate_hz))),
                  max(lim.spike_steps * _step(x), lim.spike_range * float(p99 - p1)))
    bursts = []     # (start, end, sign, height beyond the neighbours)
    for n in range(1, lim.spike_samples + 1):
        # bursts x[i:i + n], i = 1 .. size - n - 1, between x[i - 1] and x[i + n]
        lo, hi = x[1:x.size - n], x[1:x.size - n]
        for m in range(1, n):
            nxt = x[1 + m:x.size - n + m]
            lo, hi = np.minimum(lo, nxt), np.maximum(hi, nxt)
        # NaN propagates: no spike next to or with a NaN sample
        before, after = x[:x.size - n - 1], x[1 + n:]
        for sign, height in ((1, lo - np.maximum(before, after)),
                             (-1, np.minimum(before, after) - hi)):
            bursts += [(int(j) + 1, int(j) + 1 + n, sign, float(height[j]))
                       for j in np.flatnonzero(height > thr[1:x.size - n])]
    # one-sided: no burst of the other sign within spike_samples
    cover = {s: np.zeros(x.size, dtype=np.uint8) for s in (1, -1)}
    for a, b, sign, _ in bursts:
        cover[sign][a:b] = 1
    near = {s: maximum_filter1d(c, 2 * lim.spike_samples + 1) for s, c in cover.items()}
    return [Artefact(name, "spike", a, b, b - a,
                     f"one-sided spike {'+' if sign > 0 else '-'}{h:.3g} beyond both "
                     f"neighbours over {b - a} sample(s)")
            for a, b, sign, h in bursts if not near[-sign][a:b].any()]


def _moving_rms(x: np.ndarray, win: int) -> np.ndarray:
    """RMS over a centred window of ``win`` samples of the finite ones (nan where
    there are none)."""
    fin = np.isfinite(x)
    sq = uniform_filter1d(np.where(fin, x * x, 0.0), win, mode="nearest")
    share = uniform_filter1d(fin.astype(np.float64), win, mode="nearest")
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.sqrt(np.maximum(sq, 0.0) / np.where(share > 1e-9, share, np.nan))


def _input_steps(inputs: Mapping[str, np.ndarray], rel: float) -> np.ndarray:
    """Samples where an input moves by more than ``rel`` of its range."""
    n = len(next(iter(inputs.values())))
    step = np.zeros(n, dtype=bool)
    for u in inputs.values():
        u = np.asarray(u, dtype=np.float64)
        span = float(np.nanmax(u) - np.nanmin(u)) if np.isfinite(u).any() else 0.0
        if span > 0:
            step[1:] |= np.abs(np.diff(u)) > rel * span
    return step


def _close_gaps(mask: np.ndarray, shorter_than: int) -> np.ndarray:
    """mask with its inner runs of False shorter than ``shorter_than`` set True."""
    out = mask.copy()
    for a, b in true_runs(~mask):
        if a > 0 and b < mask.size and b - a < shorter_than:
            out[a:b] = True
    return out


def _rest_oscillations(outputs: Mapping[str, np.ndarray], inputs: Mapping[str, np.ndarray],
                       rate_hz: float, speeds: Sequence[str], drive: str, pad: str,
                       lim: ArtefactLimits) -> list[Artefact]:
    """The zero-mean oscillations at rest (see artefacts)."""
    win = max(3, round(lim.window_s * rate_hz))
    settle, shortest = lim.settle_s * rate_hz, lim.oscillation_s * rate_hz
    held = (np.asarray(inputs[drive]) == 0) & ~_input_steps(inputs, lim.input_step)
    at_rest = {o: _moving_rms(np.asarray(outputs[o], dtype=np.float64), win)
               < lim.rest_speed_rad_s for o in speeds if o in outputs}
    released = (np.asarray(inputs[pad], dtype=np.float64) <= 0 if pad in inputs
                else np.zeros(held.size, dtype=bool))
    found = []
    for name, x in outputs.items():
        x = np.asarray(x, dtype=np.float64)
        rest = held & np.isfinite(x)
        for o, still in at_rest.items():
            if o != name:
                rest &= still
        fin = x[np.isfinite(x)]
        noise = float(_diff_sd(np.diff(fin))) if fin.size > 2 else 0.0
        amp = max(lim.oscillation_noise * noise, lim.oscillation_steps * _step(x))
        if amp <= 0:
            continue
        speed = name in speeds
        for a, b in true_runs(rest):
            if b - a < shortest:
                continue
            y = x[a:b] - (0.0 if speed else float(np.median(x[a:b])))
            active = true_runs(_close_gaps(_moving_rms(y, win) >= amp, win))
            free = not speed and bool(released[a])
            for k, (p, q) in enumerate(active):
                if not free and (k > 0 or p < settle):
                    break
                big = np.flatnonzero(np.abs(y[p:q]) >= amp) + p
                if big.size and big[-1] + 1 - big[0] >= shortest:
                    art = _oscillation(name, y[big[0]:big[-1] + 1], a + int(big[0]), rate_hz, lim)
                    if art is not None:
                        found.append(art)
    return found


def _oscillation(name: str, y: np.ndarray, start: int, rate_hz: float,
                 lim: ArtefactLimits) -> Artefact | None:
    """The artefact of an oscillating stretch y (about its rest level) when it
    has zero mean and enough sign changes."""
    rms, mean = math.sqrt(float(np.mean(y * y))), float(np.mean(y))
    nz = np.flatnonzero(y)
    at = np.flatnonzero(np.diff(np.sign(y[nz])) != 0)
    if abs(mean) > lim.mean_ratio * rms or at.size < lim.crossings:
        return None
    cross = 0.5 * (nz[at] + nz[at + 1])       # half a period apart
    hz = (at.size - 1) * rate_hz / (2.0 * float(cross[-1] - cross[0]))
    return Artefact(name, "rest_oscillation", start, start + y.size, y.size,
                    f"oscillates with zero mean at rest: RMS {rms:.3g} (mean {mean:+.2g}), "
                    f"about {hz:.3g} Hz over {y.size / rate_hz:.2f} s")

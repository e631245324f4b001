"""Counting a telemetry stream's frames and the ones it lost, by its uint32
counters (step, t_us), which wrap: the same rules for a live stream (chunk by
chunk, in constant memory) and a recording read back."""

from __future__ import annotations

import collections

import numpy as np

from . import protocol as P

L = P.lib


def unwrap_u32(x: np.ndarray) -> np.ndarray:
    """uint32 counter -> int64 without wraps, starting at its first value."""
    x = np.asarray(x, dtype=np.int64)
    if x.size == 0:
        return x
    d = np.diff(x) % (1 << 32)
    return np.concatenate([[0], np.cumsum(d)]) + x[0]


class StreamGaps:
    """:func:`step_losses` of a stream counted chunk by chunk, in constant
    memory (a long run keeps no per-frame arrays): the step increments are kept
    as a histogram, so the stride is still the smallest one of the whole stream.
    Also counts the frames and those the board flagged FW_F_TX_DROP."""

    def __init__(self) -> None:
        self.frames = 0
        self.tx_drop_flagged = 0
        self._last: int | None = None
        self._incr: collections.Counter[int] = collections.Counter()

    def add(self, chunk: np.ndarray | dict[str, np.ndarray]) -> None:
        """The next frames (fields step and, when there, flags)."""
        steps = np.asarray(chunk["step"], dtype=np.int64)
        if steps.size == 0:
            return
        self.frames += int(steps.size)
        names = chunk.dtype.names if isinstance(chunk, np.ndarray) else tuple(chunk)
        if "flags" in (names or ()):
            self.tx_drop_flagged += int(np.sum((np.asarray(chunk["flags"]) & L.FW_F_TX_DROP)
                                               != 0))
        head = steps[:1] if self._last is None else np.array([self._last], dtype=np.int64)
        d = np.diff(np.concatenate([head, steps])) % (1 << 32)
        if self._last is None:
            d = d[1:]
        vals, counts = np.unique(d, return_counts=True)
        self._incr.update(dict(zip(vals.tolist(), counts.tolist())))
        self._last = int(steps[-1])

    def result(self) -> dict[str, int]:
        """stride (the smallest step increment), step_lost (every larger increment d
        counts ceil(d / stride) - 1), irregular (increments not a multiple of the
        stride, and repeats)."""
        pos = {d: n for d, n in self._incr.items() if d > 0}
        zero = self._incr.get(0, 0)
        if not pos:
            return {"stride": 0, "step_lost": 0, "irregular": zero if self.frames >= 2 else 0}
        stride = min(pos)
        lost = sum(n * (-(-d // stride) - 1) for d, n in pos.items())
        irregular = sum(n for d, n in pos.items() if d % stride) + zero
        return {"stride": stride, "step_lost": int(lost), "irregular": int(irregular)}


def step_losses(steps: np.ndarray) -> dict[str, int]:
    """Frames missing from a stream by its step counter (:meth:`StreamGaps.result`)."""
    gaps = StreamGaps()
    gaps.add({"step": steps})
    return gaps.result()

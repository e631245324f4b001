"""Losses of a telemetry stream by its step counter, counted chunk by chunk in
constant memory, against a plain count over the whole stream."""

from __future__ import annotations

import math
import random

import numpy as np

from stickslip.stream_counts import StreamGaps, step_losses


def plain_count(steps: list[int]) -> dict[str, int]:
    """The rule written out: increments mod 2^32, stride the smallest positive one."""
    d = [(b - a) % (1 << 32) for a, b in zip(steps, steps[1:])]
    pos = [x for x in d if x > 0]
    if not pos:
        return {"stride": 0, "step_lost": 0, "irregular": len(d)}
    stride = min(pos)
    return {"stride": stride, "step_lost": sum(math.ceil(x / stride) - 1 for x in pos),
            "irregular": sum(1 for x in pos if x % stride) + d.count(0)}


def test_chunked_counts_equal_the_whole_streams() -> None:
    rng = random.Random(3)
    for _ in range(300):
        stride = rng.choice([1, 4, 10])
        s = rng.randrange(1 << 32)
        steps = []
        for _ in range(rng.randrange(0, 400)):
            steps.append(s % (1 << 32))      # the counter wraps
            r = rng.random()
            s += stride * (1 if r < 0.9 else rng.randrange(2, 6)) if r < 0.98 else \
                rng.choice([0, 3])             # a repeat, or an increment off the stride
        gaps = StreamGaps()
        i = 0
        while i < len(steps):
            n = rng.randrange(1, 50)
            chunk = np.array(steps[i:i + n], dtype=np.uint32)
            gaps.add({"step": chunk, "flags": np.zeros(chunk.size, np.uint16)})
            i += n
        want = plain_count(steps)
        assert gaps.result() == want == step_losses(np.array(steps, dtype=np.uint32))
        assert gaps.frames == len(steps)

"""The host's memory stays flat over a long `stickslip run` (the experiment format
allows runs of days): frames go to disk and losses are counted as they arrive,
nothing per frame is kept. The CLI runs in its own process against the simulated
board running flat out (60 s of board time at 1 kHz in about 20 s); its resident
memory is sampled against the board's clock.
"""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from stickslip import recorder, simboard

BOARD_S = 60.0


@pytest.fixture(autouse=True, scope="module")
def _built() -> None:
    assert simboard.available(), "simulated board not built: run `make firmware simboard`"


def rss_bytes(pid: int) -> int | None:
    """Resident set size of a process (Linux /proc), None when it has exited."""
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) * 1024
    except FileNotFoundError:
        return None
    return None


def test_host_memory_is_flat_over_a_run(tmp_path: Path) -> None:
    exp = tmp_path / "long.toml"
    exp.write_text(f"rate_hz = 1000\n[[steps]]\nduration_s = {BOARD_S}\nspeed_rpm = 40\n"
                   f"force_n = 2\n")
    out = tmp_path / "rec"
    samples: list[tuple[float, int]] = []
    with simboard.SimBoard(options=["--rig", "--quiet"], calibrated=True) as sb:
        # a long reply timeout: flat out, the board's clock runs ahead of the host's
        p = subprocess.Popen([sys.executable, "-m", "stickslip.cli", "run", str(exp), "--port",
                              sb.port, "--out", str(out), "--timeout", "2"],
                             stderr=subprocess.PIPE, text=True)
        try:
            while p.poll() is None:
                rss = rss_bytes(p.pid)
                if rss is not None:
                    samples.append((sb.board_seconds(), rss))
                time.sleep(0.1)
            err = p.stderr.read()   # type: ignore[union-attr]
        finally:
            if p.poll() is None:
                p.kill()
    assert p.returncode == 0, err
    r = recorder.load(out)
    assert r.complete and len(r.data) >= BOARD_S * 1000 - 50
    t = np.array([s[0] for s in samples]) - int(r["t_us"][0]) * 1e-6   # from the run's start
    m = np.array([s[1] for s in samples], dtype=float)
    early = np.median(m[(t > 15) & (t < 25)])
    late = np.median(m[(t > BOARD_S - 10) & (t < BOARD_S)])
    per_min = (late - early) / (BOARD_S - 30) * 60
    print(f"host resident memory: {early / 1e6:.1f} MB at 15-25 s, {late / 1e6:.1f} MB at "
          f"{BOARD_S - 10:g}-{BOARD_S:g} s of board time: {per_min / 1e3:+.0f} kB per minute "
          f"of a 1 kHz stream ({len(samples)} samples)")
    assert per_min < 300e3, per_min

"""The fault-injecting relay (stickslip.faultlink): its accounting against known
truth, and the host's loss counts against the relay's on the simulated board.

Without a board, the test plays both ends: the "board" is a pty pair the relay
opens as its upstream, the "host" is the relay's own pty. Frames are built with
stickslip.protocol.encode_frame and what arrives is decoded with the host's
FrameSplitter, so the relay's counts (its own decoder) are checked against an
independent one. Waits are on conditions with generous deadlines.
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import select
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from stickslip import faultlink_cli, simboard
from stickslip import protocol as P
from stickslip.faultlink import FaultRelay, Faults, Silence, make_raw
from stickslip.rig import Rig

L = P.lib
TELEMETRY_ONLY = frozenset({L.FW_MSG_TELEMETRY})
needs_board = pytest.mark.skipif(not simboard.available(),
                                 reason="simulated board not built: make firmware simboard")


# ---- the test as board and host ---------------------------------------------------


@dataclass
class Ends:
    board: int   # master of the upstream pty: the test writes the board's bytes here
    host: int    # the relay's pty, opened by the test as the host


@pytest.fixture
def upstream():
    """A raw pty pair: (master fd for the test, slave path for the relay)."""
    master, slave = os.openpty()
    make_raw(slave)
    os.set_blocking(master, False)
    yield master, os.ttyname(slave)
    os.close(master)
    os.close(slave)


def open_host(relay: FaultRelay) -> int:
    return os.open(relay.port, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)


def exchange(relay: FaultRelay, ends: Ends, up: bytes, down: bytes, *, chunking: int = 0,
             timeout: float = 30.0) -> tuple[bytes, bytes]:
    """Send ``up`` as the board and ``down`` as the host (in chunks of random size),
    until the relay has taken every byte and each side has read all it passed on;
    returns what the host and the board received."""
    rng = np.random.default_rng(chunking)
    st0 = relay.stats()
    todo = {ends.board: memoryview(up), ends.host: memoryview(down)}
    got = {ends.board: bytearray(), ends.host: bytearray()}
    deadline = time.monotonic() + timeout
    while True:
        st = relay.stats()
        moved = {d: {k: st[d][k] - st0[d][k] for k in ("bytes_in", "bytes_out")}
                 for d in ("up", "down")}
        if (not todo[ends.board] and not todo[ends.host]
                and moved["up"]["bytes_in"] == len(up) and moved["down"]["bytes_in"] == len(down)
                and len(got[ends.host]) == moved["up"]["bytes_out"]
                and len(got[ends.board]) == moved["down"]["bytes_out"]):
            return bytes(got[ends.host]), bytes(got[ends.board])
        assert time.monotonic() < deadline, f"relay did not pass everything on: {moved}"
        assert relay.alive, relay.error
        writers = [fd for fd, rest in todo.items() if rest]
        r, w, _ = select.select(list(got), writers, [], 0.05)
        for fd in w:
            try:
                n = os.write(fd, todo[fd][:int(rng.integers(1, 3000))])
            except BlockingIOError:
                continue
            todo[fd] = todo[fd][n:]
        for fd in r:
            got[fd] += os.read(fd, 65536)


# ---- traffic ------------------------------------------------------------------------


def telemetry(step: int) -> P.Packet:
    payload = P.pack("fw_telemetry", step=step, t_us=1000 * step, count_motor=7 * step - 5000,
                     force=0.01 * step, flags=step & 3)
    return P.Packet(L.FW_MSG_TELEMETRY, step & 0xFF, payload)


def traffic(n: int, rng: np.random.Generator) -> tuple[list[P.Packet], list[P.Packet]]:
    """(board -> host, host -> board) packets: telemetry with a reply now and then,
    commands with payloads that hold zeros; a command is sometimes repeated as is."""
    up, down = [], []
    for i in range(n):
        up.append(telemetry(1000 + i))
        if i % 7 == 0:
            seq = i // 7 % 255 + 1
            cmd = int(rng.integers(1, 0x12))
            body = rng.integers(0, 4, int(rng.integers(0, 12)), dtype=np.uint8).tobytes()
            down.append(P.Packet(cmd, seq, body))
            if i % 21 == 0:
                down.append(down[-1])                        # a retry: byte-identical
            up.append(P.Packet(L.FW_MSG_ACK if i % 3 else L.FW_MSG_NACK, seq, bytes([cmd]) + body))
    return up, down


def wire(packets: list[P.Packet], rng: np.random.Generator) -> bytes:
    """Both framings mixed: COBS + 0x00, and 0x00 + COBS + 0x00; now and then idle fill."""
    out = bytearray()
    for p in packets:
        lead = b"\x00" if rng.random() < 0.5 else b""
        idle = b"\x00\x00" if rng.random() < 0.05 else b""
        out += idle + lead + P.encode_frame(*p)
    return bytes(out)


def decode(received: bytes,
           sent: list[P.Packet]) -> tuple[collections.Counter, int, P.FrameSplitter]:
    """What a receiver gets, by the host's decoder: packets matching a sent one
    (multiset, by id), packets passing the CRC that were never sent, the splitter."""
    sp = P.FrameSplitter()
    pool = collections.Counter(sent)
    intact: collections.Counter = collections.Counter()
    foreign = 0
    for p in sp.feed(received):
        if pool[p]:
            pool[p] -= 1
            intact[p.id] += 1
        else:
            foreign += 1
    return intact, foreign, sp


# ---- accounting against known truth -----------------------------------------------------


def test_without_faults_everything_passes_byte_exact(upstream) -> None:
    board, path = upstream
    rng = np.random.default_rng(1)
    ups, downs = traffic(800, rng)
    up, down = wire(ups, rng), wire(downs, rng)
    with FaultRelay(path) as relay:
        host = open_host(relay)
        got_up, got_down = exchange(relay, Ends(board, host), up, down)
        os.close(host)
    assert got_up == up and got_down == down
    st = relay.stats()
    n_reply = sum(p.id in (L.FW_MSG_ACK, L.FW_MSG_NACK) for p in ups)
    assert st["up"]["sent"] == {"telemetry": 800, "reply": n_reply, "other": 0,
                                "total": len(ups)}
    assert st["down"]["sent"] == {"command": len(downs), "total": len(downs)}
    for d, n in (("up", len(ups)), ("down", len(downs))):
        s = st[d]
        assert s["intact"]["total"] == n and s["lost"]["total"] == 0, d
        assert (s["bits_flipped"], s["bytes_dropped"], s["bytes_silenced"], s["bad_frames"],
                s["crc_errors"], s["corrupted_valid"], s["undecided"]) == (0,) * 7, d
    assert relay.lost_packets("up") == relay.lost_packets("down") == []


def _faulted_run(path: str, board: int, seed: int, chunking: int) -> tuple:
    rng = np.random.default_rng(2)
    ups, downs = traffic(3000, rng)
    up, down = wire(ups, rng), wire(downs, rng)
    faults = Faults(ber=2e-3, drop=1e-3)
    with FaultRelay(path, down=faults, up=faults, seed=seed) as relay:
        host = open_host(relay)
        got_up, got_down = exchange(relay, Ends(board, host), up, down, chunking=chunking)
        os.close(host)
    return ups, downs, got_up, got_down, relay


def test_counts_equal_what_the_receivers_decode(upstream) -> None:
    board, path = upstream
    ups, downs, got_up, got_down, relay = _faulted_run(path, board, seed=7, chunking=0)
    st = relay.stats()
    for d, sent, got in (("up", ups, got_up), ("down", downs, got_down)):
        intact, foreign, sp = decode(got, sent)
        s = st[d]
        assert s["sent"]["total"] == len(sent), d
        assert s["intact"]["total"] == sum(intact.values()), d
        assert s["lost"]["total"] == len(sent) - sum(intact.values()) > 20, d
        assert s["corrupted_valid"] == foreign == 0, d
        assert (s["bad_frames"], s["crc_errors"]) == (sp.bad_frames, sp.crc_errors), d
        assert s["bits_flipped"] > 0 and s["bytes_dropped"] > 0 and s["undecided"] == 0, d
        assert s["bytes_in"] - s["bytes_dropped"] == s["bytes_out"] == len(got), d
    intact_up, _, _ = decode(got_up, ups)
    n_tel = sum(p.id == L.FW_MSG_TELEMETRY for p in ups)
    assert st["up"]["intact"]["telemetry"] == intact_up[L.FW_MSG_TELEMETRY]
    assert st["up"]["lost"]["telemetry"] == n_tel - intact_up[L.FW_MSG_TELEMETRY]
    # the lost telemetry, by step, is exactly what the host did not get
    got_steps = {int(s) for s in P.telemetry_array(
        [p.payload for p in P.FrameSplitter().feed(got_up) if p.id == L.FW_MSG_TELEMETRY])["step"]}
    lost = [p for p in relay.lost_packets("up") if p.kind == "telemetry"]
    assert len(lost) == st["up"]["lost"]["telemetry"]
    assert sorted(p.step for p in lost) == sorted(set(range(1000, 1000 + n_tel)) - got_steps)
    assert len(relay.lost_packets("down")) == st["down"]["lost"]["total"]


def test_same_seed_same_damage_however_the_stream_is_chunked(upstream) -> None:
    board, path = upstream
    a = _faulted_run(path, board, seed=7, chunking=1)
    b = _faulted_run(path, board, seed=7, chunking=2)
    c = _faulted_run(path, board, seed=8, chunking=1)
    assert a[2:4] == b[2:4] and a[4].stats()["up"]["bits_flipped"] > 0
    assert a[2] != c[2] and a[3] != c[3]


def test_silence_discards_exactly_the_bytes_sent_within_it(upstream) -> None:
    """The relay's clock is the test's: chunks are read at known times."""
    board, path = upstream
    now = [0.0]
    silence = [Silence(10.0, 5.0, "up"), Silence(20.0, 5.0, "both")]
    rng = np.random.default_rng(3)
    phases = {t: traffic(200, rng) for t in (0.0, 12.0, 16.0, 22.0, 30.0)}
    got_up, got_down = bytearray(), bytearray()
    with FaultRelay(path, silence=silence, clock=lambda: now[0]) as relay:
        host = open_host(relay)
        wires = {}
        for t, (ups, downs) in phases.items():
            now[0] = t
            wires[t] = wire(ups, rng), wire(downs, rng)
            u, d = exchange(relay, Ends(board, host), *wires[t])
            got_up += u
            got_down += d
        os.close(host)
    st = relay.stats()
    assert got_up == b"".join(wires[t][0] for t in (0.0, 16.0, 30.0))
    assert got_down == b"".join(wires[t][1] for t in (0.0, 12.0, 16.0, 30.0))
    assert st["up"]["bytes_silenced"] == len(wires[12.0][0]) + len(wires[22.0][0])
    assert st["down"]["bytes_silenced"] == len(wires[22.0][1])
    lost_steps = sorted(p.step for p in relay.lost_packets("up") if p.kind == "telemetry")
    assert lost_steps == sorted(list(range(1000, 1200)) * 2) == sorted(
        int(s) for t in (12.0, 22.0) for s in
        P.telemetry_array([p.payload for p in phases[t][0] if p.id == L.FW_MSG_TELEMETRY])["step"])
    assert st["up"]["lost"]["total"] == len(phases[12.0][0]) + len(phases[22.0][0])
    assert st["down"]["lost"]["total"] == len(phases[22.0][1])
    assert st["up"]["bad_frames"] == st["up"]["crc_errors"] == st["up"]["corrupted_valid"] == 0


def damageable(stream: bytes, ids: frozenset[int]) -> np.ndarray:
    """Per byte: inside a frame of one of ``ids``, from its id byte to its last byte."""
    out, pos, pid = [], 0, None
    for b in stream:
        pos = 0 if b == 0 else pos + 1
        pid = b if pos == 2 else (None if pos == 0 else pid)
        out.append(pos >= 2 and pid in ids)
    return np.array(out, bool)


def test_faults_for_one_message_id_leave_the_others_intact(upstream) -> None:
    board, path = upstream
    rng = np.random.default_rng(4)
    ups, downs = traffic(2000, rng)
    up = wire(ups, rng)
    with FaultRelay(path, up=Faults(ber=5e-3, msg_ids=TELEMETRY_ONLY), seed=2) as relay:
        host = open_host(relay)
        got_up, _ = exchange(relay, Ends(board, host), up, b"")
        os.close(host)
    s = relay.stats()["up"]
    flips = np.frombuffer(up, np.uint8) ^ np.frombuffer(got_up, np.uint8)
    assert s["bits_flipped"] == int(np.unpackbits(flips).sum()) > 1000
    assert not np.any(flips[~damageable(up, TELEMETRY_ONLY)])   # nor a delimiter, nor a reply
    intact, foreign, _ = decode(got_up, ups)
    replies = intact[L.FW_MSG_ACK] + intact[L.FW_MSG_NACK]
    assert s["sent"]["reply"] == s["intact"]["reply"] == replies
    assert s["lost"]["telemetry"] == 2000 - intact[L.FW_MSG_TELEMETRY] > 200
    assert s["corrupted_valid"] == foreign == 0


def relay_cli(argv: list[str]) -> int:
    """``stickslip relay ARGV`` through its own parser (the last test runs the whole CLI)."""
    ap = argparse.ArgumentParser(prog="stickslip")
    faultlink_cli.add_parser(ap.add_subparsers(dest="command"))
    return faultlink_cli.command(ap.parse_args(["relay", *argv]))


def test_bad_options_are_refused_naming_the_option(capsys) -> None:
    for bad, needle in ((["--ber-up", "1.5"], "--ber-up"), (["--drop-down", "-0.1"], "--drop-down"),
                        (["--ber-down", "nan"], "--ber-down"), (["--silence", "3"], "--silence"),
                        (["--silence=-1:2"], "--silence"),
                        (["--silence", "1:2:sideways"], "--silence"),
                        (["--silence", "1:inf"], "--silence"),
                        (["--fault-msg", "0x100"], "--fault-msg"), (["--seed", "-1"], "--seed")):
        assert relay_cli(["--port", "/nonexistent", *bad]) == 2, bad
        err = capsys.readouterr().err
        assert needle in err and "allowed" in err, (bad, err)
    for make in (lambda: Faults(ber=2.0), lambda: Faults(drop=-1e-9),
                 lambda: Faults(msg_ids=frozenset({256})), lambda: Silence(-1.0, 1.0),
                 lambda: Silence(0.0, 1.0, "left")):
        with pytest.raises(ValueError, match="allowed"):
            make()


# ---- against the simulated board ----------------------------------------------------------


def _steps_lost_inside(lost, got: list[int]) -> list[int]:
    """Lost telemetry steps between the first and the last one the host got (a
    frame lost at an end shows no gap)."""
    steps = [p.step for p in lost if p.kind == "telemetry"]
    return [s for s in steps if got[0] < s < got[-1]]


@needs_board
def test_host_counts_every_telemetry_frame_the_relay_lost() -> None:
    """Bit errors on the telemetry frames only: a lost reply would be a LinkTimeout
    (commands are not retried), so replies and delimiters are left alone."""
    with simboard.SimBoard(options=["--quiet", "--realtime"]) as sb, \
            FaultRelay(sb.port, up=Faults(ber=1e-3, msg_ids=TELEMETRY_ONLY), seed=3) as relay:
        with Rig(relay.port, timeout=2.0) as rig:
            tel = rig.stream(1000, n_frames=2000, timeout_s=60)
            host = rig.link.stats
    st = relay.stats()
    up, down = st["up"], st["down"]
    got = [int(s) for s in tel.data["step"]]
    lost = relay.lost_packets("up")
    assert len(lost) == up["lost"]["total"] == up["lost"]["telemetry"]
    inside = _steps_lost_inside(lost, got)
    assert len(inside) >= 200 and up["bits_flipped"] > 0
    assert tel.lost["seq_lost"] == tel.lost["step_lost"] == tel.lost["lost"] == len(inside)
    assert sorted(got + inside) == list(range(got[0], got[-1] + 1))
    assert host.telemetry == len(tel) == up["intact"]["telemetry"]
    assert host.crc_errors + host.bad_frames == up["crc_errors"] + up["bad_frames"] > 0
    assert up["corrupted_valid"] == down["corrupted_valid"] == 0
    assert host.replies == up["sent"]["reply"] == up["intact"]["reply"]
    assert host.tx_frames == down["sent"]["command"] == down["intact"]["command"]


@needs_board
def test_relay_command_with_the_simulated_board(tmp_path: Path) -> None:
    stats, link = tmp_path / "stats.json", tmp_path / "board"
    proc = subprocess.Popen(
        [sys.executable, "-m", "stickslip.cli", "relay", "--sim", "--ber-up", "1e-3",
         "--fault-msg", "0x82", "--seed", "5", "--stats", str(stats), "--link", str(link)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True)
    try:
        assert proc.stdout is not None
        r, _, _ = select.select([proc.stdout], [], [], 30)
        line = proc.stdout.readline().decode() if r else ""
        assert line.startswith("PTY /dev/pts/") and os.path.realpath(link) == line[4:].strip()
        with Rig(str(link), timeout=2.0) as rig:
            tel = rig.stream(1000, n_frames=1000, timeout_s=60)
            host = rig.link.stats
        deadline = time.monotonic() + 30   # the file is rewritten every second while it runs
        while True:
            live = json.loads(stats.read_text()) if stats.exists() else None
            if live and live["up"]["intact"]["telemetry"] == len(tel):
                break
            assert time.monotonic() < deadline, live
            time.sleep(0.1)
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, err.decode()
    assert out == b"" and not link.exists()
    up = json.loads(stats.read_text())["up"]
    assert up["intact"]["telemetry"] == host.telemetry == len(tel)
    assert up["crc_errors"] + up["bad_frames"] == host.crc_errors + host.bad_frames
    assert 0 < tel.lost["seq_lost"] <= up["lost"]["telemetry"] and up["corrupted_valid"] == 0
    assert up["lost"]["reply"] == 0 and b"relay: up: packets sent/intact/lost" in err

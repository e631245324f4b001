"""Document files (experiment, sweep and channel-map files) through their
loaders: whatever a file holds, the loader's own error names the file and what
is wrong (never a traceback, never a hang), and the CLI exits 2."""

from __future__ import annotations

import os
import threading
from pathlib import Path
from typing import Callable

import pytest

from stickslip import cli
from stickslip import experiment as X
from stickslip import gap_io as I
from stickslip import sweep as S

DIGITS = "1" * 5000                   # beyond Python's 4300-digit int-string limit
BIG_INT = "1" * 400                   # an int no float holds
DEEP_TOML = "x = " + "[" * 5000 + "]" * 5000
DEEP_JSON = '{"a":' * 5000 + "1" + "}" * 5000

LOADERS: dict[str, tuple[Callable[[Path], object], type[Exception], str]] = {
    "experiment": (X.load, X.ExperimentError, "exp"),
    "sweep": (S.load, S.SweepError, "sweep"),
    "map": (I.load_map, I.CsvRunError, "map"),
}

# (file name suffix, content, words of the message): for every loader
CASES = {
    "5000-digit integer (TOML)": (".toml", f"rate_hz = {DIGITS}\n", ["TOML", "4300 digits"]),
    "5000-digit integer (JSON)": (".json", f'{{"rate_hz": {DIGITS}}}', ["JSON", "4300 digits"]),
    "deep nesting (TOML)": (".toml", DEEP_TOML, ["nested too deeply"]),
    "deep nesting (JSON)": (".json", DEEP_JSON, ["nested too deeply"]),
    "nesting below Python's limit (TOML)": (".toml", "x = " + "[" * 40 + "]" * 40,
                                            ["nested deeper than 32 levels"]),
    "nesting below Python's limit (JSON)": (".json", '{"a":' * 500 + "1" + "}" * 500,
                                            ["nested deeper than 32 levels"]),
    "not UTF-8": (".toml", b"rate_hz = 1 # \xff\xfe\n", ["not UTF-8"]),
    "larger than the cap": (".toml", "#" * (1 << 20) + "\n", ["larger than 1 MiB"]),
}


def _write(path: Path, content: str | bytes) -> Path:
    if isinstance(content, bytes):
        path.write_bytes(content)
    else:
        path.write_text(content)
    return path


@pytest.mark.parametrize("kind, case", [(k, c) for k in LOADERS for c in CASES
                                         if k != "map" or CASES[c][0] == ".toml"])  # maps: TOML
def test_every_loader_refuses_unreadable_documents_by_name(kind: str, case: str,
                                                          tmp_path: Path) -> None:
    load, error, stem = LOADERS[kind]
    suffix, content, words = CASES[case]
    path = _write(tmp_path / f"{stem}{suffix}", content)
    with pytest.raises(error) as e:
        load(path)
    msg = str(e.value)
    assert str(path) in msg
    for w in words:
        assert w in msg, (w, msg)


@pytest.mark.parametrize("kind", list(LOADERS))
def test_every_loader_refuses_what_is_not_a_regular_file(kind: str, tmp_path: Path) -> None:
    load, error, _ = LOADERS[kind]
    (tmp_path / "dir.toml").mkdir()
    for path, what in ((Path("/dev/null"), "a device, pipe or socket"),
                       (tmp_path / "dir.toml", "a directory")):
        with pytest.raises(error, match=f"not a regular file \\({what}\\)"):
            load(path)


def test_numbers_no_float_holds_are_refused_as_values(tmp_path: Path) -> None:
    """A 400-digit integer parses, but is no finite number: the field is named."""
    exp = _write(tmp_path / "e.toml", f"rate_hz = 10\n[[steps]]\nduration_s = {BIG_INT}\n"
                                      "duty = 0\nforce_n = 0\n")
    with pytest.raises(X.ExperimentError, match=r"steps\[0\]\.duration_s = 1111.*characters"):
        X.load(exp)
    sw = _write(tmp_path / "s.toml", f'model = "rig"\nsettle_s = {BIG_INT}\ndwell_s = 1\n'
                                     "[axes]\nspeed_rpm = 50\nforce_n = [1, 2]\n")
    with pytest.raises(S.SweepError, match="settle_s = 1111"):
        S.load(sw)
    m = _write(tmp_path / "m.toml", f'[time]\nrate_hz = 1000\n[channels.duty]\ncolumn = "d"\n'
                                    f'unit = "1"\nscale = {BIG_INT}\n')
    with pytest.raises(I.CsvRunError, match=r"channels\.duty\.scale = 1111.*1e-09 <= \|scale\|"):
        I.load_map(m)


def test_the_cli_exits_2_on_each_kind(tmp_path: Path, capsys: pytest.CaptureFixture[str]
                                      ) -> None:
    bad = _write(tmp_path / "bad.toml", f"rate_hz = {DIGITS}\n")
    assert cli.main(["run", str(bad), "--check"]) == 2
    assert cli.main(["sweep", str(bad), "--host", "--out", str(tmp_path / "o")]) == 2
    for a in ("a.csv", "b.csv"):
        (tmp_path / a).write_text("t,x\n0,1\n")
    assert cli.main(["diagnose", "--csv", str(tmp_path / "a.csv"), str(tmp_path / "b.csv"),
                     "--map", str(bad), "--out", str(tmp_path / "d")]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len([line for line in err if str(bad) in line and "4300 digits" in line]) >= 3, err
    assert not (tmp_path / "o").exists() and not (tmp_path / "d").exists()


def test_run_check_on_a_pipe_does_not_wait_for_a_writer(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    fifo = tmp_path / "exp.toml"
    os.mkfifo(fifo)
    rc: list[int] = []
    th = threading.Thread(target=lambda: rc.append(cli.main(["run", str(fifo), "--check"])),
                          daemon=True)
    th.start()
    th.join(10)
    if th.is_alive():                  # blocked in open(): let it go before failing
        os.close(os.open(fifo, os.O_WRONLY | os.O_NONBLOCK))
        th.join(10)
    assert rc == [2] and "not a regular file" in capsys.readouterr().err

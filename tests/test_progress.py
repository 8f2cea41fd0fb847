"""Progress bars: drawn on a terminal (a pseudo-terminal here) with the count and an ETA, not
drawn when standard error is a pipe or with ``-q``; log lines stay whole beside a bar."""

from __future__ import annotations

import fcntl
import os
import pty
import struct
import subprocess
import sys
import termios
from pathlib import Path

import numpy as np
import pytest

from histact.cli import main
from histact.io.sto import write_sto
from histact.tables import TimeSeriesTable


@pytest.fixture(scope="module")
def markers(tmp_path_factory) -> Path:
    """The default model's markers along a 40-frame knee bend (histact analyze markers)."""
    work = tmp_path_factory.mktemp("progress")
    time = np.linspace(0.0, 0.39, 40)
    knee = np.deg2rad(-30.0) * np.sin(np.pi * time / 0.39)
    table = TimeSeriesTable(time, ("knee_angle_r", "knee_angle_l"), np.column_stack([knee, knee]),
                            name="bend", in_degrees=False)  # fmt: skip
    write_sto(work / "q.mot", table)
    assert main(["analyze", "markers", "--model", "default", "--coordinates", str(work / "q.mot"),
                 "--out", str(work / "markers.trc")]) == 0  # fmt: skip
    return work / "markers.trc"


def _ik(markers: Path, out: Path, *extra: str, terminal: bool) -> str:
    """``histact ik`` with standard error on a pseudo-terminal (or a pipe); what it printed."""
    argv = [sys.executable, "-m", "histact", *extra, "ik", "--model", "default", "--markers",
            str(markers), "--out", str(out)]  # fmt: skip
    env = {k: v for k, v in os.environ.items() if k != "HISTACT_PROGRESS"}
    env["COLUMNS"] = "120"
    if not terminal:
        done = subprocess.run(argv, capture_output=True, text=True, env=env, timeout=300)
        assert done.returncode == 0, done.stderr
        return done.stderr
    leader, follower = pty.openpty()
    fcntl.ioctl(follower, termios.TIOCSWINSZ, struct.pack("HHHH", 40, 120, 0, 0))
    process = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                               stderr=follower, env=env)  # fmt: skip
    os.close(follower)
    chunks = []
    while True:
        try:
            chunk = os.read(leader, 4096)
        except OSError:  # the terminal closed: the process ended
            break
        if not chunk:
            break
        chunks.append(chunk)
    os.close(leader)
    assert process.wait(timeout=300) == 0
    return b"".join(chunks).decode("utf-8", "replace")


def test_bar_on_a_terminal_with_count_and_eta(markers, tmp_path):
    text = _ik(markers, tmp_path / "ik.mot", terminal=True)
    assert "ik: 100%" in text and "40/40" in text and "frame/s" in text
    assert "<" in text  # tqdm's [elapsed<remaining] field: the ETA
    assert "wrote" in text  # the log line, whole, after the bar
    final = text.replace("\r", "\n").splitlines()
    assert any(line.startswith("wrote") or "wrote " in line for line in final)


def test_no_bar_when_not_a_terminal_or_quiet(markers, tmp_path):
    piped = _ik(markers, tmp_path / "a.mot", terminal=False)
    assert "%|" not in piped and "frame/s" not in piped and "wrote" in piped
    quiet = _ik(markers, tmp_path / "b.mot", "-q", terminal=True)
    assert "%|" not in quiet and "frame/s" not in quiet and "wrote" not in quiet

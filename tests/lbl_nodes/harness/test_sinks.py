"""The estimator and the recorder of ``lbl field-day``'s day in their own process: the frames of
the pipe, and what the master says when that process refuses to start or dies in the run.
(That the day's bag is the one the graph in a single process recorded is checked on the 1 h and
8 h days by comparing bags; test_in_process checks two runs of one seed give the same bag.)"""

from __future__ import annotations

import io
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader

from lbl_nodes.harness.in_process import run_field_day, run_graph
from lbl_nodes.harness.protocol import SimulationError
from lbl_nodes.harness.sinks import _frame, _messages, _parse_messages, _read_frame
from sim.scenario import FieldDay


def _children_serving(out: Path) -> list[int]:
    """Process ids of the running estimator and recorder processes of the run into ``out``."""
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            command = (entry / "cmdline").read_bytes().split(b"\0")
            state = (entry / "stat").read_text().split(") ")[-1].split()[0]
        except OSError:  # the process ended meanwhile
            continue
        serving = b"lbl_nodes.harness.sinks" in command and str(out).encode() in command
        if serving and state != "Z":
            found.append(int(entry.name))
    return found


def test_frames_read_back_in_order() -> None:
    held = [(0, b"\x00\x01"), (7, b""), (65535, b"x" * 70_000)]
    stream = io.BytesIO(_frame(b"D", b"12345678" + _messages(held)) + _frame(b"F", b""))
    kind, payload = _read_frame(stream)
    assert kind == b"D" and payload[:8] == b"12345678"
    assert list(_parse_messages(payload[8:])) == held
    assert _read_frame(stream) == (b"F", b"")


@pytest.mark.parametrize("cut", [0, 3, 5, 9])
def test_a_pipe_ending_within_a_frame_says_so(cut: int) -> None:
    frame = _frame(b"D", b"12345678")
    with pytest.raises(SimulationError, match=r"ended .* bytes short"):
        _read_frame(io.BytesIO(frame[:cut]))


@pytest.mark.graph
def test_a_recorder_that_cannot_start_stops_the_day_with_its_reason(tmp_path: Path) -> None:
    out = tmp_path / "day"
    (out / "bag" / "split_0000").mkdir(parents=True)  # a recording is there already
    with pytest.raises(SimulationError, match=r"estimator and recorder process: .*recording"):
        run_field_day(FieldDay(300.0), out, report=False)
    assert _children_serving(out) == []


class _KillsTheChild(io.StringIO):
    """A progress stream whose first write kills the estimator and recorder process."""

    def __init__(self, out: Path) -> None:
        super().__init__()
        self.out = out
        self.killed: list[int] = []

    def write(self, text: str) -> int:
        if not self.killed:
            self.killed = _children_serving(self.out)
            for pid in self.killed:
                os.kill(pid, signal.SIGKILL)
        return super().write(text)


@pytest.mark.graph
def test_a_killed_estimator_and_recorder_process_stops_the_day_with_one_error(
    tmp_path: Path,
) -> None:
    out = tmp_path / "day"
    (out / "config").mkdir(parents=True)
    stream = _KillsTheChild(out)
    with pytest.raises(SimulationError, match=r"process ended \(status -9; its output: .*sinks"):
        run_graph(FieldDay(600.0), out, progress=stream)
    assert len(stream.killed) == 1
    assert _children_serving(out) == []


def _start_day(out: Path) -> subprocess.Popen[bytes]:
    """``lbl field-day`` of an 8 h day into ``out`` in a process group of its own, once its
    estimator and recorder process has recorded for a few seconds."""
    command = [sys.executable, "-m", "lbl_nodes.cli", "field-day", "--hours", "8", "--out"]
    day = subprocess.Popen(
        [*command, str(out)],
        stderr=subprocess.PIPE,
        stdout=subprocess.DEVNULL,
        start_new_session=True,
    )
    deadline = time.monotonic() + 60.0
    while not (_children_serving(out) and list(out.glob("bag/split_*/*.mcap"))):
        assert day.poll() is None and time.monotonic() < deadline, "the day never started"
        time.sleep(0.2)
    time.sleep(3.0)
    return day


def _closed_bag_messages(out: Path) -> int:
    """Messages in the day's bag, every split closed (its MCAP summary written)."""
    count = 0
    for path in out.glob("bag/split_*/*.mcap"):
        with path.open("rb") as stream:
            reader = make_reader(stream)
            summary = reader.get_summary()
            assert summary is not None and summary.statistics is not None, f"{path} not closed"
            count += summary.statistics.message_count
    return count


@pytest.mark.graph
def test_ctrl_c_closes_the_bag_in_both_processes(tmp_path: Path) -> None:
    out = tmp_path / "day"
    day = _start_day(out)
    os.killpg(day.pid, signal.SIGINT)  # as a terminal's Ctrl-C: the whole process group
    _, stderr = day.communicate(timeout=60.0)
    assert day.returncode == 130
    assert b"interrupted; the bag" in stderr and b"Traceback" not in stderr
    assert _closed_bag_messages(out) > 100
    assert _children_serving(out) == []


@pytest.mark.graph
def test_the_estimator_and_recorder_close_the_bag_when_the_master_is_killed(
    tmp_path: Path,
) -> None:
    out = tmp_path / "day"
    day = _start_day(out)
    day.kill()  # the master only
    day.communicate(timeout=30.0)
    deadline = time.monotonic() + 30.0
    while _children_serving(out):
        assert time.monotonic() < deadline, "the estimator and recorder process never ended"
        time.sleep(0.1)
    assert _closed_bag_messages(out) > 100

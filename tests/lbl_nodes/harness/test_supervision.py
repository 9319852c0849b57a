"""Process supervision of ``lbl launch sim``: no node outlives it, however it ends.

The run is killed mid-run (once every node runs and the step master steps) with SIGTERM and
with SIGKILL; every process it started (found by PID and start time in ``/proc`` before the
kill, so a reused PID is not mistaken for a survivor) must be gone soon after. A node that
fails to start is reported at once with its log's last lines; a node that does not stop in
time writes its stacks and is killed, and its log says why.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from lbl_estimator.errors import LblError
from lbl_nodes.harness.launch import ProcessGraph, ProcessSpec
from lbl_nodes.params import GliderNodeConfig, RecorderConfig

pytestmark = [
    pytest.mark.graph,
    pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs Linux /proc"),
]

#: How long the run's processes may take to end after the launcher got its signal, s (the
#: nodes' own shutdown on a loaded machine; the watchdog's SIGKILL comes at 20 s).
GONE_WITHIN_S = 40.0
LAUNCH_SIM = (sys.executable, "-m", "lbl_nodes.cli", "launch", "sim")


def _stat(pid: int) -> list[str] | None:
    """Fields of /proc/PID/stat after the command name (state first), or None if gone."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    return text[text.rindex(")") + 2 :].split()


def _descendants(root: int) -> set[tuple[int, str]]:
    """(PID, start time) of every live descendant of ``root``."""
    children: dict[int, list[int]] = {}
    for entry in Path("/proc").glob("[0-9]*"):
        fields = _stat(int(entry.name))
        if fields is not None:
            children.setdefault(int(fields[1]), []).append(int(entry.name))
    found, todo = set(), [root]
    while todo:
        for child in children.get(todo.pop(), []):
            fields = _stat(child)
            if fields is not None:
                found.add((child, fields[19]))
                todo.append(child)
    return found


def _running(processes: set[tuple[int, str]]) -> set[tuple[int, str]]:
    """Those of ``processes`` still alive (same PID and start time, not a zombie)."""
    alive = set()
    for pid, started in processes:
        fields = _stat(pid)
        if fields is not None and fields[19] == started and fields[0] != "Z":
            alive.add((pid, started))
    return alive


def _wait_for(condition, timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"not within {timeout_s} s: {what}")
        time.sleep(0.2)


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGKILL], ids=["SIGTERM", "SIGKILL"])
def test_no_process_of_the_run_survives_the_launcher(tmp_path: Path, signum: int) -> None:
    out = tmp_path / "run"
    launcher = subprocess.Popen(
        [*LAUNCH_SIM, "--minutes", "60", "--out", str(out)],
        env=dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST"),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        # Mid-run: the step master (started last, once every node is ready) has started.
        _wait_for((out / "logs" / "sim_clock.log").exists, 180.0, "the step master")
        run = _descendants(launcher.pid)
        assert len(run) >= 14  # the watchdog, 12 nodes and the step master
        launcher.send_signal(signum)
        _wait_for(lambda: not _running(run), GONE_WITHIN_S, f"{_running(run)} gone")
        status = launcher.wait(30.0)
    finally:
        if launcher.poll() is None:
            launcher.kill()
        launcher.wait()
    if signum == signal.SIGTERM:
        assert status == 128 + signal.SIGTERM, launcher.stderr.read() if launcher.stderr else ""
    else:
        assert status == -signal.SIGKILL
        log = (out / "logs" / "watchdog.log").read_text(encoding="utf-8")
        assert "the launcher is gone; sent SIGTERM" in log


def test_a_node_that_fails_to_start_is_reported_at_once_with_its_log(tmp_path: Path) -> None:
    graph = ProcessGraph(tmp_path, dict(os.environ), stop_timeout_s=5.0)
    try:
        missing = str(tmp_path / "missing.eng")
        config = GliderNodeConfig(trajectory="seaglider", glider_files=(missing,))
        graph.start("glider", ProcessSpec("glider", config))
        started = time.monotonic()
        with pytest.raises(LblError) as info:
            graph.wait_ready(["glider"], 120.0)
        assert time.monotonic() - started < 60.0  # at its exit, not at the timeout
        message = str(info.value)
        assert "glider exited (status" in message
        assert f"{missing}, file: no such file or folder" in message  # its log's last lines
    finally:
        graph.close()


def test_a_node_that_needs_sigkill_says_why_in_its_log(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    graph = ProcessGraph(tmp_path, dict(os.environ), stop_timeout_s=5.0)
    try:
        config = RecorderConfig(out_dir=str(tmp_path / "bag"))
        graph.start("recorder", ProcessSpec("recorder", config, sim_time=True))
        graph.wait_ready(["recorder"], 120.0)
        graph.reap("recorder", 0.0)  # no SIGINT: it cannot stop within 0 s
        assert graph.processes["recorder"].returncode == -signal.SIGKILL
        log = (tmp_path / "logs" / "recorder.log").read_text(encoding="utf-8")
        assert "thread 0x" in log and "(most recent call first)" in log  # its stacks (SIGUSR1)
        assert "recorder did not stop within 0 s of SIGINT" in log
        assert log.rstrip().endswith("sent SIGKILL")
        printed = capsys.readouterr().err  # the stacks where the user sees them, not only the log
        assert "recorder did not stop" in printed and "(most recent call first)" in printed
    finally:
        graph.close()

"""A reader that closes ``lbl``'s standard output early (``lbl estimate ... | head -1``) ends the
command quietly with status 141 (128 + SIGPIPE), whether Python buffers stdout or not, and an
output folder the command wrote is complete (marked, every file there)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from lbl_estimator.outputs import OUTPUT_MARKER
from lbl_nodes.cli import EXIT_READER_CLOSED
from sim.section5 import Section5Config, simulate, write_csv

BUFFERING = {"buffered": "", "unbuffered": "1"}


def _into_closed_reader(args: list[str], unbuffered: str) -> subprocess.CompletedProcess[str]:
    """``lbl ARGS`` with its stdout piped into a reader process that exited before reading
    anything (so every write of the command meets a closed pipe); its stderr captured."""
    reader = subprocess.Popen([sys.executable, "-c", "import sys; sys.stdin.close()"], stdin=-1)
    assert reader.stdin is not None
    assert reader.wait(timeout=30) == 0
    environment = {**os.environ, "PYTHONUNBUFFERED": unbuffered}
    try:
        return subprocess.run(
            [sys.executable, "-m", "lbl_nodes.cli", *args],
            stdout=reader.stdin,
            stderr=subprocess.PIPE,
            text=True,
            env=environment,
            check=False,
            timeout=120,
        )
    finally:
        reader.stdin.close()


@pytest.mark.parametrize("buffering", BUFFERING)
@pytest.mark.parametrize("args", [["--help"], ["estimate", "--print-config"]], ids=" ".join)
def test_printing_into_a_closed_reader_stops_quietly(args: list[str], buffering: str) -> None:
    run = _into_closed_reader(args, BUFFERING[buffering])
    assert (run.returncode, run.stderr) == (EXIT_READER_CLOSED, "")
    assert EXIT_READER_CLOSED == 141


@pytest.mark.parametrize("buffering", BUFFERING)
def test_an_estimate_into_a_closed_reader_leaves_its_complete_output(
    tmp_path: Path, buffering: str
) -> None:
    """The summary lines come after the output folder is in place: it is there, marked, with
    every file; stderr holds no error (the run's warnings, if any, are fine)."""
    paths = write_csv(simulate(Section5Config(duration_s=300.0), seed=4), tmp_path / "in")
    out = tmp_path / "out"
    args = ["estimate", "--ranges", str(paths["ranges"]), "--attitude", str(paths["attitude"])]
    run = _into_closed_reader([*args, "--out", str(out)], BUFFERING[buffering])
    assert run.returncode == EXIT_READER_CLOSED, run.stderr
    assert "error" not in run.stderr and "Traceback" not in run.stderr, run.stderr
    assert "Broken pipe" not in run.stderr and "Exception ignored" not in run.stderr
    marker = json.loads((out / OUTPUT_MARKER).read_text(encoding="utf-8"))
    files = {"filter.csv", "smoothed.csv", "fixes.csv", "summary.json"}
    assert files <= set(marker["entries"]) == {p.name for p in out.iterdir()} - {OUTPUT_MARKER}
    assert json.loads((out / "summary.json").read_text(encoding="utf-8"))["pings_total"] == 75
    assert not [p for p in tmp_path.iterdir() if p.name not in ("in", "out")]  # no staging left

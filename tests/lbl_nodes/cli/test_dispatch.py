"""``lbl`` dispatches lazily: its own help and ``lbl estimate --help`` print from a fresh
interpreter without loading numpy, yaml, scipy or ROS (their start-up is the whole cost)."""

from __future__ import annotations

import subprocess
import sys

import pytest

HEAVY = ("numpy", "yaml", "scipy", "rclpy")

#: Runs ``lbl ARGS`` in this interpreter, then prints the heavy modules it loaded.
_PROBE = """
import sys
from lbl_nodes.cli import main
try:
    status = main(sys.argv[1:])
except SystemExit as exit:
    status = exit.code
print("loaded:", ",".join(m for m in {heavy!r} if m in sys.modules), "status:", status)
"""


@pytest.mark.parametrize(
    ("args", "expected"),
    [(["--help"], "commands:"), (["estimate", "--help"], "--ranges R.csv")],
)
def test_help_loads_nothing_heavy(args: list[str], expected: str) -> None:
    probe = _PROBE.format(heavy=HEAVY)
    run = subprocess.run(
        [sys.executable, "-c", probe, *args], capture_output=True, text=True, check=False
    )
    assert expected in run.stdout, run.stderr
    assert run.stdout.splitlines()[-1] == "loaded:  status: 0"

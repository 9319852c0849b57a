"""``lbl node``: its help lists every node (no DDS: nothing is started)."""

from __future__ import annotations

import subprocess
import sys

import pytest

from lbl_nodes.cli import main as lbl
from lbl_nodes.cli.node import NODE_HELP
from lbl_nodes.runtime import NODE_MODULES


def test_every_node_has_its_line() -> None:
    assert set(NODE_HELP) == set(NODE_MODULES)


def test_help_lists_the_nodes(capsys: pytest.CaptureFixture[str]) -> None:
    assert lbl(["node", "--help"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("usage: lbl node NAME")
    for name, text in NODE_HELP.items():
        assert f"  {name} " in out and text in out


def test_no_or_an_unknown_node_is_a_usage_error(capsys: pytest.CaptureFixture[str]) -> None:
    assert lbl(["node"]) == 2
    assert "nodes:" in capsys.readouterr().err
    assert lbl(["node", "sonar"]) == 2
    assert "lbl node: unknown node 'sonar'" in capsys.readouterr().err


def test_library_warnings_carry_the_commands_name() -> None:
    # A process of its own: pytest's log capture would take the record from the default handler.
    code = (
        "import logging, sys; from lbl_nodes.cli import main; main(['node', '--help']); "
        "logging.getLogger('lbl_estimator.supervisor').warning('first innovation_gate rejection')"
    )
    result = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=True
    )
    assert result.stderr == "lbl node: WARNING: first innovation_gate rejection\n"

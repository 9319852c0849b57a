"""Room: the command line. ``lbl node NAME --config F [--ros-args ...]``: one node in this
process (e.g. a ranging node on a field laptop; :func:`lbl_nodes.runtime.node_main`)."""

from __future__ import annotations

from collections.abc import Sequence

from lbl_nodes.runtime import node_main

__all__ = ["main"]


def main(argv: Sequence[str] | None = None) -> int:
    """``lbl node NAME ...``; returns the exit status."""
    return node_main(argv)

"""Room: harness. The watchdog of ``lbl launch sim``: no node outlives the launcher.

The launcher starts this process first, as the leader of a new process group, and starts every
node in that group. The watchdog holds the reading end of a pipe whose writing end only the
launcher has (the watchdog's stdin). It reads until end of file: when the launcher ends, however
it ends (a normal exit, an exception, SIGKILL), the kernel closes the pipe, and the watchdog
sends SIGTERM to the group, waits ``--stop-timeout`` seconds for the group to empty, sends
SIGKILL to each process left, and says what it did on stderr (the launcher's ``logs/watchdog.log``).
It ignores SIGINT and SIGTERM itself, so a Ctrl-C in the terminal or the group's own SIGTERM
does not end it before its work.

    python -m lbl_nodes.harness.watchdog [--stop-timeout S]
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import time
from collections.abc import Sequence
from pathlib import Path

__all__ = ["group_members", "main", "stop_group"]

_POLL_S = 0.05


def group_members(pgid: int) -> list[int]:
    """PIDs of the live (not zombie) processes of process group ``pgid`` but this one (Linux
    ``/proc``; elsewhere an empty list, and the watchdog waits the whole timeout)."""
    members = []
    for entry in Path("/proc").glob("[0-9]*"):
        try:
            stat = (entry / "stat").read_text()
        except OSError:  # gone meanwhile
            continue
        # pid (comm) state ppid pgrp ...; comm may hold spaces and parentheses.
        fields = stat[stat.rindex(")") + 2 :].split()
        pid = int(entry.name)
        if int(fields[2]) == pgid and fields[0] != "Z" and pid != os.getpid():
            members.append(pid)
    return sorted(members)


def stop_group(pgid: int, timeout_s: float) -> tuple[list[int], list[int]]:
    """SIGTERM every process of group ``pgid``; SIGKILL those still there after ``timeout_s``.

    Returns:
        (the PIDs sent SIGTERM, the PIDs that then needed SIGKILL).
    """
    terminated = group_members(pgid)
    if not terminated:
        return [], []
    os.killpg(pgid, signal.SIGTERM)
    deadline = time.monotonic() + timeout_s
    while group_members(pgid) and time.monotonic() < deadline:
        time.sleep(_POLL_S)
    killed = group_members(pgid)
    for pid in killed:  # one by one: SIGKILL to the group would end this process too
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:  # it ended meanwhile
            continue
    return terminated, killed


def main(argv: Sequence[str] | None = None) -> int:
    """Wait for end of file on stdin, then empty this process's group; returns 0."""
    parser = argparse.ArgumentParser(prog="lbl launch sim watchdog")
    parser.add_argument("--stop-timeout", type=float, default=20.0, help="s before SIGKILL (20)")
    args = parser.parse_args(argv)
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, signal.SIG_IGN)
    while sys.stdin.buffer.read(4096):
        pass
    terminated, killed = stop_group(os.getpgid(0), args.stop_timeout)
    if terminated:
        print(f"watchdog: the launcher is gone; sent SIGTERM to {terminated}", file=sys.stderr)
    if killed:
        print(
            f"watchdog: {killed} still ran {args.stop_timeout:g} s after SIGTERM; sent SIGKILL",
            file=sys.stderr,
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())

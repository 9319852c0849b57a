"""Recovery of damaged bags, exhaustively (issue 12, Done when): prints the figures.

For a real recorded bag (a split of the real recorder node, :func:`bench.fuzz.mcap.seed_bags`:
several chunks, every CRC; and the same split as a SIGKILL leaves it), and for every byte
offset: the file cut there, and the file with the byte there damaged (XOR with a seeded
non-zero value). Each damaged file goes through ``lbl bag recover`` and its output through
``lbl bag check``; the independent reader is the ``mcap`` package's ``StreamReader`` with CRC
validation. A case fails when recover salvages fewer messages than the independent reader
reads intact before the damage (the longest run of original messages it yields from the
start), when recover passes on a message that is not one of the original ones, when recover's
output does not pass check, or when anything but a project error escapes. Recover writes the
messages its scan passes on, so each distinct salvage is written and checked once (the same
messages give the same bag). A damaged byte
that ``check`` does not notice on the damaged file is counted apart (with every CRC written
there should be none).

Run: ``.venv/bin/python bench/bag_recovery.py [--bags recorder,recorder-killed] [--step 1]
[--file SPLIT.mcap]``
(every offset: 19,434 and 9,708 damaged copies, some minutes).
"""

from __future__ import annotations

import argparse
import random
import shutil
import sys
import tempfile
import time
from collections import Counter
from io import BytesIO
from pathlib import Path
from typing import NamedTuple

from mcap.records import Channel, Message
from mcap.stream_reader import StreamReader

if __package__ in (None, ""):  # run as a file (make bench): the repository's bench package
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench.fuzz.mcap import seed_bags  # (after the path above)
from lbl_estimator.errors import LblError
from lbl_nodes.bagfiles.recover import check_bag, recover_bag
from lbl_nodes.bagfiles.scan import scan_bytes, scan_mcap

__all__ = ["Outcome", "damaged_copies", "intact_before_damage", "recovery_outcome"]

Message_ = tuple[str, int, bytes]  # topic, log time ns, CDR bytes


class Outcome(NamedTuple):
    """One damaged file: messages recover salvaged, messages the independent reader read
    intact before the damage, what went wrong (empty: nothing), whether check noticed it."""

    salvaged: int
    reference: int
    findings: tuple[str, ...]
    noticed: bool


def reference_messages(data: bytes) -> list[Message_]:
    """What ``mcap``'s StreamReader (CRCs validated) yields from ``data`` until it stops."""
    channels: dict[int, str] = {}
    found: list[Message_] = []
    try:
        for record in StreamReader(BytesIO(data), validate_crcs=True).records:
            if isinstance(record, Channel):
                channels[record.id] = record.topic
            elif isinstance(record, Message):
                topic = channels.get(record.channel_id, "")
                found.append((topic, record.log_time, bytes(record.data)))
    except Exception:  # any error: the independent reader stops at the damage
        return found  # what it read before it is the reference
    return found


def intact_before_damage(data: bytes, original: list[Message_]) -> int:
    """How many messages the independent reader reads intact before the damage: the longest
    run of the original messages (file order) it yields from the start."""
    count = 0
    for found, expected in zip(reference_messages(data), original, strict=False):
        if found != expected:
            break
        count += 1
    return count


def recovery_outcome(
    damaged: bytes, original: list[Message_], folder: Path, written: dict | None = None
) -> Outcome:
    """Recover ``damaged`` (written into ``folder``) and judge the result (module docstring).

    ``written``: what recover wrote, and what check said of it, for each distinct salvage seen
    before (recover writes the messages its scan passes on: the same ones give the same bag),
    so that only a new salvage is written and checked again.
    """
    reference = intact_before_damage(damaged, original)
    try:
        scan = scan_bytes(damaged, "damaged.mcap")
    except LblError:  # not MCAP at all (the magic cut): recover has nothing to read either
        scan = None
    noticed = scan is None or bool(scan.problems)
    key = () if scan is None else tuple((scan.channels[c], t, d) for c, t, d in scan.messages)
    if written is None or key not in written:
        try:
            result = _recover_and_check(damaged, folder)
        except Exception as err:  # counted: nothing but a project error may escape recover
            return Outcome(0, reference, (f"recover raised {type(err).__name__}: {err}",), noticed)
        if written is not None:
            written[key] = result
    salvaged, check_error = result if written is None else written[key]
    findings = [f"output fails check: {check_error}"] if check_error else []
    have = Counter(salvaged)
    if Counter(original[:reference]) - have:
        findings.append("salvaged fewer than the independent reader read intact")
    if have - Counter(original):
        findings.append("passed on a damaged message")
    return Outcome(len(salvaged), reference, tuple(findings), noticed)


def _recover_and_check(damaged: bytes, folder: Path) -> tuple[list[Message_], str | None]:
    """What ``lbl bag recover`` salvages from ``damaged``, and ``lbl bag check``'s objection
    to its output (None: it passes)."""
    path = folder / "damaged.mcap"
    path.write_bytes(damaged)
    out = folder / "recovered"
    shutil.rmtree(out, ignore_errors=True)
    try:
        recover_bag(path, out)
    except LblError:
        return [], None
    (file,) = out.glob("*.mcap")
    scan = scan_mcap(file)
    salvaged = [(scan.channels[c].topic, t, d) for c, t, d in scan.messages]
    try:
        check_bag(out)
    except LblError as err:
        return salvaged, str(err)
    return salvaged, None


def damaged_copies(data: bytes, step: int, seed: int = 0) -> list[tuple[str, int, bytes]]:
    """(kind, offset, bytes): the file cut at, and damaged at, every ``step``-th offset."""
    rng = random.Random(seed)
    copies = []
    for offset in range(0, len(data), step):
        copies.append(("cut", offset, data[:offset]))
        flipped = bytearray(data)
        flipped[offset] ^= rng.randrange(1, 256)
        copies.append(("byte", offset, bytes(flipped)))
    return copies


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--bags", default="recorder,recorder-killed", help="seed bag names")
    parser.add_argument("--step", type=int, default=1, help="every this many offsets")
    parser.add_argument("--file", type=Path, help="an .mcap file to use instead (e.g. a split)")
    args = parser.parse_args()
    bags = {args.file.name: args.file.read_bytes()} if args.file else seed_bags()
    with tempfile.TemporaryDirectory() as folder:
        for name in [args.file.name] if args.file else args.bags.split(","):
            data = bags[name]
            original = reference_messages(data)
            started = time.perf_counter()
            findings: Counter[str] = Counter()
            unnoticed, salvaged, reference, cases = 0, 0, 0, 0
            written: dict = {}
            for kind, offset, damaged in damaged_copies(data, args.step):
                outcome = recovery_outcome(damaged, original, Path(folder), written)
                cases += 1
                salvaged += outcome.salvaged
                reference += outcome.reference
                unnoticed += kind == "byte" and not outcome.noticed
                for finding in outcome.findings:
                    if not findings[finding]:
                        print(f"  {name} {kind}@{offset}: {finding}")
                    findings[finding] += 1
            print(
                f"{name}: {len(data)} bytes, {len(original)} messages; {cases} damaged copies "
                f"(cut at and a byte damaged at every {args.step}. offset) in "
                f"{time.perf_counter() - started:.0f} s: recover salvaged {salvaged} messages, "
                f"the independent reader read {reference} intact before the damage; "
                f"{len(written)} distinct recovered bags written and checked; "
                f"failures {dict(findings) or 0}; damaged bytes check did not notice: {unnoticed}"
            )


if __name__ == "__main__":
    main()

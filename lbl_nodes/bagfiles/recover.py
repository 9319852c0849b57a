"""``lbl bag check`` and ``lbl bag recover``: say what is wrong with a bag; salvage what is sound.

    lbl bag check BAG
    lbl bag recover BAG --out OUT [--force]

BAG is a rosbag2 folder, a folder of splits or an .mcap file. Every file is read by
:func:`~lbl_nodes.bagfiles.scan.scan_mcap` with every message decoded.

``check`` verifies what the format lets it verify: the record framing of every record, the
chunk CRCs, the data-section CRC and the summary CRC where they were written (the project's
writers write all three), the decompression of every chunk, the message indexes, the summary
section against the data, every schema against the type the project knows by that name (and
every graph topic's type), the CDR decoding of every message, and a folder's ``metadata.yaml``
against its files. It says what it could not verify: CRCs not written (then a flipped bit in a
number goes unseen), types the project does not know (their definitions are not compared). A
bag with any problem raises :class:`~lbl_nodes.bagfiles.BagError` naming the first one (file,
byte offset) and pointing at ``recover``.

``recover`` writes every message whose bytes are vouched for (see :mod:`.scan`: a CRC where
written, else the framing and the decoding) from every part of BAG, in order, into the new bag
OUT with the original definitions and QoS, through the project's writer (every CRC written), so
OUT always passes ``check`` (the output rule of :mod:`lbl_estimator.outputs`: OUT never is,
holds or lies in BAG; ``--force`` replaces only an earlier ``lbl bag recover`` output). Damage
to the summary, an index or ``metadata.yaml`` loses no message; damage inside a chunk loses
that chunk's messages at most (all of them when its CRC does not match); after damage the
reading resumes at the next whole chunk. A topic whose definition differs from the one of an
earlier part is left out of the later part (said so).
"""

from __future__ import annotations

import argparse
import sys
from collections import Counter
from pathlib import Path
from typing import NamedTuple

from lbl_estimator.errors import LblError, one_line
from lbl_estimator.outputs import check_output_folder
from lbl_nodes.bagfiles import BagError
from lbl_nodes.bagfiles.read import bag_parts, check_metadata, mcap_files
from lbl_nodes.bagfiles.scan import McapScan, scan_mcap
from lbl_nodes.bagfiles.write import TopicSpec, write_bag_output

__all__ = ["BagCheck", "RecoverReport", "check_bag", "main", "recover_bag"]

_RECOVER = "run 'lbl bag recover'"
#: The command as the marker of its output folder names it.
_RECOVER_COMMAND = "lbl bag recover"


class RecoveredFile(NamedTuple):
    """One input file of a recovery: messages salvaged and left out, problems found."""

    path: Path
    salvaged: int
    left_out: int
    problems: int
    first_problem: str | None


class RecoverReport(NamedTuple):
    """What ``recover`` did: per input file, and the messages written per topic."""

    files: tuple[RecoveredFile, ...]
    counts: dict[str, int]


def _scans(bag: str | Path) -> list[McapScan]:
    return [scan_mcap(file) for part in bag_parts(bag) for file in mcap_files(part)]


def recover_bag(bag: str | Path, out: str | Path, force: bool = False) -> RecoverReport:
    """Salvage every sound message of ``bag`` into the bag ``out`` (module docstring).

    Raises:
        BagError: No bag or not MCAP, nothing salvageable.
        OutputPathError: ``out`` may not be written (checked before ``bag`` is read).
    """
    check_output_folder(out, (bag,), command=_RECOVER_COMMAND, force=force)
    scans = _scans(bag)
    if not any(scan.messages for scan in scans):
        problems = "; ".join(f"{s.path.name}: {s.first_problem()}" for s in scans if s.problems)
        reason = problems or "the bag is empty"
        raise BagError(f"{bag}: no sound message to salvage ({reason[:100]})")
    topics: dict[str, TopicSpec] = {}
    messages, files = [], []
    for scan in scans:
        dropped = Counter[str]()
        for channel_id, log_ns, data in scan.messages:
            channel = scan.channels[channel_id]
            spec = TopicSpec(channel.msgtype, channel.msgdef, channel.digest, channel.qos)
            seen = topics.setdefault(channel.topic, spec)
            if (seen.msgtype, seen.digest, seen.msgdef) != (spec.msgtype, spec.digest, spec.msgdef):
                dropped[channel.topic] += 1
                continue
            messages.append((channel.topic, log_ns, data))
        first = scan.first_problem() if scan.problems else None
        if dropped:
            first = f"{', '.join(dropped)}: another definition than in an earlier part, left out"
        salvaged = len(scan.messages) - sum(dropped.values())
        left_out = scan.left_out + sum(dropped.values())
        files.append(RecoveredFile(scan.path, salvaged, left_out, len(scan.problems), first))
    counts = write_bag_output(out, (bag,), topics, messages, command=_RECOVER_COMMAND, force=force)
    return RecoverReport(tuple(files), counts)


class BagCheck(NamedTuple):
    """A sound bag: its files, messages per topic, first and last log time (ns), and what the
    format did not let the check verify."""

    files: tuple[Path, ...]
    counts: dict[str, int]
    start_ns: int
    end_ns: int
    unverified: tuple[str, ...]


def check_bag(path: str | Path) -> BagCheck:
    """Check a bag thoroughly (module docstring); its figures when it is sound.

    Raises:
        BagError: The first problem, naming the file and the byte offset.
    """
    files, counts, times = [], Counter[str](), []
    unverified: set[str] = set()
    for part in bag_parts(path):
        scans = [scan_mcap(file) for file in mcap_files(part)]
        for scan in scans:
            if scan.problems:
                raise BagError(
                    f"{scan.path}: {scan.first_problem()}; {len(scan.messages)} sound "
                    f"messages: {_RECOVER}"
                )
            counts.update(scan.counts)
            times += [log_ns for _, log_ns, _ in scan.messages]
            files.append(scan.path)
            unverified.update(scan.unverified)
        if part.is_dir():
            if not (part / "metadata.yaml").is_file():
                raise BagError(
                    f"{part}: metadata.yaml is missing (the recorder did not close the bag); "
                    f"the MCAP data are whole: {_RECOVER}"
                )
            check_metadata(part, scans)
    if not times:
        raise BagError(f"{path}: the bag holds no messages")
    return BagCheck(tuple(files), dict(counts), min(times), max(times), tuple(sorted(unverified)))


def _verified(result: BagCheck) -> str:
    if not result.unverified:
        return "every byte CRC-checked, every record framed, every message decoded"
    return f"not verifiable: {'; '.join(result.unverified)}"


def main(argv: list[str] | None = None) -> int:
    """``lbl bag recover|check``; returns the exit status."""
    parser = argparse.ArgumentParser(prog="lbl bag", description="Check or salvage bags.")
    commands = parser.add_subparsers(dest="command", required=True)
    recover = commands.add_parser("recover", help="salvage the sound messages of a damaged bag")
    recover.add_argument("bag", metavar="BAG", help="rosbag2 folder, folder of splits, .mcap")
    recover.add_argument("--out", metavar="OUT", required=True, help="new bag folder")
    recover.add_argument(
        "--force", action="store_true", help="replace an earlier lbl bag recover OUT"
    )
    check = commands.add_parser("check", help="say what is wrong with a bag, if anything")
    check.add_argument("bag", metavar="BAG", help="rosbag2 folder, folder of splits, .mcap")
    args = parser.parse_args(argv)
    try:
        if args.command == "recover":
            report = recover_bag(args.bag, args.out, args.force)
            for file in report.files:
                line = f"{file.path}: {file.salvaged} messages salvaged"
                if file.problems or file.left_out:
                    line += f", {file.left_out} left out ({file.problems} problem(s): "
                    line += f"{file.first_problem})"
                print(line)
            print(f"wrote {args.out}: {sum(report.counts.values())} messages salvaged")
        else:
            result = check_bag(args.bag)
            span_s = (result.end_ns - result.start_ns) * 1e-9
            print(f"{args.bag}: OK, {sum(result.counts.values())} messages over {span_s:.0f} s")
            print(f"  {_verified(result)}")
    except LblError as err:
        print(f"lbl bag {args.command}: {one_line(str(err))}", file=sys.stderr)
        return 2
    return 0

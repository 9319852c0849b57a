"""Seeded mutation fuzzing of every input parser; prints inputs, accepted, rejected by reason,
unhandled exceptions (must be zero) and inputs per second.

Inputs are valid samples mutated (bit flips, byte insertions and deletions, splices of two
samples, truncation, terminators, odd numbers such as ``nan`` or ``1e999``) plus 10 % random
bytes. Parsers: the deck-box reply parser in both dialects, the NMEA parser, the line framer
(with a well-formed sentinel line after every chunk of garbage, which must never be lost), the
CSV ping and attitude readers (on a temporary file, rewritten for every input), and the
Seaglider .eng start-line and data-row parsers.

Usage: ``python bench/fuzz_parsers.py [--inputs N] [--file-inputs M] [--seed S]``
(defaults 100000, 100000, 0; about 70 s on one core, most of it writing the CSV files).
"""

from __future__ import annotations

import argparse
import random
import re
import sys
import tempfile
import time
from collections import Counter
from collections.abc import Callable, Sequence
from pathlib import Path

from lbl_estimator.errors import InputError
from lbl_estimator.readers.csv_logs import read_attitude, read_pings
from lbl_nodes.devices.framing import LineFramer
from lbl_nodes.devices.gps_emulator import nmea_sentence
from lbl_nodes.devices.nmea import GpsFix, NmeaIgnored, parse_nmea_line
from lbl_nodes.devices.udb9000_dialect import (
    DS7000_DIALECT,
    NATIVE_DIALECT,
    DeckBoxReply,
    format_reply,
    parse_reply_line,
)
from sim.seaglider_files import _parse_eng_row, _parse_eng_start

ODD_TOKENS = (b"nan", b"inf", b"-inf", b"1e999", b"-1", b"0", b"99999999999", b"", b",", b" ")
TERMINATORS = (b"\r", b"\n", b"\r\n")
ENG_COLUMNS = ("elaps_t", "depth", "head", "pitchAng", "rollAng", "GC_phase")

#: One fuzz target: input bytes -> (accepted, reason if rejected).
Target = Callable[[bytes], tuple[bool, str]]


def mutate(rng: random.Random, samples: Sequence[bytes]) -> bytes:
    """A random mutation of one of ``samples`` (10 %: random bytes)."""
    if rng.random() < 0.1:
        return rng.randbytes(rng.randrange(0, 120))
    data = bytearray(rng.choice(samples))
    for _ in range(rng.randrange(1, 5)):
        at = rng.randrange(0, len(data) + 1)
        operation = rng.randrange(7)
        if operation == 0 and data:
            data[min(at, len(data) - 1)] ^= 1 << rng.randrange(8)
        elif operation == 1:
            data[at:at] = rng.randbytes(rng.randrange(1, 4))
        elif operation == 2:
            del data[at : at + rng.randrange(1, 4)]
        elif operation == 3:
            other = rng.choice(samples)
            data = data[:at] + other[rng.randrange(0, len(other) + 1) :]
        elif operation == 4:
            data = data[:at]
        elif operation == 5:
            data[at:at] = rng.choice(TERMINATORS)
        else:
            data[at:at] = rng.choice(ODD_TOKENS)
    return bytes(data)


def deck_box_target(dialect) -> tuple[Target, list[bytes]]:
    def target(line: bytes) -> tuple[bool, str]:
        parsed = parse_reply_line(dialect, line, listen_timeout_s=4.0)
        return (True, "") if isinstance(parsed, DeckBoxReply) else (False, parsed.reason.value)

    samples = [
        format_reply(dialect, f, t, sequence=s)
        for f, t, s in ((12.0, 1.3, 1), (9.0, 0.45, 22), (15.5, 3.9, 999))
    ]
    return target, samples


def nmea_target() -> tuple[Target, list[bytes]]:
    def target(line: bytes) -> tuple[bool, str]:
        parsed = parse_nmea_line(line)
        if isinstance(parsed, GpsFix):
            return True, ""
        if isinstance(parsed, NmeaIgnored):
            return False, "ignored_sentence"
        return False, parsed.reason.value

    bodies = (
        "GPRMC,123519,A,4807.038,N,01131.000,E,022.4,084.4,230394,003.1,W",
        "GPRMC,160000,V,,,,,,,150710,,",
        "GPGGA,123520,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,",
        "GPGSA,A,3,02,05,07,,,,,,,,,,1.5,0.9,1.3",
        "PGRMT,GPS 17x,P,P,R,R,P,,25,R",
    )
    return target, [nmea_sentence(body) for body in bodies]


def framer_target() -> tuple[Target, list[bytes]]:
    framer = LineFramer(max_line_bytes=128)
    sentinel = b"$SENTINEL*00"

    def target(chunk: bytes) -> tuple[bool, str]:
        before = framer.overlong_lines
        lines = framer.feed(chunk + b"\n" + sentinel + b"\r\n")
        if not lines or lines[-1] != sentinel:
            return False, "SENTINEL_LOST"  # counted as a failure below
        garbage_lines = len(lines) - 1
        if framer.overlong_lines > before:
            return False, "overlong_line"
        return garbage_lines > 0, "" if garbage_lines else "no_line"

    samples = [b"12.00 1 0 1300.0 0 0 0 0 0\r", nmea_sentence("GPGSA,A,3,,,,1.5,0.9,1.3")]
    samples.append(b"x" * 200)
    return target, samples


_DIGITS = re.compile(r"[-+]?\d[\d.e+-]*")


def _reason(err: InputError) -> str:
    """A short category for an InputError: its reason without the quoted value and numbers."""
    text = re.split(r"[:('\"]", err.reason, maxsplit=1)[0]
    return _DIGITS.sub("N", text).strip()[:48] or "input_error"


def csv_target(reader, header: bytes, rows: Sequence[bytes], path: Path) -> tuple[Target, list]:
    def target(content: bytes) -> tuple[bool, str]:
        path.write_bytes(content)
        try:
            reader(path)
        except InputError as err:
            return False, _reason(err)
        return True, ""

    samples = [b"\n".join(rows) + b"\n", b"\r\n".join(rows[:2]) + b"\r\n", rows[0]]
    return target, samples


def eng_start_target() -> tuple[Target, list[bytes]]:
    def target(line: bytes) -> tuple[bool, str]:
        try:
            _parse_eng_start("fuzz.eng", 1, line.decode("ascii", errors="replace"))
        except InputError as err:
            return False, _reason(err)
        return True, ""

    return target, [b"07 15 110 16 00 00", b"01 02 120 03 04 05"]


def eng_row_target() -> tuple[Target, list[bytes]]:
    def target(line: bytes) -> tuple[bool, str]:
        try:
            _parse_eng_row("fuzz.eng", 1, ENG_COLUMNS, line.decode("ascii", errors="replace"))
        except InputError as err:
            return False, _reason(err)
        return True, ""

    return target, [b"0.0 0.12 281.3 -1.2 0.4 1", b"1234.5 512.3 12.0 -18.9 -3.2 NaN"]


def fuzz(
    name: str,
    target: Target,
    samples: Sequence[bytes],
    count: int,
    seed: int,
    *,
    header: bytes = b"",
) -> int:
    """Run ``count`` inputs; print the figures; return the number of failures.

    With a ``header`` (CSV), 80 % of the inputs are the intact header and a mutated body, the
    rest a mutation of the whole file.
    """
    rng = random.Random(f"{seed}:{name}")
    accepted, rejected, unhandled = 0, Counter[str](), Counter[str]()
    examples: dict[str, bytes] = {}
    started = time.perf_counter()
    for _ in range(count):
        if header and rng.random() < 0.8:
            data = header + b"\n" + mutate(rng, samples)
        else:
            data = mutate(rng, [header + b"\n" + sample for sample in samples])
        try:
            ok, reason = target(data)
        except Exception as err:  # the point of a fuzz run: count what escapes
            key = f"{type(err).__name__}: {err}"[:100]
            unhandled[key] += 1
            examples.setdefault(key, data)
            continue
        if ok:
            accepted += 1
        else:
            rejected[reason] += 1
    elapsed = time.perf_counter() - started
    failures = sum(unhandled.values()) + rejected.pop("SENTINEL_LOST", 0)
    print(f"\n{name}: {count} inputs, {accepted} accepted, {sum(rejected.values())} rejected, "
          f"{failures} unhandled/lost, {count / elapsed:,.0f} inputs/s")  # fmt: skip
    for reason, n in rejected.most_common():
        print(f"    {n:>8}  {reason}")
    for key, n in unhandled.items():
        print(f"    UNHANDLED {n} × {key}; e.g. {examples[key][:80]!r}")
    return failures


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--inputs", type=int, default=100_000, help="inputs per line parser")
    parser.add_argument("--file-inputs", type=int, default=100_000, help="inputs per CSV reader")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    failures = 0
    with tempfile.TemporaryDirectory() as scratch:
        ping_header = b"time_s,beacon_id,beacon_north_m,beacon_east_m,beacon_depth_m,rtt_s"
        ping_rows = [b"0,1,1000,0,5,1.37", b"4,2,-500,866,5,", b"8,3,-500,-866,5,2.5"] * 3
        attitude_header = b"time_s,depth_m,heading_deg,roll_deg,pitch_deg,turn_rate_dps"
        attitude_rows = [b"%d,20,10,,," % t for t in range(0, 40, 4)]
        line_targets = [
            ("deck box reply (native)", *deck_box_target(NATIVE_DIALECT)),
            ("deck box reply (DS-7000)", *deck_box_target(DS7000_DIALECT)),
            ("NMEA line", *nmea_target()),
            ("line framer (+sentinel)", *framer_target()),
            ("Seaglider .eng %start", *eng_start_target()),
            ("Seaglider .eng data row", *eng_row_target()),
        ]
        for name, target, samples in line_targets:
            failures += fuzz(name, target, samples, args.inputs, args.seed)
        file_targets = [
            ("CSV pings", read_pings, ping_header, ping_rows),
            ("CSV attitude", read_attitude, attitude_header, attitude_rows),
        ]
        for name, reader, header, rows in file_targets:
            target, samples = csv_target(reader, header, rows, Path(scratch) / "fuzz.csv")
            failures += fuzz(name, target, samples, args.file_inputs, args.seed, header=header)
    print(f"\ntotal unhandled exceptions / lost lines: {failures}")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())

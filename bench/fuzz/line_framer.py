"""Byte streams into the ``LineFramer`` the drivers share: the real lines of a GPS second and a
deck-box reply, fed in chunks split at every byte and at random places, with their terminators
mixed (CR, LF, CRLF, LFCR), lines of exactly the length limit and one over it, NUL and bytes
outside ASCII, runs of garbage; after every case a well-formed sentinel line, which must come
out. An unmutated stream must come out line for line."""

from __future__ import annotations

import random
from collections.abc import Iterator

from bench.fuzz import Case, byte_flips, mixed
from lbl_nodes.devices.framing import LineFramer
from lbl_nodes.devices.gps_emulator import GpsEmulator
from lbl_nodes.devices.udb9000_dialect import NATIVE_DIALECT, format_reply

FORMAT = "line-framer"

#: The framer's line limit in these cases, bytes.
MAX_LINE_BYTES = 128
_SENTINEL = b"$SENTINEL*00"
_T0 = 1279209600.0


class _NullSink:
    def write(self, data: bytes) -> None:
        pass


def _stream() -> bytes:
    gps = GpsEmulator(_NullSink(), lambda t: (48.1, -122.4)).burst(_T0)
    return gps + format_reply(NATIVE_DIALECT, 12.0, 1.3715, sequence=3)


_STREAM = _stream()
_LINES = [line for line in _STREAM.replace(b"\r", b"\n").split(b"\n") if line]


class FramingError(Exception):
    """The framer lost the sentinel line, or changed an unmutated stream's lines."""


def _chunked(name: str, data: bytes, cuts: list[int]) -> Case:
    """A case whose bytes are ``data`` and whose chunk boundaries are ``cuts`` (in the name)."""
    return Case(f"{name}:{','.join(map(str, cuts))}", data)


def _systematic() -> list[Case]:
    cases = [_chunked("split", _STREAM, [at]) for at in range(len(_STREAM) + 1)]
    for terminator in (b"\r", b"\n", b"\r\n", b"\n\r", b"\r\r\n"):
        mixed_stream = terminator.join(_LINES) + terminator
        name = f"terminators-{terminator.hex()}"
        cases += [_chunked(name, mixed_stream, [at]) for at in range(0, len(mixed_stream), 7)]
    for length in (MAX_LINE_BYTES - 1, MAX_LINE_BYTES, MAX_LINE_BYTES + 1, 10 * MAX_LINE_BYTES):
        long_line = b"x" * length + b"\r\n"
        for at in (0, 1, length // 2, length, length + 1):
            cases.append(_chunked(f"long-{length}", long_line + _STREAM, [at]))
    for garbage_name, garbage in (("nul", b"\x00" * 40), ("high", bytes(range(128, 256)))):
        cases += [_chunked(f"garbage-{garbage_name}", garbage + _STREAM, [at]) for at in (0, 20)]
    return cases


def _random_case(rng: random.Random) -> Case:
    data = _STREAM
    family = rng.randrange(3)
    if family == 0:
        data = byte_flips(rng, data, rng.randrange(1, 8))
    elif family == 1:
        data = rng.randbytes(rng.randrange(1, 400))
    name = ("flipped", "random-bytes", "unmutated-random-split")[family]
    cuts = sorted(rng.randrange(len(data) + 1) for _ in range(rng.randrange(1, 6)))
    return _chunked(name, data, cuts)


def cases(seed: int) -> Iterator[Case]:
    """Endless framer cases, deterministic for ``seed``."""
    return mixed(random.Random(f"{seed}:{FORMAT}"), _systematic(), _random_case)


def run(case: Case) -> object:
    """Feed the case's chunks and then the sentinel to a new framer; returns the lines.

    Raises:
        FramingError: the sentinel did not come out last, or an unmutated stream came out
            changed.
    """
    framer = LineFramer(MAX_LINE_BYTES)
    cuts = [int(cut) for cut in case.name.rsplit(":", 1)[1].split(",")]
    pieces = [case.data[a:b] for a, b in zip([0, *cuts], [*cuts, len(case.data)], strict=True)]
    lines = [line for piece in pieces for line in framer.feed(piece)]
    lines += framer.feed(b"\n" + _SENTINEL + b"\r\n")
    if not lines or lines[-1] != _SENTINEL:
        raise FramingError(f"sentinel lost: {lines[-1:]!r}")
    if case.name.startswith(("split", "unmutated")) and lines[:-1] != _LINES:
        raise FramingError("an unmutated stream came out changed")
    return lines

"""NMEA 0183 lines into ``parse_nmea_line``: the GPS emulator's real GGA/RMC/GSA/PGRMT lines
(with and without a fix) and a GSV, each with one thing changed and the checksum recomputed
after it: a field replaced (non-finite, extreme, huge, empty, typed wrong), added or removed,
the sentence cut at every field boundary, its address swapped for another sentence's (other
types, other talkers, makers' proprietary addresses); plus checksums damaged, cuts at every byte
and plain byte flips."""

from __future__ import annotations

import datetime as dt
import functools
import operator
import random
from collections.abc import Iterator

from bench.fuzz import NUMBER_MUTATIONS, Case, byte_flips, mixed
from lbl_nodes.devices.gps_emulator import GpsEmulator
from lbl_nodes.devices.nmea import parse_nmea_line

FORMAT = "nmea"

_T0 = 1279209600.0  # 2010-07-15 16:00:00 UTC, a whole minute: the burst has a PGRMT
_DATE = dt.date(2010, 7, 15)
_GSV = "GPGSV,3,1,11,03,03,111,00,04,15,270,00,06,01,010,00,13,06,292,00"
#: Addresses to put on another sentence's fields.
_ADDRESSES = (
    "GPRMC", "GPGGA", "GNRMC", "GNGGA", "GPGSA", "GPGSV", "GPVTG", "GPZDA", "PGRMT", "PGRME",
    "PGRM", "PASHR", "PASH", "PUBX", "PTNL", "PSXN", "PKWD", "PMGN", "PRDI", "PSRF", "PNOR",
    "XXRMC", "gprmc", "GPRMCX", "RMC", "P", "GP",
)  # fmt: skip
_JUNK = ("A", "V", "N", "S", "E", "W", "M", "*", "$", "!", "\\", "ä", "12:34", "-", ".")


class _NullSink:
    def write(self, data: bytes) -> None:
        pass


def _bodies() -> list[str]:
    """Sentence bodies (no ``$``, no checksum) as the GPS emulator writes them."""
    bodies = []
    for fix_lost in (lambda t: False, lambda t: True):
        emulator = GpsEmulator(_NullSink(), lambda t: (48.1, -122.4), fix_lost=fix_lost)
        for line in emulator.burst(_T0).split(b"\r\n"):
            if line:
                bodies.append(line.decode("ascii")[1:].rsplit("*", 1)[0])
    return [*bodies, _GSV]


_BODIES = _bodies()


def _sentence(fields: list[str]) -> bytes:
    """``$fields*checksum``, the checksum recomputed (over UTF-8 bytes where not ASCII)."""
    body = ",".join(fields).encode("utf-8")
    return b"$%s*%02X" % (body, functools.reduce(operator.xor, body, 0))


def _systematic() -> list[Case]:
    cases = []
    for body in _BODIES:
        fields = body.split(",")
        kind = fields[0]
        for index in range(1, len(fields)):
            for mutation, text in NUMBER_MUTATIONS:
                changed = [*fields[:index], text, *fields[index + 1 :]]
                cases.append(Case(f"field-{mutation}:{kind}:{index}", _sentence(changed)))
            cases.append(
                Case(
                    f"field-removed:{kind}:{index}", _sentence(fields[:index] + fields[index + 1 :])
                )
            )
            cases.append(
                Case(
                    f"field-added:{kind}:{index}",
                    _sentence([*fields[:index], "1", *fields[index:]]),
                )
            )
        for count in range(len(fields) + 1):
            cases.append(Case(f"truncate-field:{kind}:{count}", _sentence(fields[:count])))
        for address in _ADDRESSES:
            cases.append(Case(f"address:{kind}->{address}", _sentence([address, *fields[1:]])))
            for count in range(1, 4):  # another sentence's address on a cut body
                cut = [address, *fields[1:count]]
                cases.append(Case(f"address-cut:{kind}->{address}:{count}", _sentence(cut)))
            if address.startswith("P"):  # a maker's address before this sentence's type
                prefixed = [address, kind[2:], *fields[1:]]
                cases.append(Case(f"address-prefix:{address}+{kind}", _sentence(prefixed)))
        line = _sentence(fields)
        for at in range(len(line)):
            cases.append(Case(f"truncate@{at}:{kind}", line[:at]))
        cases += [
            Case(f"checksum-wrong:{kind}", line[:-2] + (b"00" if line[-2:] != b"00" else b"11")),
            Case(f"checksum-lower:{kind}", line[:-2] + line[-2:].lower()),
            Case(f"checksum-missing:{kind}", line[:-3]),
            Case(f"checksum-long:{kind}", line + b"0"),
            Case(f"terminated:{kind}", line + b"\r\n"),
            Case(f"no-dollar:{kind}", line[1:]),
            Case(f"no-date:{kind}", line),
        ]
    return cases


def _random_case(rng: random.Random) -> Case:
    fields = rng.choice(_BODIES).split(",")
    kind = fields[0]
    family = rng.randrange(4)
    if family == 0:  # several fields replaced at once, checksum recomputed
        for _ in range(rng.randrange(1, 4)):
            index = rng.randrange(1, len(fields))
            fields[index] = rng.choice([*(text for _, text in NUMBER_MUTATIONS), *_JUNK])
        return Case(f"fields-random:{kind}", _sentence(fields))
    if family == 1:  # a field of random printable text, checksum recomputed
        index = rng.randrange(1, len(fields))
        fields[index] = "".join(chr(rng.randrange(32, 127)) for _ in range(rng.randrange(12)))
        return Case(f"field-text:{kind}:{index}", _sentence(fields))
    if family == 2:  # bit flips, checksum left as it was
        return Case(f"byte-flip:{kind}", byte_flips(rng, _sentence(fields), rng.randrange(1, 4)))
    splice = rng.choice(_BODIES).split(",")  # two sentences spliced, checksum recomputed
    cut = rng.randrange(1, len(fields))
    return Case(f"splice:{kind}+{splice[0]}", _sentence(fields[:cut] + splice[cut:]))


def cases(seed: int) -> Iterator[Case]:
    """Endless NMEA cases, deterministic for ``seed``."""
    return mixed(random.Random(f"{seed}:{FORMAT}"), _systematic(), _random_case)


def run(case: Case) -> object:
    """One line through the parser (with the date an earlier RMC gave, except ``no-date``)."""
    return parse_nmea_line(case.data, date=None if case.name.startswith("no-date") else _DATE)

"""Deck-box detection lines into ``parse_reply_line`` (shared by the two dialects' modules): the
lines the emulator writes (``format_reply``), each with one thing changed: a field replaced
(non-finite, extreme, huge, empty, typed wrong), added or removed, the separators changed, the
line cut at every byte and every field boundary, bytes outside ASCII, an embedded terminator,
plus plain byte flips and splices."""

from __future__ import annotations

import random
from collections.abc import Iterator

from bench.fuzz import NUMBER_MUTATIONS, Case, byte_flips, mixed
from lbl_nodes.devices.udb9000_dialect import DeckBoxDialect, format_reply, parse_reply_line

#: The listen window the parser is given, s (the report's 4 s).
LISTEN_TIMEOUT_S = 4.0
_REPLIES = (
    (12.0, 1.3715, 1),
    (9.0, 0.4501, 22),
    (15.5, 3.9999, 999),
    (7.0, 0.0, 0),
    (16.0, 4.0, 7),
)
_SEPARATORS = (("tab", "\t"), ("double-space", "  "), ("comma", ","), ("none", ""))


def _lines(dialect: DeckBoxDialect) -> list[bytes]:
    return [format_reply(dialect, f, t, sequence=s).rstrip(b"\r\n") for f, t, s in _REPLIES]


def _systematic(dialect: DeckBoxDialect) -> list[Case]:
    cases = []
    for line in _lines(dialect):
        fields = line.decode("ascii").split(" ")
        for index in range(len(fields)):
            for mutation, text in NUMBER_MUTATIONS:
                changed = [*fields[:index], text, *fields[index + 1 :]]
                cases.append(Case(f"field-{mutation}:{index}", " ".join(changed).encode()))
            removed = fields[:index] + fields[index + 1 :]
            cases.append(Case(f"field-removed:{index}", " ".join(removed).encode()))
            cases.append(
                Case(
                    f"field-added:{index}",
                    " ".join([*fields[:index], "0", *fields[index:]]).encode(),
                )
            )
        for count in range(len(fields) + 1):
            cases.append(Case(f"truncate-field:{count}", " ".join(fields[:count]).encode()))
        for at in range(len(line)):
            cases.append(Case(f"truncate@{at}", line[:at]))
        for name, separator in _SEPARATORS:
            cases.append(Case(f"separator-{name}", separator.join(fields).encode()))
        cases += [
            Case("terminated", line + dialect.line_ending),
            Case("crlf", line + b"\r\n"),
            Case("embedded-cr", line[:4] + b"\r" + line[4:]),
            Case("latin1", line[:-1] + b"\xb5"),
            Case("nul", line + b"\x00"),
            Case("leading-space", b" " + line),
            Case("echo", dialect.ping_command.encode()),
            Case("ok", dialect.ok_reply),
            Case("error", dialect.error_reply),
            Case("empty", b""),
        ]
    return cases


def _random_case(dialect: DeckBoxDialect, rng: random.Random) -> Case:
    lines = _lines(dialect)
    fields = rng.choice(lines).decode("ascii").split(" ")
    family = rng.randrange(3)
    if family == 0:
        for _ in range(rng.randrange(1, 3)):
            fields[rng.randrange(len(fields))] = rng.choice(NUMBER_MUTATIONS)[1]
        return Case("fields-random", " ".join(fields).encode("utf-8"))
    if family == 1:
        return Case("byte-flip", byte_flips(rng, rng.choice(lines), rng.randrange(1, 4)))
    other = rng.choice(lines)
    line = rng.choice(lines)
    return Case("splice", line[: rng.randrange(len(line))] + other[rng.randrange(len(other)) :])


def cases(dialect: DeckBoxDialect, name: str, seed: int) -> Iterator[Case]:
    """Endless deck-box cases in ``dialect``, deterministic for ``seed``."""
    rng = random.Random(f"{seed}:{name}")
    return mixed(rng, _systematic(dialect), lambda r: _random_case(dialect, r))


def run(dialect: DeckBoxDialect, case: Case) -> object:
    """One line through the dialect's parser."""
    return parse_reply_line(dialect, case.data, listen_timeout_s=LISTEN_TIMEOUT_S)

"""YAML configuration files into the project's loaders (shared by the estimator and node
configuration modules): a real shipped file, with one thing changed: a value replaced (the
numeric mutations, and YAML's own: null, booleans, lists and mappings where a scalar belongs,
dates, tags, aliases, anchors, base-60 and hex integers, ``.inf``), a key removed, renamed,
repeated or turned into a mapping, the file cut at every line boundary; and whole-file damage:
an alias bomb, deep nesting, several documents, tabs, a byte-order mark, bytes that are not
UTF-8, NUL, a top-level list or scalar; plus plain byte flips."""

from __future__ import annotations

import random
import re
from collections.abc import Callable, Iterator

from bench.fuzz import NUMBER_MUTATIONS, Case, byte_flips, mixed

#: Replacements for one value, (mutation kind, YAML text).
VALUE_MUTATIONS: tuple[tuple[str, str], ...] = (
    *((kind, text) for kind, text in NUMBER_MUTATIONS if kind not in ("empty", "control")),
    ("empty", ""),
    ("null", "null"),
    ("tilde", "~"),
    ("true", "true"),
    ("yes", "yes"),
    ("list", "[1, 2]"),
    ("empty-list", "[]"),
    ("mapping", "{a: 1}"),
    ("empty-mapping", "{}"),
    ("long-list", "[" + ", ".join(["1.5"] * 3000) + "]"),
    ("nested-lists", "[[[[1]]]]"),
    ("bad-date", "2024-13-45"),
    ("timestamp", "2010-07-15 16:00:00"),
    ("binary", "!!binary AAAA"),
    ("bad-binary", "!!binary '@@@'"),
    ("python-tag", "!!python/object/apply:os.system ['true']"),
    ("unknown-tag", "!foo bar"),
    ("set", "!!set {a, b}"),
    ("undefined-alias", "*nowhere"),
    ("anchor", "&here 1"),
    ("exponent", "1e-05"),
    ("yaml-inf", ".inf"),
    ("yaml-nan", ".NaN"),
    ("octal", "0o17"),
    ("old-octal", "017"),
    ("base60", "1:20:30"),
    ("huge-base60", ":".join(["59"] * 30)),
    ("huge-hex", "0x" + "f" * 40),
    ("quoted", "'1.5'"),
    ("block", "|\n    a\n    b"),
    ("flow-open", "[1, 2"),
    ("colon", "a: b"),
    ("percent", "%x"),
    ("escape", '"\\x"'),
    ("nul", "\x00"),
    ("control", "\x1b"),
    ("nel", "\x85"),
)

_LEAF = re.compile(
    r"^(?P<indent> *)(?P<key>[A-Za-z_]\w*):(?P<gap> +)(?P<value>[^#\n]*?)(?P<rest> *#.*)?$"
)
_PARENT = re.compile(r"^(?P<indent> *)(?P<key>[A-Za-z_]\w*):\s*$")


def _alias_bomb(levels: int) -> str:
    lines = ["bomb0: &b0 [1, 1, 1, 1, 1, 1, 1, 1, 1]"]
    lines += [f"bomb{k}: &b{k} [{', '.join([f'*b{k - 1}'] * 9)}]" for k in range(1, levels)]
    return "\n".join(lines) + "\n"


def _systematic(name: str, text: str, suffix: str) -> list[Case]:
    lines = text.splitlines(keepends=True)
    cases = []

    def edited(at: int, replacement: list[str]) -> bytes:
        return "".join([*lines[:at], *replacement, *lines[at + 1 :]]).encode("utf-8")

    for at, line in enumerate(lines):
        leaf, parent = _LEAF.match(line.rstrip("\n")), _PARENT.match(line.rstrip("\n"))
        match = leaf or parent
        if match is None:
            continue
        key, indent = match["key"], match["indent"]
        if leaf is not None:
            for mutation, value in VALUE_MUTATIONS:
                new = f"{indent}{key}: {value}\n"
                cases.append(Case(f"value-{mutation}:{name}:{key}", edited(at, [new]), suffix))
            nested = f"{indent}{key}:\n{indent}  inner: 1\n"
            cases.append(Case(f"value-mapping-block:{name}:{key}", edited(at, [nested]), suffix))
        else:
            cases.append(
                Case(f"parent-scalar:{name}:{key}", edited(at, [f"{indent}{key}: 1\n"]), suffix)
            )
        cases += [
            Case(f"key-removed:{name}:{key}", edited(at, []), suffix),
            Case(
                f"key-renamed:{name}:{key}", edited(at, [line.replace(key, key + "_x", 1)]), suffix
            ),
            Case(
                f"key-repeated:{name}:{key}",
                edited(at, [line, line]) if leaf else edited(at, [line]),
                suffix,
            ),
            Case(f"key-tab:{name}:{key}", edited(at, [line.replace(" ", "\t", 1)]), suffix),
        ]
    data = text.encode("utf-8")
    ends = [at + 1 for at, byte in enumerate(data) if byte == ord("\n")]
    cases += [Case(f"truncate-line@{at}:{name}", data[:at], suffix) for at in [0, *ends]]
    cases += [
        Case(f"truncate-mid-line@{at - 3}:{name}", data[: at - 3], suffix) for at in ends if at > 3
    ]
    cases += [
        Case(f"alias-bomb:{name}", (_alias_bomb(9) + text).encode(), suffix),
        Case(f"alias-small:{name}", ("a: &a 1\nb: *a\n" + text).encode(), suffix),
        Case(
            f"deep-flow:{name}",
            ("deep: " + "[" * 10_000 + "]" * 10_000 + "\n" + text).encode(),
            suffix,
        ),
        Case(
            "deep-block",
            ("".join(" " * i + f"k{i}:\n" for i in range(60)) + " " * 60 + "v\n").encode(),
            suffix,
        ),
        Case(f"two-documents:{name}", (text + "---\n" + text).encode(), suffix),
        Case(f"document-end:{name}", (text + "...\n").encode(), suffix),
        Case(f"bom:{name}", b"\xef\xbb\xbf" + data, suffix),
        Case(f"crlf:{name}", data.replace(b"\n", b"\r\n"), suffix),
        Case(f"latin1:{name}", data.replace(b": ", b": \xb5", 1), suffix),
        Case(f"utf16:{name}", text.encode("utf-16"), suffix),
        Case(f"nul:{name}", data + b"\x00", suffix),
        Case(f"top-list:{name}", b"- 1\n- 2\n", suffix),
        Case(f"top-scalar:{name}", b"42\n", suffix),
        Case(f"top-null:{name}", b"null\n", suffix),
        Case(f"only-comments:{name}", b"# nothing here\n", suffix),
        Case(f"empty-file:{name}", b"", suffix),
        Case(f"binary:{name}", bytes(range(256)), suffix),
        Case(f"huge-file:{name}", b"# " + b"x" * (2**20 + 10) + b"\n", suffix),
        Case(f"huge-key:{name}", f"{'k' * 100_000}: 1\n".encode(), suffix),
        Case(f"number-keys:{name}", b"1: 2\n3.5: 4\nnull: 5\ntrue: 6\n", suffix),
    ]
    return cases


def _random_case(name: str, text: str, suffix: str, rng: random.Random) -> Case:
    lines = text.splitlines(keepends=True)
    if rng.random() < 0.5:
        data = byte_flips(rng, text.encode("utf-8"), rng.randrange(1, 6))
        return Case(f"byte-flip:{name}", data, suffix)
    leaves = [at for at, line in enumerate(lines) if _LEAF.match(line.rstrip("\n"))]
    for at in rng.sample(leaves, k=min(len(leaves), rng.randrange(1, 4))):
        match = _LEAF.match(lines[at].rstrip("\n"))
        assert match is not None
        lines[at] = f"{match['indent']}{match['key']}: {rng.choice(VALUE_MUTATIONS)[1]}\n"
    return Case(f"values-random:{name}", "".join(lines).encode("utf-8"), suffix)


def cases(
    documents: dict[str, str], seed: int, label: str, suffix: str = ".yaml"
) -> Iterator[Case]:
    """Endless cases of the ``documents`` (name -> YAML text), deterministic for ``seed``."""
    systematic = [
        case for name, text in documents.items() for case in _systematic(name, text, suffix)
    ]
    names = sorted(documents)

    def random_case(rng: random.Random) -> Case:
        name = rng.choice(names)
        return _random_case(name, documents[name], suffix, rng)

    return mixed(random.Random(f"{seed}:{label}"), systematic, random_case)


def document_of(case: Case) -> str:
    """The name of the document a case was made from (its name's second part, if any)."""
    parts = case.name.split(":")
    return parts[1] if len(parts) > 1 else ""


def run(load: Callable[[object], object], case: Case) -> object:
    """The case's file through ``load``."""
    return load(case.path)

"""The bounded YAML loader: what safe_load lets through (alias bombs, deep nesting, huge integers,
repeated keys) is refused with the file and line; 1e-05 is a number."""

from pathlib import Path

import pytest

from lbl_estimator.errors import MAX_MESSAGE_CHARS, ReadError
from lbl_estimator.readers.yaml_input import load_yaml

ALIAS_BOMB = "a: &a [x, x, x, x, x, x, x, x, x]\n" + "".join(
    f"{name}: &{name} [{', '.join([f'*{previous}'] * 9)}]\n"
    for previous, name in zip("abcdefgh", "bcdefghi", strict=True)
)


def load(tmp_path: Path, text: str | bytes):
    path = tmp_path / "c.yaml"
    if isinstance(text, str):
        path.write_text(text, encoding="utf-8")
    else:
        path.write_bytes(text)
    return load_yaml(path)


def refused(tmp_path: Path, text: str | bytes) -> ReadError:
    with pytest.raises(ReadError) as caught:
        load(tmp_path, text)
    message = str(caught.value)
    assert message.startswith(str(tmp_path / "c.yaml"))
    assert len(message) <= MAX_MESSAGE_CHARS and "\n" not in message
    return caught.value


def test_plain_configuration_loads_with_exponent_floats_as_numbers(tmp_path: Path) -> None:
    data = load(tmp_path, "tat_s: 0.02\nnoise:\n  rtt_variance_s2: 1e-05\n  psd: [1E3, -2e-1, 3]\n")
    assert data == {"tat_s": 0.02, "noise": {"rtt_variance_s2": 1e-05, "psd": [1000.0, -0.2, 3]}}
    assert load(tmp_path, "") is None
    assert load(tmp_path, "a: '1e-05'\n") == {"a": "1e-05"}  # quoted stays text


@pytest.mark.parametrize(
    ("text", "line", "reason"),
    [
        (ALIAS_BOMB, 2, "alias *a refused"),
        ("a: &x 1\nb: *x\n", 2, "alias *x refused"),
        ("a: " + "[" * 100_000 + "]" * 100_000 + "\n", 1, "nest"),  # libyaml's limit or ours
        ("".join(" " * i + f"k{i}:\n" for i in range(40)) + " " * 40 + "v\n", 21, "nested deeper"),
        ("tat_s: " + "9" * 5000 + "\n", 1, "integer of 5000 characters refused"),
        ("tat_s: 0x" + "f" * 20 + "\n", 1, "beyond ±2**63"),
        ("tat_s: " + ":".join(["59"] * 2000) + "\n", 1, "characters refused"),  # base 60
        ("tat_s: 1\ncycle_s: 2\ntat_s: 3\n", 3, "key 'tat_s' given twice (first on line 1)"),
        ("start: 2024-13-45\n", 1, "month must be in 1..12"),
        ("a: [1, 2\n", 2, "invalid YAML"),
        ("a: \x00\n", 1, "characters are not allowed"),
        ("a: !!python/object:os.system x\n", 1, "could not determine a constructor"),
        ("tat_s: 1\n2: 3\n", 2, "key '2' is not a name"),
        ("null: 1\n", 1, "key 'null' is not a name"),
    ],
    ids=[
        "alias-bomb",
        "alias",
        "deep-flow",
        "deep-block",
        "huge-int",
        "huge-hex",
        "huge-base60",
        "repeated-key",
        "bad-timestamp",
        "unclosed",
        "nul",
        "python-tag",
        "integer-key",
        "null-key",
    ],
)
def test_refused_with_file_and_line(tmp_path: Path, text: str, line: int, reason: str) -> None:
    err = refused(tmp_path, text)
    assert err.line == line
    assert reason in err.reason


def test_binary_file_is_refused_with_its_byte_offset(tmp_path: Path) -> None:
    err = refused(tmp_path, b"tat_s: 0.02\n\x89PNG\r\n\x1a\n\x00\x00")
    assert err.offset == 12 and "not UTF-8" in err.reason


def test_oversized_file_is_refused_unread(tmp_path: Path) -> None:
    err = refused(tmp_path, "# " + "x" * 2**20 + "\n")
    assert "more than 1048576 are refused" in err.reason

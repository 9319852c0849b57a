"""The output rule on every bag command that writes (lbl merge, lbl bag recover, lbl smooth,
lbl replay, lbl field-day; lbl report's page never inside its bag): the same --force, an output
that is, holds or lies inside an input refused even with --force, --force replacing only the
command's own earlier output, and the refusal made before any input is read."""

from __future__ import annotations

import shutil
from collections.abc import Callable
from pathlib import Path

import pytest

from lbl_estimator.errors import OutputPathError
from lbl_nodes.bagfiles import merge, recover, smooth
from lbl_nodes.bagfiles.typestore import TOPIC_TYPES
from lbl_nodes.bagfiles.write import TopicSpec, write_bag
from lbl_nodes.cli import field_day
from lbl_nodes.replay import main as replay_main
from lbl_nodes.replay import replay_bag
from lbl_nodes.report.html import main as report_main
from lbl_nodes.topics import TOPICS

Messages = list[tuple[str, int, bytes]]
#: A command: (its main, the arguments before --out for the bag folder(s) given).
Command = Callable[[list[Path]], tuple[Callable[[list[str]], int], list[str]]]


def _merge(bags: list[Path]) -> tuple[Callable[[list[str]], int], list[str]]:
    return merge.main, [str(bag) for bag in bags]


def _recover(bags: list[Path]) -> tuple[Callable[[list[str]], int], list[str]]:
    return recover.main, ["recover", str(bags[0])]


def _smooth(bags: list[Path]) -> tuple[Callable[[list[str]], int], list[str]]:
    return smooth.main, [str(bags[0])]


COMMANDS = {"merge": _merge, "bag recover": _recover, "smooth": _smooth}


@pytest.fixture
def bags(tmp_path: Path, day_topic_messages: Messages) -> list[Path]:
    """Two overlapping bags of the simulated day (a: all but the truth, b: the truth)."""
    made = []
    for name, keep in (
        ("a", lambda t: t != TOPICS["truth"]),
        ("b", lambda t: t == TOPICS["truth"]),
    ):
        messages = [m for m in day_topic_messages if keep(m[0])]
        topics = {topic: TopicSpec(TOPIC_TYPES[topic]) for topic, _, _ in messages}
        write_bag(tmp_path / name, topics, messages)
        made.append(tmp_path / name)
    return made


def _tree(folder: Path) -> dict[str, bytes]:
    return {
        p.relative_to(folder).as_posix(): p.read_bytes() for p in folder.rglob("*") if p.is_file()
    }


def _error(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and len(err) <= 220 and "Traceback" not in err
    return err


@pytest.mark.parametrize("command", COMMANDS.values(), ids=COMMANDS.keys())
def test_an_output_that_is_or_lies_in_an_input_is_refused_even_with_force(
    command: Command, bags: list[Path], capsys: pytest.CaptureFixture[str]
) -> None:
    main, head = command(bags)
    before = _tree(bags[0])
    for out, words in ((bags[0], "is the input"), (bags[0] / "x", "lies inside the input")):
        assert main([*head, "--out", str(out), "--force"]) == 2
        assert words in _error(capsys)
    holder = bags[0].parent / "holder"
    holder.mkdir()
    shutil.move(bags[0], holder / bags[0].name)
    moved = holder / bags[0].name
    main, head = command([moved, *bags[1:]])
    assert main([*head, "--out", str(holder), "--force"]) == 2
    assert "contains the input" in _error(capsys)
    assert _tree(moved) == before


@pytest.mark.parametrize(
    "command",
    [  # lbl smooth runs the filter and the smoother over the day: with make test
        pytest.param(c, id=n, marks=[pytest.mark.slow] if n == "smooth" else [])
        for n, c in COMMANDS.items()
    ],
)
def test_force_replaces_only_the_commands_own_output(
    command: Command, bags: list[Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    main, head = command(bags)
    out = tmp_path / "out"
    assert main([*head, "--out", str(out)]) == 0
    assert main([*head, "--out", str(out)]) == 2
    assert "use --force" in _error(capsys)
    assert main([*head, "--out", str(out), "--force"]) == 0  # its own earlier output
    (out / "notes.txt").write_text("added by hand")
    assert main([*head, "--out", str(out), "--force"]) == 2
    assert "notes.txt" in _error(capsys)
    assert (out / "notes.txt").read_text() == "added by hand"
    other = tmp_path / "other"
    other.mkdir()
    (other / "mine.csv").write_text("1,2\n")
    assert main([*head, "--out", str(other), "--force"]) == 2
    assert "not written by" in _error(capsys)
    assert (other / "mine.csv").read_text() == "1,2\n"


@pytest.mark.parametrize("command", COMMANDS.values(), ids=COMMANDS.keys())
def test_the_output_is_refused_before_any_input_is_read(
    command: Command, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    garbage = [tmp_path / "g1.mcap", tmp_path / "g2.mcap"]
    for path in garbage:
        path.write_bytes(b"not a bag at all")
    out = tmp_path / "theirs"
    out.mkdir()
    (out / "keep.txt").write_text("keep")
    main, head = command(garbage)
    assert main([*head, "--out", str(out), "--force"]) == 2
    assert "not written by" in _error(capsys)  # the output's refusal, not the bag's problem


def test_replay_refuses_its_input_and_foreign_folders_before_starting_ros(
    bags: list[Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(OutputPathError, match="is the input"):
        replay_bag(bags[0], bags[0], rate=0, force=True)
    theirs = tmp_path / "theirs"
    theirs.mkdir()
    (theirs / "keep.txt").write_text("keep")
    assert replay_main([str(bags[0]), "--out", str(theirs), "--force", "--rate", "0"]) == 2
    assert "not written by lbl replay" in _error(capsys)
    assert (theirs / "keep.txt").read_text() == "keep"


def test_field_day_force_never_deletes_a_folder_it_did_not_write(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    (tmp_path / "keep.txt").write_text("precious")
    assert field_day.main(["--hours", "0.01", "--out", str(tmp_path), "--force"]) == 2
    assert "not written by lbl field-day" in _error(capsys)
    assert (tmp_path / "keep.txt").read_text() == "precious"


def test_report_is_never_written_into_its_bag(
    bags: list[Path], capsys: pytest.CaptureFixture[str]
) -> None:
    before = _tree(bags[0])
    for out, words in ((bags[0], "is the input"), (bags[0] / "report", "lies inside the input")):
        assert report_main([str(bags[0]), "--out", str(out), "--force"]) == 2
        assert words in _error(capsys)
    assert _tree(bags[0]) == before

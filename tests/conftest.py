"""Test-wide settings (DDS discovery on loopback, one ROS domain per test process, seeded
property tests), the check that every test starting DDS is marked ``graph``, and the fixtures
that find the real Seaglider and GNSS-A files."""

import contextlib
import os
import subprocess
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
# Parallel test runs on one machine must not see each other's nodes: pick a domain per process
# (valid Fast DDS domains on Linux are 0-101; 1-99 here).
os.environ.setdefault("ROS_DOMAIN_ID", str(1 + os.getpid() % 99))
# Jazzy skips field type checks unless asked; unchecked wrong types serialize as garbage.
os.environ.setdefault("ROS_PYTHON_CHECK_FIELDS", "1")

# Property tests are seeded like everything else (the same examples on every run), and never
# fail on a loaded machine for taking long.
from hypothesis import settings

settings.register_profile("project", derandomize=True, deadline=None, print_blob=True)
settings.load_profile("project")


def _shared_data(folder: str, variable: str, probe: str, what: str) -> Path:
    """$``variable`` or <repo>/../shared/data/``folder`` (read in place), if it holds
    ``probe``; else the test is skipped."""
    default = Path(__file__).resolve().parents[2] / "shared" / "data" / folder
    directory = Path(os.environ.get(variable, default))
    if not (directory / probe).is_file():
        pytest.skip(f"real {what} files not found in {directory} (set {variable})")
    return directory


@pytest.fixture(scope="session")
def seaglider_dir() -> Path:
    """Directory of the real dive files (the test is skipped without them)."""
    return _shared_data("seaglider", "LBL_SEAGLIDER_DATA", "p5610002.eng", "Seaglider")


@pytest.fixture(scope="session")
def gnssa_dir() -> Path:
    """Directory of the real GNSS-A survey files, GARPOS sample data of site SAGA (the test is
    skipped without them)."""
    return _shared_data("gnssa_saga", "LBL_GNSSA_DATA", "SAGA.1903.kaiyo_k4-obs.csv", "GNSS-A")


@pytest.fixture
def silent_fifo(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Callable[[str], Path]:
    """Makes a FIFO of the given name in ``tmp_path`` that no one writes to, with the text
    readers' wait for data cut to 0.2 s."""
    monkeypatch.setattr("lbl_estimator.readers.text_input.DEFAULT_TIMEOUT_S", 0.2)

    def make(name: str) -> Path:
        fifo = tmp_path / name
        os.mkfifo(fifo)
        return fifo

    return make


#: What a command line that starts ROS nodes (DDS) contains: a node module, the stepped
#: ranging node, a console script of a node, or an ``lbl`` command that runs nodes.
_NODE_COMMANDS = (
    "lbl_nodes.nodes.",
    "lbl_nodes.harness.stepped_ranging",
    "lbl_nodes.harness.master",
    "lbl-",
)
_DDS_SUBCOMMANDS = ("launch", "node", "field-day", "replay", "monitor")


def _starts_nodes(command: Any) -> bool:
    words = [str(word) for word in command] if isinstance(command, list | tuple) else [command]
    if any(marker in word for word in words for marker in _NODE_COMMANDS):
        return True
    runs_lbl = any(word.endswith(("lbl", "lbl_nodes.cli")) for word in words)
    return runs_lbl and any(word in _DDS_SUBCOMMANDS for word in words)


@contextlib.contextmanager
def _no_dds(item: pytest.Item) -> Iterator[None]:
    """Inside: rclpy.init and a subprocess running nodes fail the test, which is not marked
    ``graph`` (the tier ``make test-fast`` runs without DDS)."""
    import rclpy  # noqa: PLC0415 (only once a test is collected: the fast tier stays light)

    where = f"{item.nodeid} starts DDS but is not marked @pytest.mark.graph"
    real_init, real_popen_init = rclpy.init, subprocess.Popen.__init__

    def refuse_init(*args: Any, **kwargs: Any) -> None:
        pytest.fail(f"{where} (rclpy.init)", pytrace=False)

    def checked_popen_init(self: Any, args: Any, *rest: Any, **kwargs: Any) -> None:
        if _starts_nodes(args):
            pytest.fail(f"{where} (a node process: {args!r})", pytrace=False)
        real_popen_init(self, args, *rest, **kwargs)

    rclpy.init = refuse_init
    subprocess.Popen.__init__ = checked_popen_init  # type: ignore[method-assign]
    try:
        yield
    finally:
        rclpy.init = real_init
        subprocess.Popen.__init__ = real_popen_init  # type: ignore[method-assign]


@pytest.hookimpl(wrapper=True)
def pytest_runtest_setup(item: pytest.Item) -> Any:
    if item.get_closest_marker("graph") is not None:
        return (yield)
    with _no_dds(item):
        return (yield)


@pytest.hookimpl(wrapper=True)
def pytest_runtest_call(item: pytest.Item) -> Any:
    if item.get_closest_marker("graph") is not None:
        return (yield)
    with _no_dds(item):
        return (yield)

"""A quick seeded slice of the structure-aware fuzzer: the first cases of every format module of
``bench/fuzz/`` through the real readers, with the runner's verdict (no exception but the
project's own, messages of one short line, no case over the hang limit). The full run is
``bench/fuzz_parsers.py`` (100,000 cases per format)."""

from __future__ import annotations

import os
import signal
import sys
import time
import types
from collections.abc import Iterator

import pytest

from bench import fuzz_parsers
from bench.fuzz import Case

#: Cases per format in the slice (each format's systematic and random families interleave, so
#: these sample every family). The estimator configuration costs most: ~50 ms a case, most of
#: it in parsing the packaged defaults again for every file.
SLICE = 200

MODULES, BROKEN = fuzz_parsers.format_modules()


def test_every_format_module_imports_and_the_issue_12_formats_are_there() -> None:
    assert BROKEN == {}
    expected = {
        "nmea", "udb9000-native", "udb9000-ds7000", "line-framer", "csv-pings", "csv-attitude",
        "csv-truth", "ctd-table", "estimator-config", "node-config", "seaglider",
    }  # fmt: skip
    assert expected <= {module.FORMAT for module in MODULES}


#: Formats whose slice takes seconds (a real recorder node, HDF5 files, the estimator's whole
#: configuration per case): with ``make test``, not in the quick tier.
SLOW_FORMATS = {"mcap", "seaglider", "node-config", "estimator-config"}


@pytest.mark.filterwarnings("ignore::lbl_estimator.sound_speed.SoundSpeedRangeWarning")
@pytest.mark.parametrize(
    "module",
    [
        pytest.param(m, id=m.FORMAT, marks=[pytest.mark.slow] if m.FORMAT in SLOW_FORMATS else [])
        for m in MODULES
    ],
)
def test_a_seeded_slice_has_no_failure_and_no_hang(module: types.ModuleType) -> None:
    counts = fuzz_parsers.run_cases(module, seed=0, start=0, stop=SLICE)
    assert counts.cases == SLICE
    examples = [example for found in counts.examples.values() for example in found]
    assert not counts.failures, examples
    assert not counts.hangs
    # The slice samples several mutation kinds (the Seaglider module names its cases by file
    # first: .eng, .log, .nc, each with its own mutations).
    assert len(counts.kinds) >= (3 if module.FORMAT == "seaglider" else 5)


def test_the_cases_are_the_same_for_a_seed() -> None:
    module = MODULES[0]
    first = [case.name for case, _ in zip(module.cases(3), range(50), strict=False)]
    again = [case.name for case, _ in zip(module.cases(3), range(50), strict=False)]
    assert first == again


def _format_module(name: str, run) -> types.ModuleType:
    module = types.ModuleType(name)

    def cases(seed: int) -> Iterator[Case]:
        while True:
            yield Case("slow:1", b"x")
            yield Case("fine:1", b"y")

    module.FORMAT, module.cases, module.run = name, cases, run
    return module


def test_a_case_over_the_hang_limit_is_stopped_by_the_alarm_and_counted() -> None:
    module = _format_module("sleepy", lambda case: time.sleep(5) if case.data == b"x" else None)
    started = time.monotonic()
    counts = fuzz_parsers.run_cases(module, seed=0, start=0, stop=4, hang_s=0.2)
    assert time.monotonic() - started < 3.0
    assert counts.hangs == ["slow:1", "slow:1"]
    assert counts.accepted == {"NoneType": 2}


def _watched(monkeypatch: pytest.MonkeyPatch, module: types.ModuleType, count: int):
    """``count`` cases of ``module`` through the runner's workers and watchdog, with a 0.5 s
    hang limit and 1 s of slack (the worker imports the module by its name)."""
    monkeypatch.setitem(sys.modules, module.__name__, module)
    monkeypatch.setattr(fuzz_parsers, "WATCHDOG_SLACK_S", 1.0)
    return fuzz_parsers.fuzz_format(module, count=count, seed=0, hang_s=0.5)


@pytest.mark.slow
def test_a_worker_stuck_where_the_alarm_cannot_reach_is_killed_and_the_run_goes_on(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    def blocked(case: Case) -> None:
        if case.data == b"x":
            signal.pthread_sigmask(signal.SIG_BLOCK, [signal.SIGALRM])  # as inside C code
            time.sleep(60)

    started = time.monotonic()
    counts = _watched(monkeypatch, _format_module("stuck", blocked), 4)
    assert time.monotonic() - started < 30.0
    assert counts.cases == 4
    assert counts.hangs == ["slow:1", "slow:1"]
    assert counts.accepted == {"NoneType": 2}


@pytest.mark.slow
@pytest.mark.timeout(60)
def test_a_slow_prepare_is_not_a_hang_and_the_workers_have_its_seeds(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    seeds: dict[str, bytes] = {}
    prepared: list[float] = []

    def prepare() -> None:  # cached, as every format module's: built once per process
        if seeds:
            return
        time.sleep(2.0)  # as the MCAP recorder node under load: over hang limit + slack
        seeds["seed"] = b"y"
        prepared.append(time.monotonic())

    def cases(seed: int) -> Iterator[Case]:
        while True:
            yield Case("seeded:1", seeds["seed"])  # KeyError in a worker without the seeds

    module = _format_module("seeded", lambda case: None)
    module.cases, module.prepare = cases, prepare
    counts = _watched(monkeypatch, module, 3)
    assert len(prepared) == 1  # here, before the worker: not once per worker
    assert (counts.cases, counts.hangs, dict(counts.failures)) == (3, [], {})
    assert counts.accepted == {"NoneType": 3}


@pytest.mark.slow
@pytest.mark.timeout(60)
def test_a_worker_that_stalls_before_its_first_case_ends_the_format_with_a_failure(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    runner = os.getpid()

    def cases(seed: int) -> Iterator[Case]:
        if os.getpid() != runner:  # as a library that deadlocks in a forked worker
            time.sleep(60)
        yield Case("never:1", b"x")

    module = _format_module("stalled", lambda case: None)
    module.cases = cases
    started = time.monotonic()
    counts = _watched(monkeypatch, module, 3)
    assert time.monotonic() - started < 30.0  # two workers killed, not one per case forever
    assert counts.failures == {"the format module's worker stalls before its first case": 1}

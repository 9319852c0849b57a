"""Structure-aware fuzzing of every reader of outside input (issue 12): runs each format module
of ``bench/fuzz/`` and prints, per format, the cases, how many the reader accepted (by what it
returned) and rejected (by reason), the failures (an exception other than the project's own, an
error message over 200 characters or on several lines; the first reproductions shown), the
hangs (a case over 10 s), the slowest case and the time taken; then the counts per mutation
kind.

Each format runs in a worker process: a case is stopped by an alarm after the hang limit, and a
worker stuck where the alarm cannot reach (inside C code) is killed and restarted after the
case it was stuck on. A format's seeds are built first (its ``prepare()``), in this process and
untimed, before the worker and its watchdog start (the workers are forked: they have them).
Exit status 1 when any format has a failure or a hang.

Usage: ``python bench/fuzz_parsers.py [--cases N] [--seed S] [--format NAME ...] [--list]``
(defaults: 100,000 cases per format, seed 0, every format). A failure's reproduction starts with
its case number: ``next(itertools.islice(module.cases(seed), number, None))`` is the case.
"""

from __future__ import annotations

import argparse
import importlib
import itertools
import multiprocessing
import pkgutil
import signal
import sys
import tempfile
import time
import warnings
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from types import ModuleType
from typing import Any, NamedTuple

if __package__ in (None, ""):  # run as a script: the repository root holds the bench package
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import bench.fuzz
from bench.fuzz import Case, kind_of, outcome, prepare, run_case

#: A case running longer than this is a hang, s.
HANG_S = 10.0
#: How long past the hang limit a silent worker is given before it is killed, s.
WATCHDOG_SLACK_S = 10.0
#: How often a worker reports its counts, s.
_REPORT_EVERY_S = 1.0
#: Reproductions kept per failure.
_EXAMPLES = 3


class _Hang(BaseException):
    """Raised by the alarm inside a case that runs too long (not an Exception: readers that
    catch Exception must not swallow it)."""


@dataclass
class Counts:
    """What a run of cases found (mergeable: a worker sends its counts in parts)."""

    cases: int = 0
    accepted: Counter[str] = field(default_factory=Counter)
    rejected: Counter[str] = field(default_factory=Counter)
    failures: Counter[str] = field(default_factory=Counter)
    examples: dict[str, list[str]] = field(default_factory=dict)
    hangs: list[str] = field(default_factory=list)
    kinds: dict[str, Counter[str]] = field(default_factory=dict)
    slowest: tuple[float, str] = (0.0, "")
    next_index: int = 0

    def add(self, other: Counts) -> None:
        """Merge ``other`` into these counts."""
        self.cases += other.cases
        self.accepted.update(other.accepted)
        self.rejected.update(other.rejected)
        self.failures.update(other.failures)
        for key, examples in other.examples.items():
            kept = self.examples.setdefault(key, [])
            kept += examples[: _EXAMPLES - len(kept)]
        self.hangs += other.hangs
        for kind, counter in other.kinds.items():
            self.kinds.setdefault(kind, Counter()).update(counter)
        self.slowest = max(self.slowest, other.slowest)

    def record(
        self, index: int, case: Case, ended: tuple[str, str], elapsed_s: float, error: Any
    ) -> None:
        """Count how case number ``index`` ended: (status, detail)."""
        status, detail = ended
        self.cases += 1
        self.kinds.setdefault(kind_of(case.name), Counter())[status] += 1
        self.slowest = max(self.slowest, (elapsed_s, case.name))
        if status == "accepted":
            self.accepted[detail] += 1
        elif status == "rejected":
            self.rejected[detail] += 1
        elif status == "hang":
            self.hangs.append(case.name)
        else:
            self.failures[detail] += 1
            examples = self.examples.setdefault(detail, [])
            if len(examples) < _EXAMPLES:
                message = f"{type(error).__name__}: {error}"[:160] if error else ""
                examples.append(f"#{index} {case.name}: {case.data[:100]!r} -> {message}")


def format_modules() -> tuple[list[ModuleType], dict[str, str]]:
    """Every format module of ``bench/fuzz/`` (names starting with ``_`` are helpers), and the
    modules that could not be used (name -> why)."""
    modules, broken = [], {}
    for info in sorted(pkgutil.iter_modules(bench.fuzz.__path__), key=lambda m: m.name):
        if info.name.startswith("_"):
            continue
        try:
            module = importlib.import_module(f"bench.fuzz.{info.name}")
        except Exception as err:  # another author's module may not import on this branch
            broken[info.name] = f"does not import: {type(err).__name__}: {err}"
            continue
        missing = [name for name in ("FORMAT", "cases", "run") if not hasattr(module, name)]
        if missing:
            broken[info.name] = f"lacks {', '.join(missing)}"
        else:
            modules.append(module)
    return modules, broken


def _on_alarm(signum: int, frame: object) -> None:
    raise _Hang


def run_cases(
    module: ModuleType,
    seed: int,
    start: int,
    stop: int,
    *,
    skip: frozenset[int] = frozenset(),
    report: Any = None,
    current: Any = None,
    hang_s: float = HANG_S,
) -> Counts:
    """Run cases ``start`` to ``stop - 1`` of ``module.cases(seed)`` (but those in ``skip``);
    returns the counts not yet reported. With ``report`` (a callable taking Counts), counts are
    handed to it about every second; ``current`` (a shared integer) holds the index of the case
    being run. ``Counts.next_index`` says where the counts handed over end. The module's seeds
    are built (:func:`bench.fuzz.prepare`) before the first case is timed. An alarm set before
    (e.g. a test's timeout) is set again afterwards."""
    prepare(module)
    counts = Counts(next_index=start)
    previous = signal.signal(signal.SIGALRM, _on_alarm)
    previous_alarm_s, _ = signal.getitimer(signal.ITIMER_REAL)
    began = last_report = time.monotonic()
    try:
        with tempfile.TemporaryDirectory(prefix="fuzz-") as scratch:
            stream = itertools.islice(module.cases(seed), start, stop)
            for index, case in enumerate(stream, start):
                if index in skip:
                    continue
                if current is not None:
                    current.value = index
                started = time.perf_counter()
                signal.setitimer(signal.ITIMER_REAL, hang_s)
                try:
                    result, error = run_case(module.run, case, Path(scratch))
                    status, detail = outcome(result, error)
                except _Hang:
                    error, status, detail = None, "hang", ""
                finally:
                    signal.setitimer(signal.ITIMER_REAL, 0)
                elapsed = time.perf_counter() - started
                if elapsed > hang_s:
                    status, detail = "hang", ""
                counts.record(index, case, (status, detail), elapsed, error)
                counts.next_index = index + 1
                if report is not None and time.monotonic() - last_report > _REPORT_EVERY_S:
                    report(counts)
                    counts, last_report = Counts(next_index=index + 1), time.monotonic()
    finally:
        signal.signal(signal.SIGALRM, previous)
        if previous_alarm_s > 0:
            left_s = previous_alarm_s - (time.monotonic() - began)
            signal.setitimer(signal.ITIMER_REAL, max(left_s, 1e-3))
    return counts


class _Job(NamedTuple):
    """What a worker runs: cases ``start`` to ``stop - 1`` (but ``skip``) of a format module."""

    module: str
    seed: int
    start: int
    stop: int
    skip: frozenset[int]
    hang_s: float


def _worker(job: _Job, pipe: Any, current: Any) -> None:
    """Run ``job``, reporting on ``pipe``; ends with None, after the text of an error of the
    format module itself if it failed."""
    warnings.simplefilter("ignore")  # readers' warnings (e.g. Mackenzie's validity) are no verdict
    try:
        module = importlib.import_module(job.module)
        counts = run_cases(
            module, job.seed, job.start, job.stop, skip=job.skip, report=pipe.send,
            current=current, hang_s=job.hang_s,
        )  # fmt: skip
        pipe.send(counts)
    except Exception as err:  # a defect of the format module (its generator), not of a reader
        pipe.send(f"the format module failed: {type(err).__name__}: {err}")
    pipe.send(None)


def fuzz_format(module: ModuleType, count: int, seed: int, hang_s: float = HANG_S) -> Counts:
    """``count`` cases of one format in a worker process; a worker that stops answering (stuck
    where the alarm cannot reach) is killed, its case counted as a hang, and a new worker goes
    on after it (a worker that dies twice at the same case, before any case of its own, ends
    the format with a failure). The module's seeds are built here first, before any worker and
    its watchdog start (a forked worker inherits them). Returns the counts."""
    prepare(module)
    context = multiprocessing.get_context("fork")
    total = Counts()
    start, skip = 0, frozenset[int]()
    while True:
        receiver, sender = context.Pipe(duplex=False)
        current = context.Value("q", start)
        job = _Job(module.__name__, seed, start, count, skip, hang_s)
        worker = context.Process(target=_worker, args=(job, sender, current), daemon=True)
        worker.start()
        sender.close()
        heard_at = time.monotonic()
        finished = False
        while not finished:
            if receiver.poll(1.0):
                try:
                    message = receiver.recv()
                except EOFError:  # the worker died (e.g. a segfault in a C extension)
                    break
                finished = message is None
                if isinstance(message, str):
                    total.failures[message] += 1
                elif message is not None:
                    total.add(message)
                    start, heard_at = message.next_index, time.monotonic()
            elif time.monotonic() - heard_at > hang_s + WATCHDOG_SLACK_S:
                worker.kill()
                break
        worker.join()
        receiver.close()
        if finished:
            return total
        stuck = current.value
        if stuck in skip:  # died again before reaching a new case: its start-up is what hangs
            total.failures["the format module's worker stalls before its first case"] += 1
            return total
        skip |= {stuck}  # every stuck case stays skipped: the next worker restarts before it
        case = next(itertools.islice(module.cases(seed), stuck, None))
        status = "hang" if worker.exitcode == -signal.SIGKILL else "failure"
        total.record(stuck, case, (status, f"worker died (exit {worker.exitcode})"), hang_s, None)


def print_counts(name: str, counts: Counts, elapsed_s: float) -> None:
    """The figures of one format."""
    rejected, failures = sum(counts.rejected.values()), sum(counts.failures.values())
    accepted = sum(counts.accepted.values())
    print(f"\n{name}: {counts.cases:,} cases in {elapsed_s:.1f} s; accepted {accepted:,}, "
          f"rejected {rejected:,}, failures {failures:,}, hangs {len(counts.hangs)}; slowest "
          f"{counts.slowest[0] * 1e3:.1f} ms ({counts.slowest[1]})")  # fmt: skip
    print("  accepted as: " + ", ".join(f"{k} {n:,}" for k, n in counts.accepted.most_common()))
    print("  rejected by reason:")
    for reason, n in counts.rejected.most_common(25):
        print(f"    {n:>9,}  {reason}")
    if len(counts.rejected) > 25:
        rest = sum(n for _, n in counts.rejected.most_common()[25:])
        print(f"    {rest:>9,}  ({len(counts.rejected) - 25} other reasons)")
    for problem, n in counts.failures.most_common():
        print(f"  FAILURE {n:,} × {problem}")
        for example in counts.examples.get(problem, []):
            print(f"      e.g. {example}")
    for case_name in counts.hangs[:_EXAMPLES]:
        print(f"  HANG {case_name}")
    print("  by mutation kind (cases / accepted / rejected / failures+hangs):")
    for kind, counter in sorted(counts.kinds.items()):
        bad = counter["failure"] + counter["hang"]
        print(f"    {kind:<28} {sum(counter.values()):>8,} {counter['accepted']:>8,} "
              f"{counter['rejected']:>8,} {bad:>6,}")  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--cases", type=int, default=100_000, help="cases per format")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--format", action="append", metavar="NAME", help="only these formats")
    parser.add_argument("--list", action="store_true", help="list the formats and exit")
    args = parser.parse_args(argv)
    modules, broken = format_modules()
    for name, problem in broken.items():
        print(f"FAILURE bench/fuzz/{name}.py {problem}")
    if args.list:
        print("\n".join(module.FORMAT for module in modules))
        return 1 if broken else 0
    if args.format:
        unknown = set(args.format) - {module.FORMAT for module in modules}
        if unknown:
            parser.error(f"unknown format(s): {', '.join(sorted(unknown))}")
        modules = [module for module in modules if module.FORMAT in args.format]
    bad_formats = [f"{name}.py" for name in broken]
    started = time.perf_counter()
    for module in modules:
        format_started = time.perf_counter()
        counts = fuzz_format(module, args.cases, args.seed)
        print_counts(module.FORMAT, counts, time.perf_counter() - format_started)
        if counts.failures or counts.hangs:
            bad_formats.append(module.FORMAT)
    elapsed = time.perf_counter() - started
    print(f"\n{len(modules)} formats, {args.cases:,} cases each, seed {args.seed}, "
          f"{elapsed:.0f} s: " + (f"FAILURES in {', '.join(bad_formats)}" if bad_formats
                                  else "no failure, no hang"))  # fmt: skip
    return 1 if bad_formats else 0


if __name__ == "__main__":
    sys.exit(main())

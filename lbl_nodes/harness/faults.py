"""Room: harness. Fault injection in the simulated graph: ``lbl launch sim --faults FAULTS.yaml``.

FAULTS.yaml is a list of faults on the simulated clock (example: ``config/faults.yaml``)::

    - {at_min: 2.0, fault: unplug_deck_box, node: 2, duration_s: 60}

``at_min``: simulated minutes after the start; ``duration_s``: how long the fault lasts
(simulated s; defaults below); ``node``: the surface node (1..3) for node faults; ``jump_s``:
the offset of ``gps_time_jump`` (s, + or -). The faults:

- ``unplug_deck_box`` (60 s): the deck-box emulator closes its pty and removes the stable link
  the ranging node opens (``OUT/dev/deck_box_N``, like ``/dev/serial/by-id``); on replug it
  opens a new pty and points the link at it.
- ``gps_fix_lost`` (60 s): the GPS sends sentences with time but no fix (RMC ``V``).
- ``gps_silent`` (60 s): no sentences at all (the schedule's holdover, then no pings).
- ``gps_time_jump`` (30 s): the sentences' time is off by ``jump_s`` (default 3600 s).
- ``kill_ranging_node`` (20 s): SIGKILL of ranging_N, restarted ``duration_s`` later.
- ``kill_recorder`` (0 s): SIGKILL of the recorder, restarted ``duration_s`` later.
- ``restart_estimator`` (0 s): SIGKILL of the estimator, restarted ``duration_s`` later.

Device faults are handed to the emulators in their config (``faults`` entries of
:mod:`lbl_nodes.nodes.simulated.faults`, absolute simulated times); each emulator sends
``fault`` begin and end on its coordination channel. Process faults are done by
:class:`FaultInjector`, a participant of the step protocol inside the launcher process: at the
step of a fault it kills the process (SIGKILL), and at the step of its restart it starts it
again and holds that step until the process says it is ready. A restarted participant acts from
the first phase 1 the step master lists it in (:mod:`lbl_nodes.harness.protocol`): once DDS has
matched its hello, at most a few simulated seconds later at the graph's speed; a ranging node
pings no window before. A killed process's log is kept as ``logs/NAME.killedK.log``. The
injector acts on the graph through :class:`FaultTarget` (the launcher's process graph).

:func:`analyse_run` checks a run afterwards: every ping a deck-box emulator received (its
``trace`` ``ping`` events, ``OUT/logs/NAME.events.jsonl``) must have its measurement in the bag
(all splits, the killed ones salvaged with :func:`~lbl_nodes.bagfiles.recover.recover_bag` into
``OUT/recovered``) or be accounted for by a fault (the open window of a killed ranging node; the
split a killed recorder had open); no ping outside its node's window or twice in one."""

from __future__ import annotations

import dataclasses
import json
import math
import threading
import time
from collections import Counter
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any, NamedTuple, Protocol

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.signals import SignalHandlerOptions

from lbl_estimator.constants import WINDOW_S, WINDOWS_PER_CYCLE
from lbl_estimator.errors import ConfigError, LblError, ReadError
from lbl_estimator.readers.yaml_input import load_yaml
from lbl_estimator.types import Rejection
from lbl_nodes.bagfiles import BagError
from lbl_nodes.bagfiles.recover import recover_bag
from lbl_nodes.harness.channel import read_events
from lbl_nodes.harness.protocol import Phase, SimParticipant, StepRequest
from lbl_nodes.nodes.simulated.faults import (
    DEVICE_FAULTS,
    DeviceFault,
    FaultKind,
    device_fault_entry,
)
from lbl_nodes.params import (
    DeckBoxEmulatorConfig,
    EstimatorNodeConfig,
    GpsEmulatorConfig,
    RecorderConfig,
)
from lbl_nodes.runtime import ChannelEvent, FaultEdge, Trace, s_to_ns, stamp_ns

__all__ = [
    "Fault",
    "FaultInjector",
    "FaultOutcome",
    "FaultReport",
    "FaultTarget",
    "analyse_run",
    "apply_to_configs",
    "device_fault_entries",
    "format_table",
    "load_faults",
    "parse_faults",
]

_NODE_FAULTS = DEVICE_FAULTS | {FaultKind.KILL_RANGING_NODE}
_DEFAULT_DURATION_S = {
    FaultKind.UNPLUG_DECK_BOX: 60.0,
    FaultKind.GPS_FIX_LOST: 60.0,
    FaultKind.GPS_SILENT: 60.0,
    FaultKind.GPS_TIME_JUMP: 30.0,
    FaultKind.KILL_RANGING_NODE: 20.0,
    FaultKind.KILL_RECORDER: 0.0,
    FaultKind.RESTART_ESTIMATOR: 0.0,
}
_DEFAULT_JUMP_S = 3600.0
#: A restarted recorder's matched publishers count as complete once unchanged this long, s.
_MATCH_SETTLE_S = 1.0
#: A ping this far from its window start counts as outside its window (as test_graph), ns.
_WINDOW_TOLERANCE_NS = 50_000_000
_KEYS = ("at_min", "fault", "node", "duration_s", "jump_s")
#: The launcher keeps each process's coordination events in ``logs/NAME`` + this.
_EVENTS_SUFFIX = ".events.jsonl"


class Fault(NamedTuple):
    """One scheduled fault: ``at_s`` simulated s after the start, lasting ``duration_s``."""

    at_s: float
    kind: FaultKind
    node: int  # surface node 1..N for node faults, 0 otherwise
    duration_s: float
    jump_s: float  # gps_time_jump only, s

    @property
    def process(self) -> str:
        """The process a process fault kills ('' for device faults)."""
        if self.kind is FaultKind.KILL_RANGING_NODE:
            return f"ranging_{self.node}"
        if self.kind is FaultKind.KILL_RECORDER:
            return "recorder"
        if self.kind is FaultKind.RESTART_ESTIMATOR:
            return "estimator"
        return ""


def _number(entry: dict[str, Any], key: str, where: str, default: float) -> float:
    value = entry.get(key, default)
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ConfigError(f"{where}.{key}", f"must be a finite number, got {value!r}")
    return float(value)


def parse_faults(data: Any, nodes: int = 3, source: str = "faults") -> tuple[Fault, ...]:
    """Faults from the YAML data (a list of mappings), sorted by time.

    Raises:
        ConfigError: naming the entry and key (``faults[2].node``) of anything wrong.
    """
    if data is None:
        return ()
    if not isinstance(data, list):
        raise ConfigError(source, "must be a list of faults")
    faults = []
    for index, entry in enumerate(data):
        where = f"{source}[{index}]"
        if not isinstance(entry, dict):
            raise ConfigError(where, f"must be a mapping, got {entry!r}")
        unknown = sorted(set(entry) - set(_KEYS))
        if unknown:
            raise ConfigError(f"{where}.{unknown[0]}", f"unknown key (known: {list(_KEYS)})")
        if "at_min" not in entry or "fault" not in entry:
            raise ConfigError(where, "needs at_min and fault")
        try:
            kind = FaultKind(entry["fault"])
        except ValueError:
            known = [k.value for k in FaultKind]
            raise ConfigError(f"{where}.fault", f"unknown fault (known: {known})") from None
        at_s = 60.0 * _number(entry, "at_min", where, 0.0)
        duration_s = _number(entry, "duration_s", where, _DEFAULT_DURATION_S[kind])
        jump_s = _number(entry, "jump_s", where, _DEFAULT_JUMP_S)
        node = entry.get("node", 0)
        if at_s < 0 or duration_s < 0:
            raise ConfigError(where, "at_min and duration_s must be >= 0")
        if kind in _NODE_FAULTS and not (isinstance(node, int) and 1 <= node <= nodes):
            raise ConfigError(f"{where}.node", f"must be a node 1..{nodes}, got {node!r}")
        if kind is FaultKind.GPS_TIME_JUMP and jump_s == 0:
            raise ConfigError(f"{where}.jump_s", "must not be 0")
        node = node if kind in _NODE_FAULTS else 0
        faults.append(Fault(at_s, kind, node, duration_s, jump_s))
    return tuple(sorted(faults))


def load_faults(path: str | Path, nodes: int = 3) -> tuple[Fault, ...]:
    """Read FAULTS.yaml (see the module docstring). ConfigError names the bad entry."""
    try:
        data = load_yaml(path)
    except ReadError as err:
        raise ConfigError.unreadable(err) from err
    return parse_faults(data, nodes, str(path))


# -- device faults, inside the emulators -----------------------------------------------------------
def device_fault_entries(
    faults: Iterable[Fault], node: int, kinds: Iterable[FaultKind], start_s: float
) -> tuple[str, ...]:
    """The ``faults`` config entries of one emulator (:mod:`lbl_nodes.nodes.simulated.faults`)."""
    wanted = frozenset(kinds)
    return tuple(
        device_fault_entry(
            DeviceFault(f.kind, start_s + f.at_s, start_s + f.at_s + f.duration_s, f.jump_s)
        )
        for f in faults
        if f.kind in wanted and f.node == node
    )


# -- process faults, from the launcher ------------------------------------------------------------
class _Action(NamedTuple):
    time_ns: int
    restart: bool  # False: kill
    index: int  # fault index


class FaultTarget(Protocol):
    """What the fault injector does to the graph's processes (the launcher's process graph)."""

    def running(self, name: str) -> bool:
        """Whether process ``name`` runs."""
        ...

    def kill(self, name: str) -> int:
        """SIGKILL ``name`` and wait for it; its log is kept as ``NAME.killedK``. Returns the
        publishers it last reported matched (a recorder; 0 for the others)."""
        ...

    def restart(self, name: str, timeout_s: float) -> None:
        """Start ``name`` again with its configuration and return once it is ready.

        Raises:
            LblError: it exited, or was not ready within ``timeout_s``.
        """
        ...

    def matched(self, name: str) -> int:
        """The publishers ``name`` last reported matched (0 before any report)."""
        ...

    def wait_changed(self, name: str, timeout_s: float) -> None:
        """Wait until ``name`` reports something new, or ``timeout_s`` (wall) passed."""
        ...


class FaultInjector:
    """Kills and restarts graph processes at their simulated times (see the module docstring).

    Records what it did in ``records`` (one dict per process fault).
    """

    participant = "faults"

    def __init__(
        self,
        faults: Iterable[Fault],
        start_s: float,
        graph: FaultTarget,
        ready_timeout_s: float = 30.0,
    ) -> None:
        self.faults = tuple(faults)
        self.start_s = start_s
        self.graph = graph
        self.ready_timeout_s = ready_timeout_s
        self.actions: list[_Action] = []
        for index, fault in enumerate(self.faults):
            if fault.process:
                at_ns = s_to_ns(start_s + fault.at_s)
                self.actions.append(_Action(at_ns, False, index))
                self.actions.append(_Action(at_ns + s_to_ns(fault.duration_s), True, index))
        self.actions.sort()
        self.records: list[dict[str, Any]] = []
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def run_in_thread(self) -> None:
        """Join the step protocol from a thread of this process (own rclpy context)."""
        self._thread = threading.Thread(target=self._spin, name="fault-injector", daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        context = rclpy.Context()
        rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
        node = rclpy.create_node("fault_injector", context=context)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        participant = SimParticipant(node, self.participant, self._on_step)
        try:
            while not self._stop.is_set() and not participant.finished:
                executor.spin_once(timeout_sec=0.1)
        finally:
            executor.remove_node(node)
            node.destroy_node()
            rclpy.try_shutdown(context=context)

    def stop(self) -> None:
        """Leave the protocol and end the thread."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(5.0)

    def _on_step(self, request: StepRequest) -> int | None:
        if request.phase == Phase.DEVICES_WRITE:
            while self.actions and self.actions[0].time_ns <= request.time_ns:
                action = self.actions.pop(0)
                self._act(action, request.time_ns)
        return self.actions[0].time_ns if self.actions else None

    def _act(self, action: _Action, time_ns: int) -> None:
        fault = self.faults[action.index]
        name = fault.process
        if not action.restart:
            matched = self._kill(name)
            self.records.append(
                {
                    "fault": action.index,
                    "process": name,
                    "killed_ns": time_ns,
                    "restarted_ns": None,
                    "matched": matched,
                }
            )
            return
        record = next(r for r in self.records if r["fault"] == action.index)
        try:
            self.graph.restart(name, self.ready_timeout_s)
            if name == "recorder":
                self._wait_matched(record.get("matched", 0))
        except LblError as err:
            record["error"] = str(err)
            print(f"faults: {name} did not restart: {err}", flush=True)
            return
        record["restarted_ns"] = time_ns
        print(f"faults: {name} restarted at t={time_ns} ns", flush=True)

    def _wait_matched(self, publishers: int) -> None:
        """Hold the step until the restarted recorder hears as many publishers as before, or
        (the old count may include endpoints of killed processes) until its count has not
        grown for ``_MATCH_SETTLE_S``."""
        deadline = time.monotonic() + self.ready_timeout_s
        seen, since = -1, time.monotonic()
        while True:
            matched = self.graph.matched("recorder")
            if matched != seen:
                seen, since = matched, time.monotonic()
            if matched >= publishers or (
                matched > 0 and time.monotonic() - since > _MATCH_SETTLE_S
            ):
                return
            if time.monotonic() > deadline:
                raise LblError(f"the restarted recorder matched {matched} of {publishers}")
            self.graph.wait_changed("recorder", 0.1)

    def _kill(self, name: str) -> int:
        """SIGKILL ``name``; returns the publishers it last reported matched (recorder)."""
        if not self.graph.running(name):
            print(f"faults: {name} is not running, nothing to kill", flush=True)
            return 0
        matched = self.graph.kill(name)
        print(f"faults: SIGKILL {name}", flush=True)
        return matched

    def write(self, path: Path) -> None:
        """Save the schedule and what was done as JSON (read by :func:`analyse_run`)."""
        faults = [{**f._asdict(), "kind": f.kind.value} for f in self.faults]
        path.write_text(json.dumps({"faults": faults, "records": self.records}, indent=2))


# -- checking a run --------------------------------------------------------------------------------
class FaultOutcome(NamedTuple):
    """One fault after the run: was it injected, did the graph survive it, pings it lost."""

    fault: Fault
    injected: bool
    survived: bool
    pings_lost: int
    detail: str


class FaultReport(NamedTuple):
    """The whole run: every ping accounted for, windows kept."""

    outcomes: tuple[FaultOutcome, ...]
    pings_sent: int  # received by the deck-box emulators, plus those refused as deck_box_lost
    pings_recorded: int  # with their measurement in the bag
    unaccounted: tuple[tuple[int, int], ...]  # (node, ping ns) lost with no fault to blame
    window_violations: tuple[tuple[int, int], ...]  # (node, ping ns) outside its window
    double_pings: tuple[tuple[int, int], ...]  # (node, window index) pinged more than once
    messages_recovered: int  # salvaged from killed splits
    bag_messages: int


def _events(out: Path) -> list[tuple[str, ChannelEvent]]:
    """(process name, event) of every process's coordination channel in ``out/logs``."""
    found = []
    for path in sorted((out / "logs").glob(f"*{_EVENTS_SUFFIX}")):
        name = path.name.removesuffix(_EVENTS_SUFFIX)
        found += [(name, event) for event in read_events(path)]
    return found


def _read_bag(parts: Iterable[Path]) -> tuple[dict[tuple[int, int], Any], int]:
    """Measurements by (node, stamp ns) and the message count of the MCAP files in ``parts``."""
    # mcap-ros2-support is a dev extra (the independent decoder): needed only to check a run.
    from mcap_ros2.reader import read_ros2_messages  # noqa: PLC0415 (optional extra)

    ranges: dict[tuple[int, int], Any] = {}
    count = 0
    for path in sorted(p for part in parts for p in part.glob("*.mcap")):
        for record in read_ros2_messages(str(path)):
            count += 1
            if record.channel.topic == "/lbl/ranges":
                msg = record.ros_msg
                ranges[(int(msg.node_id), stamp_ns(msg.header.stamp))] = msg
    return ranges, count


def _salvage(out: Path) -> tuple[list[Path], list[Path]]:
    """Intact splits, and the open splits a killed recorder left, salvaged into ``recovered``."""
    intact, salvaged = [], []
    for part in sorted((out / "bag").glob("split_*")):
        if (part / "metadata.yaml").is_file():
            intact.append(part)
            continue
        target = out / "recovered" / part.name
        try:
            if not target.exists():
                recover_bag(part, target)
            salvaged.append(target)
        except BagError as err:  # e.g. an empty file: the whole split was still in memory
            print(f"faults: nothing to salvage in {part}: {err}", flush=True)
    return intact, salvaged


class _Timing(NamedTuple):
    start_ns: int
    slot_ns: int
    slot_count: int
    split_ns: int


def _window_faults(
    pings: list[tuple[int, int]], timing: _Timing
) -> tuple[tuple[tuple[int, int], ...], tuple[tuple[int, int], ...]]:
    """Pings off their node's window start, and (node, window) pinged more than once."""
    violations, per_window = [], Counter[tuple[int, int]]()
    for node, ping_ns in pings:
        window = round((ping_ns - timing.start_ns) / timing.slot_ns)
        off_start_ns = abs(ping_ns - timing.start_ns - window * timing.slot_ns)
        if off_start_ns > _WINDOW_TOLERANCE_NS or window % timing.slot_count != node - 1:
            violations.append((node, ping_ns))
        per_window[(node, window)] += 1
    return tuple(violations), tuple(k for k, n in per_window.items() if n > 1)


def _outcome(
    index: int,
    fault: Fault,
    *,
    records: dict[int, dict[str, Any]],
    ranges: dict[tuple[int, int], Any],
    fault_lines: set[tuple[str, str]],
    timing: _Timing,
) -> tuple[bool, bool, str]:
    """(injected, survived, detail) of one fault."""
    end_ns = timing.start_ns + s_to_ns(fault.at_s + fault.duration_s)
    later = _valid_after(ranges, fault.node, end_ns)
    if fault.process:
        record = records.get(index, {})
        injected = "killed_ns" in record
        survived = injected and record.get("restarted_ns") is not None
        detail = record.get("error", "restarted" if survived else "not restarted")
        if fault.kind is FaultKind.KILL_RANGING_NODE:
            survived = survived and later > 0
            detail += f"; {later} valid ranges after it"
        return injected, survived, detail
    unplug = fault.kind is FaultKind.UNPLUG_DECK_BOX
    emulator = "deck_box_emulator" if unplug else "gps_emulator"
    injected = (fault.kind.value, f"{emulator}_{fault.node}") in fault_lines
    return injected, injected and later > 0, f"{later} valid ranges of node {fault.node} after it"


def analyse_run(
    out: Path,
    start_s: float,
    split_s: float,
    slot_length_s: float = WINDOW_S,
    slot_count: int = WINDOWS_PER_CYCLE,
) -> FaultReport:
    """Check the run in ``out`` against ``out/faults.json`` (see the module docstring).

    The splits the recorder left open are salvaged first (``lbl bag recover`` of each into
    ``out/recovered``). A ping lost to a killed recorder must lie between the start of the
    split it had open (at most ``split_s`` and a window before the kill) and ``split_s`` after
    its restart (DDS matching of the new recorder takes 0.1-1.6 s of wall time, which is tens
    of simulated seconds at the graph's speed; the loss is bounded by the split length); a ping
    lost to a killed ranging node must have had its window open at the kill. Pings whose window
    had not closed by the end of the run are left out.
    """
    data = json.loads((out / "faults.json").read_text(encoding="utf-8"))
    faults = [Fault(**{**f, "kind": FaultKind(f["kind"])}) for f in data["faults"]]
    records = {r["fault"]: r for r in data["records"]}
    intact, salvaged = _salvage(out)
    ranges, bag_messages = _read_bag([*intact, *salvaged])
    timing = _Timing(s_to_ns(start_s), s_to_ns(slot_length_s), slot_count, s_to_ns(split_s))
    summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    closed_by_ns = timing.start_ns + s_to_ns(summary["simulated_s"] - slot_length_s)
    events = _events(out)
    pings = sorted(
        {
            (event.node, event.ping_ns)
            for _, event in events
            if isinstance(event, Trace) and event.what == "ping" and event.ping_ns <= closed_by_ns
        }
    )
    lost_box = Rejection.DECK_BOX_LOST.value
    refused = [key for key, msg in ranges.items() if msg.rejection_reason == lost_box]
    lost_by: Counter[int] = Counter()
    unaccounted = []
    for node, ping_ns in (key for key in pings if key not in ranges):
        blame = _blame(faults, records, (node, ping_ns), timing)
        if blame is None:
            unaccounted.append((node, ping_ns))
        else:
            lost_by[blame] += 1
    fault_lines = {(event.kind, name) for name, event in events if isinstance(event, FaultEdge)}
    outcomes = []
    for i, fault in enumerate(faults):
        injected, survived, detail = _outcome(
            i, fault, records=records, ranges=ranges, fault_lines=fault_lines, timing=timing
        )
        outcomes.append(FaultOutcome(fault, injected, survived, lost_by[i], detail))
    violations, doubles = _window_faults(pings, timing)
    return FaultReport(
        tuple(outcomes),
        len(pings) + len(refused),
        sum(1 for key in pings if key in ranges) + len(refused),
        tuple(unaccounted),
        violations,
        doubles,
        _read_bag(salvaged)[1],
        bag_messages,
    )


def _valid_after(ranges: dict[tuple[int, int], Any], node: int, after_ns: int) -> int:
    return sum(1 for (n, t), msg in ranges.items() if n == node and t > after_ns and msg.valid)


def _blame(
    faults: list[Fault],
    records: dict[int, dict[str, Any]],
    ping: tuple[int, int],
    timing: _Timing,
) -> int | None:
    """The fault that explains a (node, ping ns) with no measurement in the bag, or None."""
    node, ping_ns = ping
    for index, fault in enumerate(faults):
        record = records.get(index)
        if record is None:
            continue
        killed = record["killed_ns"]
        back = record["restarted_ns"] if record["restarted_ns"] is not None else math.inf
        window_open = ping_ns <= killed < ping_ns + timing.slot_ns
        if fault.kind is FaultKind.KILL_RANGING_NODE and fault.node == node and window_open:
            return index
        split_start = killed - timing.split_ns - timing.slot_ns
        rematched = back + timing.split_ns
        if fault.kind is FaultKind.KILL_RECORDER and split_start <= ping_ns <= rematched:
            return index
    return None


def format_table(report: FaultReport) -> str:
    """The fault table: one row per fault, then the totals."""
    rows = [
        f"{'at s':>7}  {'fault':<18} {'node':>4}  {'injected':<8} {'survived':<8} "
        f"{'pings lost':>10}  detail"
    ]
    for o in report.outcomes:
        f = o.fault
        rows.append(
            f"{f.at_s:7.0f}  {f.kind.value:<18} {f.node or '-':>4}  {o.injected!s:<8} "
            f"{o.survived!s:<8} {o.pings_lost:>10}  {o.detail}"
        )
    rows.append(
        f"pings sent {report.pings_sent}, in the bag {report.pings_recorded}, unaccounted "
        f"{len(report.unaccounted)}; window violations {len(report.window_violations)}, "
        f"double pings {len(report.double_pings)}; {report.bag_messages} messages in the "
        f"salvaged bag ({report.messages_recovered} from killed splits)"
    )
    return "\n".join(rows)


# -- the launcher's hooks --------------------------------------------------------------------------
def apply_to_configs(
    configs: Mapping[str, Any], faults: Iterable[Fault], out: Path, start_s: float
) -> dict[str, Any]:
    """The node configurations (by node name) of a run with ``faults``: each emulator its
    device faults, each deck box a stable link (``OUT/dev``), the recorder ``continue_splits``
    (it is restarted into the same folder) and one-minute splits, the estimator a state file
    (``OUT/estimator_state.json``)."""
    faults = tuple(faults)
    applied = {}
    for name, config in configs.items():
        changes: dict[str, Any] = {}
        if isinstance(config, DeckBoxEmulatorConfig):
            changes["pty_link"] = str(out / "dev" / f"deck_box_{config.node_id}")
            changes["faults"] = device_fault_entries(
                faults, config.node_id, [FaultKind.UNPLUG_DECK_BOX], start_s
            )
        elif isinstance(config, GpsEmulatorConfig):
            kinds = [FaultKind.GPS_FIX_LOST, FaultKind.GPS_SILENT, FaultKind.GPS_TIME_JUMP]
            changes["faults"] = device_fault_entries(faults, config.node_id, kinds, start_s)
        elif isinstance(config, EstimatorNodeConfig):
            changes["state_file"] = str(out / "estimator_state.json")
        elif isinstance(config, RecorderConfig):  # short splits: a killed recorder loses one
            changes["continue_splits"] = True
            changes["split_minutes"] = 1.0
        applied[name] = dataclasses.replace(config, **changes) if changes else config
    return applied

"""Room: harness. The simulated port strategy: counting the bytes on the simulated serial
lines (the byte barrier).

A pty delivers what one side wrote a little later on the other side, so in simulation every
participant counts the bytes it wrote and read (:class:`CountingPort` on a driver's pyserial
port, :class:`CountingPty` on an emulator's pty) and a reader first waits
(:func:`wait_until_received`) until everything its peer announced has arrived.
:class:`SteppedPorts` is the port strategy (:class:`lbl_nodes.devices.ports.PortStrategy`) the
harness gives a field ranging node: counting ports, that wait, and a node stepped from outside.
"""

from __future__ import annotations

import fcntl
import logging
import select
import struct
import termios
import time
from collections.abc import Callable, Mapping
from typing import Any

from lbl_nodes.devices.ports import DECK_BOX, SERIAL_PORTS, NodePort
from lbl_nodes.devices.pty import PtyFullError

__all__ = ["CountingPort", "CountingPty", "SteppedPorts", "wait_until_received"]

_log = logging.getLogger(__name__)
#: Wall time to wait for a peer's bytes to arrive on a pty, s.
_BYTES_TIMEOUT_S = 2.0


def _inq(fd: int) -> int:
    """Bytes waiting to be read on a tty file descriptor (FIONREAD)."""
    return struct.unpack("i", fcntl.ioctl(fd, termios.FIONREAD, b"\0\0\0\0"))[0]


def wait_until_received(fd: int, already_read: int, target: int, timeout_s: float) -> bool:
    """Wait until ``already_read`` + bytes waiting on ``fd`` >= ``target``; False on timeout."""
    if already_read >= target:  # nothing announced is missing (most steps): no system call
        return True
    deadline = time.monotonic() + timeout_s
    while already_read + _inq(fd) < target:
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            return False
        select.select([fd], [], [], min(remaining, 0.001))
    return True


class CountingPort:
    """A pyserial port wrapper counting the bytes read and written (sim byte barrier);
    ``peer``: the participant that writes what this port reads."""

    def __init__(self, port: Any, peer: str = "") -> None:
        self._port = port
        self.peer = peer
        self.bytes_read = 0
        self.bytes_written = 0
        #: In one process, once :class:`SteppedPorts` has seen them arrive: the bytes the peer
        #: wrote to this port, all of them counted and announced. None: the kernel is asked.
        self.arrived: int | None = None

    @property
    def in_waiting(self) -> int:
        """Bytes waiting in the receive buffer (known without a system call once arrived)."""
        if self.arrived is not None:
            return self.arrived - self.bytes_read
        return int(self._port.in_waiting)

    @property
    def timeout(self) -> float | None:
        """Read timeout of the wrapped port, s."""
        return self._port.timeout

    @timeout.setter
    def timeout(self, value: float | None) -> None:
        self._port.timeout = value

    def reset_input_buffer(self) -> None:
        """Discard everything received and not read, in the driver's buffers too (tcflush)."""
        self._port.reset_input_buffer()

    def read(self, size: int = 1) -> bytes:
        """Read like pyserial, counting."""
        data = self._port.read(size)
        self.bytes_read += len(data)
        return bytes(data)

    def write(self, data: bytes) -> int | None:
        """Write like pyserial, counting."""
        written = self._port.write(data)
        self.bytes_written += len(data) if written is None else written
        return written

    def flush(self) -> None:
        """Flush the wrapped port."""
        self._port.flush()

    def fileno(self) -> int:
        """File descriptor of the wrapped port."""
        return int(self._port.fileno())

    def close(self) -> None:
        """Close the wrapped port."""
        self._port.close()


class CountingPty:
    """A :class:`~lbl_nodes.devices.pty.PtyPair` wrapper counting bytes read and written."""

    def __init__(self, pty: Any) -> None:
        self._pty = pty
        self.bytes_read = 0
        self.bytes_written = 0

    @property
    def master_fd(self) -> int:
        """Master side file descriptor."""
        return int(self._pty.master_fd)

    @property
    def slave_path(self) -> str:
        """Device path a driver opens."""
        return str(self._pty.slave_path)

    @property
    def closed(self) -> bool:
        """Whether the pty is closed."""
        return bool(self._pty.closed)

    def read_available(self) -> bytes:
        """Everything the slave side wrote so far, counting."""
        data = self._pty.read_available()
        self.bytes_read += len(data)
        return bytes(data)

    def wait_readable(self, timeout_s: float) -> bool:
        """Block until readable or timeout."""
        return bool(self._pty.wait_readable(timeout_s))

    def write(self, data: bytes, timeout_s: float = 1.0) -> None:
        """Write all of ``data``, counting (a partial write too: the reader gets those bytes)."""
        try:
            self._pty.write(data, timeout_s)
        except PtyFullError as err:
            self.bytes_written += err.written
            raise
        self.bytes_written += len(data)

    def close(self) -> None:
        """Close the pty."""
        self._pty.close()


class SteppedPorts:
    """The port strategy of a node in step with the simulation (see the module docstring).

    ``peers``: device (:data:`~lbl_nodes.devices.ports.DECK_BOX`, ``GPS``) -> the participant
    that writes to it. Before each step's reading the harness calls :meth:`announce` with the
    byte totals the step master sent; :meth:`await_peer` waits for them, :meth:`settled` says
    when nothing more can come (in one process, where every announced byte is readable once
    written; across processes the drivers' short read timeout stays, without it lines were
    taken a step late). In one process, once the announced bytes have arrived, a port holds
    exactly those not yet read, so its ``in_waiting`` is known without asking the kernel: the
    peers write only in their own phases, never while a ranging node acts, and count every
    byte they write (a partial write too). A port opened again for a device (a deck box back)
    counts on from the last one, and what waits on it is taken as read up to the peer's
    announced total.
    ``log``: where a shortfall is reported (the node's logger once it exists).
    """

    stepped = True

    def __init__(
        self, peers: Mapping[str, str], *, ready_subscribers: int, in_process: bool
    ) -> None:
        self.peers = dict(peers)
        self.ready_subscribers = ready_subscribers
        self.in_process = in_process
        self.announced: Mapping[str, int] = {}
        self.ports: dict[str, CountingPort] = {}
        self.log: Callable[[str], object] = _log.error

    def open(self, url: str, baudrate: int, device: str) -> CountingPort:
        """A counting port on ``url`` (opened as in the field, what waited discarded)."""
        port = CountingPort(SERIAL_PORTS.open(url, baudrate, device), self.peers[device])
        previous = self.ports.get(device)
        if previous is not None:  # what waits is from before the outage (see SteppedRanging)
            port.bytes_written = previous.bytes_written
            port.bytes_read = self.announced.get(port.peer, 0)
        self.ports[device] = port
        return port

    def announce(self, bytes_written: Mapping[str, int]) -> None:
        """The participants' byte totals of the step being acted on."""
        self.announced = bytes_written

    def await_peer(self, port: NodePort) -> None:
        """Wait until the peer's announced bytes have arrived on ``port``; if they do not (the
        counts out of step, e.g. bytes dropped), say so and take the count over."""
        assert isinstance(port, CountingPort), "a port this strategy opened"
        target = self.announced.get(port.peer, 0)
        port.arrived = None  # the kernel is asked until they are seen to have arrived
        if not wait_until_received(port.fileno(), port.bytes_read, target, _BYTES_TIMEOUT_S):
            self.log(f"{port.peer}: {target} bytes announced, not received")
            port.bytes_read = target - port.in_waiting
        elif self.in_process:
            port.arrived = target

    def settled(self, port: NodePort) -> bool:
        """In one process: the peer's announced bytes have all been read."""
        assert isinstance(port, CountingPort), "a port this strategy opened"
        return self.in_process and port.bytes_read >= self.announced.get(port.peer, 0)

    def bytes_written(self) -> int:
        """Total bytes the node wrote to its deck box (it writes nothing to its GPS)."""
        port = self.ports.get(DECK_BOX)
        return 0 if port is None else port.bytes_written

    def continue_count(self, bytes_written: int) -> None:
        """Joining a running simulation: the deck box's count goes on from the total announced
        for this participant (its previous incarnation's)."""
        self.ports[DECK_BOX].bytes_written += bytes_written

    def discard_waiting(self) -> None:
        """Joining a running simulation: discard all that waits on every port, taken as read
        up to each peer's announced total. All of it: the kernel may hold more than FIONREAD
        shows (a full line discipline buffer leaves the rest in the pty's flip buffers), and
        every byte the peers counted was written before this phase began, so after the flush
        none is left."""
        for port in self.ports.values():
            port.reset_input_buffer()
            port.bytes_read = self.announced.get(port.peer, 0)

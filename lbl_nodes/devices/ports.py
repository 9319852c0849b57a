"""Room: devices (ROS-free). The port strategy a node is given: how it opens its serial ports,
whether it runs on its own clock, and when it counts as ready.

In the field a node gets :class:`SerialPorts`: plain pyserial ports (a device path, a
``/dev/serial/by-id`` name or any pyserial URL), its own I/O loop on the system clock, ready
once one subscriber hears its measurements. In simulation the harness gives it another strategy
(:class:`lbl_nodes.harness.ports.SteppedPorts`): ports that count their bytes, a node stepped
from outside (``act(now_s)``) on simulated time, which is GPS time there, and ready only once
every subscriber of the graph hears it. The node itself imports nothing of the simulation.
"""

from __future__ import annotations

from typing import Protocol

import serial

from lbl_nodes.devices.framing import DeviceError, SerialPortLike

__all__ = ["DECK_BOX", "GPS", "SERIAL_PORTS", "NodePort", "PortStrategy", "SerialPorts"]

#: The devices of a surface node, as the ports and their errors name them.
DECK_BOX, GPS = "UDB-9000", "GPS"


class NodePort(SerialPortLike, Protocol):
    """A serial port as a node uses it: the drivers' part, its file descriptor (to wait on it)
    and discarding what waits."""

    def fileno(self) -> int: ...

    def reset_input_buffer(self) -> None: ...


class PortStrategy(Protocol):
    """How a node gets its ports and its time (see the module docstring)."""

    #: True: the node runs no I/O loop of its own; its driver calls ``act(now_s)``, and
    #: ``now_s`` (the node's clock) is GPS time. False: the field.
    stepped: bool
    #: Subscribers of the node's measurements to wait for before it counts as ready.
    ready_subscribers: int

    def open(self, url: str, baudrate: int, device: str) -> NodePort:
        """Open ``url`` for ``device`` (``"UDB-9000"``, ``"GPS"``) and discard what waited on it.

        Raises:
            DeviceError: the port cannot be opened.
        """
        ...

    def await_peer(self, port: NodePort) -> None:
        """Before the node reads ``port``: wait until what its peer wrote has arrived.

        Raises:
            OSError: the device is gone.
        """
        ...

    def settled(self, port: NodePort) -> bool:
        """Whether everything that can arrive on ``port`` now has been read (the node then
        takes only the lines already received, without waiting for more)."""
        ...


class SerialPorts:
    """The field's strategy: plain pyserial ports; the node runs on its own (the default)."""

    stepped = False
    ready_subscribers = 1

    def open(self, url: str, baudrate: int, device: str) -> NodePort:
        """Open a port and discard what was waiting on it (bytes from before this process)."""
        try:
            port = serial.serial_for_url(url, baudrate=baudrate, timeout=0)
            port.reset_input_buffer()
        except (serial.SerialException, ValueError, OSError) as err:
            raise DeviceError(device, f"cannot open {url!r}: {err}") from err
        return port  # type: ignore[no-any-return]

    def await_peer(self, port: NodePort) -> None:
        """Nothing to wait for: a real device writes when it writes."""

    def settled(self, port: NodePort) -> bool:
        """Never known in the field: read with the drivers' short timeout."""
        return False


#: The field's ports, for a node given none.
SERIAL_PORTS = SerialPorts()

"""Room: devices (ROS-free device code). :class:`ClosedOnExit`, the ``with`` block of every
device object that holds a port or a pty: the object is the block's value and is closed at its
end."""

from __future__ import annotations

from typing import Self

__all__ = ["ClosedOnExit"]


class ClosedOnExit:
    """Mixin: ``with obj:`` gives ``obj`` and calls ``obj.close()`` at the end of the block,
    however it ends. The class defines ``close``."""

    def close(self) -> None:
        raise NotImplementedError

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

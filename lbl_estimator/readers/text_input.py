"""Bounded reading of an outside file (readers room): the bytes of a file, FIFO or character
device, never more than a size limit and never waiting without a limit.

A regular file larger than the limit is refused before it is read. A FIFO, a device or a
pipe (``<(command)``) is opened without blocking and read as its bytes arrive; a wait of more
than ``timeout_s`` for the next bytes (a FIFO nobody writes, a quiet device) and more than the
limit in total (``/dev/zero``) are errors. Bytes that are not UTF-8 give an error naming the
byte offset. Every failure is a :class:`~lbl_estimator.errors.ReadError` naming the file.
"""

from __future__ import annotations

import os
import select
import stat
from pathlib import Path

from lbl_estimator.errors import ReadError, excerpt

__all__ = ["DEFAULT_MAX_BYTES", "DEFAULT_TIMEOUT_S", "decode_utf8", "read_bytes", "read_text"]

#: Largest file read by default, bytes (an 8-hour day's CSV log is a few MB).
DEFAULT_MAX_BYTES = 256 * 2**20
#: Longest wait for the next bytes of a FIFO or device, s.
DEFAULT_TIMEOUT_S = 10.0

_CHUNK_BYTES = 2**16


def _too_large(name: str, max_bytes: int) -> ReadError:
    return ReadError(name, f"more than {max_bytes} bytes; larger inputs are refused")


def _read_regular(name: str, fd: int, max_bytes: int) -> bytes:
    chunks: list[bytes] = []
    total = 0
    while chunk := os.read(fd, _CHUNK_BYTES):
        total += len(chunk)
        if total > max_bytes:  # the file grew while being read
            raise _too_large(name, max_bytes)
        chunks.append(chunk)
    return b"".join(chunks)


def _read_stream(name: str, fd: int, max_bytes: int, timeout_s: float) -> bytes:
    """A FIFO's or a device's bytes up to end of file (the writer closed)."""
    poller = select.poll()
    poller.register(fd, select.POLLIN)
    chunks: list[bytes] = []
    total = 0
    while True:
        if not poller.poll(timeout_s * 1000.0):
            raise ReadError(
                name,
                f"no data for {timeout_s:g} s (a FIFO nobody writes, or a quiet device?)",
                offset=total,
            )
        try:
            chunk = os.read(fd, _CHUNK_BYTES)
        except BlockingIOError:  # woken without data: wait again
            continue
        if not chunk:
            return b"".join(chunks)
        total += len(chunk)
        if total > max_bytes:
            raise _too_large(name, max_bytes)
        chunks.append(chunk)


def read_bytes(
    path: str | Path, *, max_bytes: int = DEFAULT_MAX_BYTES, timeout_s: float | None = None
) -> bytes:
    """All bytes of ``path`` (at most ``max_bytes``; a FIFO or device waited on at most
    ``timeout_s`` at a time, None: :data:`DEFAULT_TIMEOUT_S`).

    Raises:
        ReadError: cannot open or read, a folder, too large, or no data in time.
    """
    name = str(path)
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_NOCTTY | os.O_CLOEXEC)
    except OSError as err:
        raise ReadError(name, f"cannot open: {err.strerror}") from err
    try:
        info = os.fstat(fd)
        if stat.S_ISDIR(info.st_mode):
            raise ReadError(name, "is a folder, not a file")
        if not stat.S_ISREG(info.st_mode):
            wait_s = DEFAULT_TIMEOUT_S if timeout_s is None else timeout_s
            return _read_stream(name, fd, max_bytes, wait_s)
        if info.st_size > max_bytes:
            raise ReadError(name, f"{info.st_size} bytes; more than {max_bytes} are refused")
        os.set_blocking(fd, True)
        return _read_regular(name, fd, max_bytes)
    except OSError as err:
        raise ReadError(name, f"cannot read: {err.strerror}") from err
    finally:
        os.close(fd)


def decode_utf8(name: str, data: bytes) -> str:
    """``data`` as UTF-8 text (a leading byte-order mark dropped).

    Raises:
        ReadError: naming ``name`` and the offset of the first byte that is not UTF-8.
    """
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as err:
        bad = data[err.start : err.start + 8]
        raise ReadError(name, f"not UTF-8 text: {excerpt(bad)}", offset=err.start) from err


def read_text(
    path: str | Path, *, max_bytes: int = DEFAULT_MAX_BYTES, timeout_s: float | None = None
) -> str:
    """:func:`read_bytes` decoded as UTF-8 (:func:`decode_utf8`)."""
    return decode_utf8(str(path), read_bytes(path, max_bytes=max_bytes, timeout_s=timeout_s))

"""`PtyPort`: the master end of a new pseudo-terminal, as a byte `Port`.

The other end, ``slave_path`` (``/dev/pts/N``), is a serial port to every other program:
the host station opens it with pyserial exactly as it would open ``/dev/ttyUSB0``. Two
things a pty does differently from a UART are handled here: it has no baud rate (the
boards' link paces their bytes itself, see `rover_hil.link.pacing`), and when the last
program on the slave side closes it, the master reads a hang-up. This end therefore
keeps the slave open itself, so hosts can come and go; a write nobody reads is dropped
(counted), as the bytes of a UART whose cable is unplugged are.
"""

from __future__ import annotations

import contextlib
import ctypes
import errno
import fcntl
import os
import select
import struct
import termios
import tty

from .base import LinkError, Port

_SPEEDS = {getattr(termios, f"B{rate}"): rate for rate in (
    50, 75, 110, 134, 150, 200, 300, 600, 1200, 1800, 2400, 4800, 9600, 19200, 38400, 57600,
    115200, 230400, 460800, 500000, 576000, 921600, 1000000, 1152000, 1500000, 2000000,
    2500000, 3000000, 3500000, 4000000) if hasattr(termios, f"B{rate}")}
_SPEED_CODES = {rate: code for code, rate in _SPEEDS.items()}


_IN_CLOSE_WRITE, _IN_CLOSE_NOWRITE, _IN_OPEN = 0x08, 0x10, 0x20
_IN_EVENT = struct.Struct("iIII")  # wd, mask, cookie, len (then len bytes of name)


class SlaveOpeners:
    """Keeps a pty's slave side to one program at a time: counts the programs that open
    ``slave_path`` (inotify) and, while one has it open, sets the terminal exclusive
    (TIOCEXCL), so that a second ``open`` fails with EBUSY ("Device or resource busy")
    instead of silently sharing the bytes. The kernel lets a process with CAP_SYS_ADMIN
    (root, usually) open an exclusive terminal anyway: `shared_opens` counts those.

    ``slave_fd`` is the caller's own descriptor of the slave (it must be opened before
    this watch starts; it does not count). `fileno` becomes readable on each open or close:
    wait on it beside the master and call `update`."""

    def __init__(self, slave_path: str, slave_fd: int):
        self._slave_fd = slave_fd
        self.openers = 0
        self.shared_opens = 0
        self._fd: int | None = None
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            fd = libc.inotify_init1(os.O_NONBLOCK | os.O_CLOEXEC)
        except (OSError, AttributeError):  # no inotify here: not exclusive
            return
        if fd < 0:
            return
        if libc.inotify_add_watch(fd, os.fsencode(slave_path),
                                  _IN_OPEN | _IN_CLOSE_WRITE | _IN_CLOSE_NOWRITE) < 0:
            os.close(fd)
            return
        self._fd = fd

    @property
    def watching(self) -> bool:
        return self._fd is not None

    def fileno(self) -> int | None:
        return self._fd

    def update(self) -> None:
        """Take the opens and closes that happened; set or clear exclusive mode."""
        if self._fd is None:
            return
        try:
            data = os.read(self._fd, 4096)
        except BlockingIOError:
            return
        offset = 0
        while offset + _IN_EVENT.size <= len(data):
            _, mask, _, name_length = _IN_EVENT.unpack_from(data, offset)
            offset += _IN_EVENT.size + name_length
            if mask & _IN_OPEN:
                self.openers += 1
                if self.openers > 1:
                    self.shared_opens += 1
            elif mask & (_IN_CLOSE_WRITE | _IN_CLOSE_NOWRITE):
                self.openers = max(self.openers - 1, 0)
        with contextlib.suppress(OSError):
            fcntl.ioctl(self._slave_fd, termios.TIOCEXCL if self.openers else termios.TIOCNXCL)

    def close(self) -> None:
        if self._fd is not None:
            with contextlib.suppress(OSError):
                os.close(self._fd)
            self._fd = None


class PtyPort(Port):
    def __init__(self, baudrate: int = 115_200):
        try:
            self._master, self._slave = os.openpty()
        except OSError as exc:
            raise LinkError(f"cannot create a pseudo-terminal: {exc.strerror}") from None
        # Raw: no echo (the boards would read their own telemetry back), no line editing.
        tty.setraw(self._slave)
        code = _SPEED_CODES.get(baudrate)
        if code is not None:
            attributes = termios.tcgetattr(self._slave)
            attributes[4] = attributes[5] = code
            termios.tcsetattr(self._slave, termios.TCSANOW, attributes)
        os.set_blocking(self._master, False)
        self.slave_path = os.ttyname(self._slave)
        self.name = self.slave_path
        self.dropped_bytes = 0

    def fileno(self) -> int:
        return self._master

    def line_baudrate(self) -> int | None:
        """The baud rate the program on the slave side configured, if a standard one."""
        try:
            return _SPEEDS.get(termios.tcgetattr(self._slave)[5])
        except termios.error:
            return None

    def read(self, max_bytes: int, timeout_s: float) -> bytes:
        try:
            ready, _, _ = select.select([self._master], [], [], max(timeout_s, 0.0))
            if not ready:
                return b""
            return os.read(self._master, max_bytes)
        except BlockingIOError:
            return b""
        except OSError as exc:
            if exc.errno == errno.EIO:  # no slave side open: nothing can arrive
                return b""
            raise LinkError(f"pty {self.slave_path}: {exc.strerror}") from None

    def write(self, data: bytes) -> None:
        """Send what the pty takes now; the rest is dropped and counted, never queued."""
        try:
            written = os.write(self._master, data)
        except BlockingIOError:
            written = 0
        except OSError as exc:
            if exc.errno != errno.EIO:
                raise LinkError(f"pty {self.slave_path}: {exc.strerror}") from None
            written = 0
        self.dropped_bytes += len(data) - written

    def reset_input(self) -> None:
        termios.tcflush(self._master, termios.TCIFLUSH)

    def close(self) -> None:
        for name in ("_master", "_slave"):
            fd = getattr(self, name, None)
            if fd is not None:
                with contextlib.suppress(OSError):
                    os.close(fd)
                setattr(self, name, None)

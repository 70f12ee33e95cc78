"""The emulator in process: a pyserial-compatible port and the SDK port handler on it.

``EmulatedSerial`` offers what dynamixel-sdk's ``PortHandler`` calls on a
``serial.Serial`` (``write``, ``read``, ``in_waiting``, ``reset_input_buffer``, ``close``,
``baudrate``, ``is_open``), handing written bytes to an ``EmulatedChain`` and serving its
replies once their ready time has come. Opening it catches the chain's motion up to the
present: the servos moved on while no client had the port, and real servos answer after
their Return Delay Time, not after the emulator has computed that motion, so the first
transfer (the pings at connect, which measure the adapter's latency) must not wait for
it; the pty server does the same while its client is quiet. ``EmulatedPortHandler`` is
the SDK's own ``PortHandler`` with only ``setupPort`` changed to open that object instead
of a device, so every packet goes through the SDK's real client code. It also counts the
bytes each way, for the per-tick byte budget.
"""

from __future__ import annotations

from collections import deque

from dynamixel_sdk import PortHandler

from hil.emulator.chain import EmulatedChain, Reply


class EmulatedSerial:
    """A serial port whose far end is an emulated servo chain (no thread, no device)."""

    def __init__(self, chain: EmulatedChain, baudrate: int, port: str = "emulator") -> None:
        self.chain = chain
        self.baudrate = baudrate
        self.port = port
        self.is_open = True
        self.timeout = 0.0
        self.bytes_written = 0
        self.bytes_read = 0
        self._pending: deque[Reply] = deque()
        self._offset = 0  # bytes of the first pending reply already read
        chain.advance(chain.clock())

    def write(self, data: bytes | bytearray | list[int]) -> int:
        """Send ``data`` to the chain; return the number of bytes written."""
        payload = bytes(data)
        self.bytes_written += len(payload)
        for reply in self.chain.receive(payload, self.baudrate):
            # Bytes arrive in time order: a late reply (still on its way) comes after
            # the replies that are ready before it.
            at, first = len(self._pending), 1 if self._offset else 0  # a part-read one stays
            while at > first and self._pending[at - 1].ready_at > reply.ready_at:
                at -= 1
            self._pending.insert(at, reply)
        return len(payload)

    def _ready(self) -> int:
        now = self.chain.clock()
        count = 0
        for index, reply in enumerate(self._pending):
            if reply.ready_at > now:
                break
            count += len(reply.data) - (self._offset if index == 0 else 0)
        return count

    @property
    def in_waiting(self) -> int:
        """Return the number of reply bytes readable now."""
        return self._ready()

    def read(self, size: int = 1) -> bytes:
        """Return up to ``size`` reply bytes readable now (never blocks, as timeout=0)."""
        out = bytearray()
        now = self.chain.clock()
        while self._pending and len(out) < size and self._pending[0].ready_at <= now:
            data = self._pending[0].data
            take = data[self._offset : self._offset + size - len(out)]
            out += take
            self._offset += len(take)
            if self._offset == len(data):
                self._pending.popleft()
                self._offset = 0
        self.bytes_read += len(out)
        return bytes(out)

    def reset_input_buffer(self) -> None:
        """Discard the reply bytes that have arrived; those still on their way stay.

        As on a real port (and a pty): a late reply lands after the flush and is read
        as the start of the next transfer's answer (stale).
        """
        now = self.chain.clock()
        while self._pending and self._pending[0].ready_at <= now:
            self._pending.popleft()
        self._offset = 0

    def close(self) -> None:
        """Close the port."""
        self.is_open = False


class EmulatedPortHandler(PortHandler):
    """dynamixel-sdk's ``PortHandler`` opening an ``EmulatedSerial`` on ``chain``."""

    is_open: bool

    def __init__(self, chain: EmulatedChain, port_name: str = "emulator") -> None:
        super().__init__(port_name)
        self.chain = chain
        self.ser: EmulatedSerial | None = None

    def setupPort(self, cflag_baud: int) -> bool:
        """Open the emulated port at ``cflag_baud`` bit/s, as the SDK opens a device."""
        if self.is_open:
            self.closePort()
        self.ser = EmulatedSerial(self.chain, cflag_baud, self.port_name)
        self.is_open = True
        self.tx_time_per_byte = (1000.0 / self.baudrate) * 10.0
        return True

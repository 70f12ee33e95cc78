"""Protocol 2.0 packet codec: CRC-16 (polynomial 0x8005), byte stuffing, packet framing.

A packet is ``FF FF FD 00 | ID | LEN_L LEN_H | INST | PARAMS... | CRC_L CRC_H`` where LEN
counts INST, the (stuffed) parameters and the CRC, and the CRC covers every byte before
it. Byte stuffing inserts ``FD`` after any ``FF FF FD`` inside INST..PARAMS so that a
header never appears in the body. A status packet is instruction 0x55 whose first
parameter is the error byte.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

HEADER = bytes((0xFF, 0xFF, 0xFD, 0x00))
BROADCAST_ID = 0xFE
STATUS = 0x55


class Instruction(IntEnum):
    """Protocol 2.0 instruction bytes."""

    PING = 0x01
    READ = 0x02
    WRITE = 0x03
    REG_WRITE = 0x04
    ACTION = 0x05
    FACTORY_RESET = 0x06
    REBOOT = 0x08
    CLEAR = 0x10
    SYNC_READ = 0x82
    SYNC_WRITE = 0x83
    FAST_SYNC_READ = 0x8A
    BULK_READ = 0x92
    BULK_WRITE = 0x93
    FAST_BULK_READ = 0x9A


# Clear's parameters: option 0x01 (multi-turn) and four fixed bytes (Protocol 2.0
# e-manual, Clear: https://emanual.robotis.com/docs/en/dxl/protocol2/#clear).
CLEAR_MULTI_TURN = bytes((0x01, 0x44, 0x58, 0x4C, 0x22))


class ErrorNumber(IntEnum):
    """Error numbers of a status packet's error byte (bits 0..6)."""

    NONE = 0
    RESULT_FAIL = 1
    INSTRUCTION = 2
    CRC = 3
    DATA_RANGE = 4
    DATA_LENGTH = 5
    DATA_LIMIT = 6
    ACCESS = 7


def _crc_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x8005) if crc & 0x8000 else crc << 1
        table.append(crc & 0xFFFF)
    return tuple(table)


_CRC_TABLE = _crc_table()


def crc16(data: bytes | bytearray, crc: int = 0) -> int:
    """Return the Protocol 2.0 CRC-16 of ``data``, continuing from ``crc``."""
    for byte in data:
        crc = ((crc << 8) ^ _CRC_TABLE[((crc >> 8) ^ byte) & 0xFF]) & 0xFFFF
    return crc


def stuff(body: bytes) -> bytes:
    """Return ``body`` (instruction and parameters) with ``FD`` after each ``FF FF FD``."""
    out = bytearray()
    for byte in body:
        out.append(byte)
        if byte == 0xFD and out[-3:-1] == b"\xff\xff" and len(out) >= 3:
            out.append(0xFD)
    return bytes(out)


def unstuff(body: bytes) -> bytes:
    """Return ``body`` with the stuffing ``FD`` after each ``FF FF FD`` removed."""
    out = bytearray()
    i = 0
    while i < len(body):
        out.append(body[i])
        if body[i] == 0xFD and out[-3:-1] == b"\xff\xff" and len(out) >= 3:
            i += 1  # skip the stuffing byte
        i += 1
    return bytes(out)


def encode(packet_id: int, instruction: int, params: bytes = b"", stuffing: bool = True) -> bytes:
    """Return the bytes of a packet: header, ID, length, instruction, params, CRC."""
    body = bytes((instruction,)) + params
    if stuffing:
        body = stuff(body)
    length = len(body) + 2
    head = HEADER + bytes((packet_id, length & 0xFF, length >> 8))
    crc = crc16(head + body)
    return head + body + bytes((crc & 0xFF, crc >> 8))


def encode_status(servo_id: int, error: int, params: bytes = b"") -> bytes:
    """Return a status packet from ``servo_id`` with ``error`` byte and ``params``."""
    return encode(servo_id, STATUS, bytes((error,)) + params)


@dataclass(frozen=True)
class Packet:
    """A decoded packet; ``params`` are unstuffed (for a status packet: error byte first)."""

    id: int
    instruction: int
    params: bytes


@dataclass(frozen=True)
class CorruptPacket:
    """A framed packet whose CRC did not match: ``id`` as received."""

    id: int


class PacketReader:
    """Frames packets out of a byte stream: feed bytes, take the complete packets.

    Bytes before a header are skipped; a packet whose length field is impossible is
    dropped a byte at a time, as a servo's receiver resynchronises.
    """

    def __init__(self, max_length: int = 1024) -> None:
        self._buffer = bytearray()
        self._max_length = max_length

    def feed(self, data: bytes) -> list[Packet | CorruptPacket]:
        """Append ``data``; return the packets completed by it, in order."""
        self._buffer += data
        packets: list[Packet | CorruptPacket] = []
        while True:
            start = self._buffer.find(HEADER)
            if start < 0:
                # keep a possible partial header at the end
                del self._buffer[: max(0, len(self._buffer) - 3)]
                return packets
            del self._buffer[:start]
            if len(self._buffer) < 7:
                return packets
            length = self._buffer[5] | (self._buffer[6] << 8)
            if length < 3 or length > self._max_length:
                del self._buffer[0]
                continue
            total = 7 + length
            if len(self._buffer) < total:
                return packets
            raw = bytes(self._buffer[:total])
            del self._buffer[:total]
            if crc16(raw[:-2]) != raw[-2] | (raw[-1] << 8):
                packets.append(CorruptPacket(raw[4]))
                continue
            body = unstuff(raw[7:-2])
            packets.append(Packet(raw[4], body[0], body[1:]))

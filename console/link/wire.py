"""The console's device-link wire format: one UDP datagram per message, little-endian, CRC-32 protected.

Layout (byte tables, units and rules in ``console/link/PROTOCOL.md``)::

    header  36 bytes   magic "TL", version, type, session, sequence, ack, t_send_ns, t_echo_ns, length, flags
    payload  n bytes   fixed per message type (float64 SI values, then integer status fields)
    tag     16 bytes   keyed links only (flag AUTH): HMAC-SHA256(key, header + payload), first 16 bytes
    crc32    4 bytes   zlib/IEEE CRC-32 of header + payload (+ tag)

A link with a shared key authenticates every datagram: a sender without the key can neither forge a command
nor a telemetry packet, take over the session, nor push the sequence numbers. Decoding never raises anything
but :class:`WireError`, whose ``kind`` names the counter the receiver bumps (``truncated``, ``magic``,
``version``, ``length``, ``crc``, ``type``, ``non_finite``, ``state``, ``auth``).
"""

from __future__ import annotations

import hashlib
import hmac
import math
import struct
import zlib
from enum import IntEnum
from typing import ClassVar, NamedTuple

MAGIC = b"TL"
#: Bumped on any layout change; a receiver rejects every other version (it cannot parse them safely).
VERSION = 1

HEADER = struct.Struct("<2sBBIIIQQHH")
CRC = struct.Struct("<I")
HEADER_SIZE = HEADER.size  # 36
OVERHEAD = HEADER_SIZE + CRC.size  # 40
#: Large enough for every message and far below the loopback/ethernet MTU: a datagram is never fragmented.
MAX_DATAGRAM = 512
#: ``flags`` bit: the datagram carries an authentication tag after its payload.
FLAG_AUTH = 0x0001
#: Bytes of the truncated HMAC-SHA256 tag (128 bits, as RFC 4868's truncation to half the output).
TAG_SIZE = 16
#: Shortest key a link accepts (bytes).
MIN_KEY_BYTES = 16


def tag(key: bytes, data) -> bytes:
    """The authentication tag of ``data`` (header + payload) under ``key``."""
    return hmac.new(key, data, hashlib.sha256).digest()[:TAG_SIZE]


def load_key(path: str) -> bytes:
    """A link key from a file: hex digits (64 for 32 bytes) or raw bytes, at least :data:`MIN_KEY_BYTES`;
    ValueError saying what is wrong."""
    from pathlib import Path

    try:
        raw = Path(path).read_bytes()
    except OSError as exc:
        raise ValueError(f"cannot read the link key {path}: {exc.strerror or exc}") from None
    text = raw.strip()
    try:
        key = bytes.fromhex(text.decode("ascii"))
    except (UnicodeDecodeError, ValueError):
        key = raw
    if len(key) < MIN_KEY_BYTES:
        raise ValueError(f"the link key in {path} has {len(key)} bytes; at least {MIN_KEY_BYTES} are needed")
    return key


class MsgType(IntEnum):
    # commands: console -> device
    SLAVE_SETPOINT = 0x01
    MASTER_COMMAND = 0x02
    ENABLE = 0x03
    HOLD = 0x04
    HAND_TARGET = 0x05  # emulator only: where the simulated hand pulls the master handle
    # telemetry: device -> console
    SLAVE_STATE = 0x81
    MASTER_STATE = 0x82


#: Payload layout per type. Floats first (8-byte aligned), then status fields, padded to 8 bytes.
PAYLOADS: dict[MsgType, struct.Struct] = {
    # setpoint_jp (t_p3, l1, l2 m; t_p6, t_s5, t_s6 rad), gripper opening (m)
    MsgType.SLAVE_SETPOINT: struct.Struct("<7d"),
    # handle force in the master base frame (N, 3), stylus roll torque (N m)
    MsgType.MASTER_COMMAND: struct.Struct("<4d"),
    MsgType.ENABLE: struct.Struct("<"),
    MsgType.HOLD: struct.Struct("<"),
    # hand target position in the master base frame (m, 3), orientation wxyz (4)
    MsgType.HAND_TARGET: struct.Struct("<7d"),
    # measured_jp (6), measured_jv (6), gripper opening (m), tip force in the fulcrum frame (N, 3),
    # fault bits u32, device state u8, 3 pad bytes
    MsgType.SLAVE_STATE: struct.Struct("<16dIB3x"),
    # measured_jp m0..m5 (rad, m2 in m), measured_jv (6), hand force in the base frame (N, 3),
    # fault bits u32, device state u8, saturated-joint bits u8, 2 pad bytes
    MsgType.MASTER_STATE: struct.Struct("<15dIBB2x"),
}
#: Number of float64 values at the start of each payload (checked for finiteness).
N_FLOATS = {
    MsgType.SLAVE_SETPOINT: 7,
    MsgType.MASTER_COMMAND: 4,
    MsgType.ENABLE: 0,
    MsgType.HOLD: 0,
    MsgType.HAND_TARGET: 7,
    MsgType.SLAVE_STATE: 16,
    MsgType.MASTER_STATE: 15,
}
COMMANDS = frozenset(t for t in MsgType if t < 0x80)
TELEMETRY = frozenset(t for t in MsgType if t >= 0x80)


class DeviceState(IntEnum):
    DISABLED = 0  # holding (slave) or force output off (master); commands other than ENABLE are ignored
    ENABLED = 1  # tracking setpoints / rendering forces
    FAULT = 2  # a device-side fault stops it; an ENABLE clears it once the cause is gone


_DEVICE_STATES = frozenset(int(s) for s in DeviceState)


class Fault:
    """Bits of the telemetry ``faults`` field (latched until the next ENABLE unless stated)."""

    WATCHDOG = 1 << 0  # no valid command for WATCHDOG_S: the device disabled itself
    LIMIT = 1 << 1  # a setpoint beyond a joint limit was clamped (current state, not latched)
    BAD_COMMAND = 1 << 2  # a command with a non-finite value was refused
    SATURATED = 1 << 3  # master: a motor is at its torque limit (current state, not latched)
    ESTOP = 1 << 4  # the device's own emergency stop
    NAMES: ClassVar[dict[int, str]] = {
        1: "watchdog",
        2: "limit",
        4: "bad_command",
        8: "saturated",
        16: "estop",
    }

    @classmethod
    def names(cls, bits: int) -> list[str]:
        return [name for bit, name in cls.NAMES.items() if bits & bit]


class WireError(ValueError):
    def __init__(self, kind: str, message: str):
        super().__init__(message)
        self.kind = kind


class Datagram(NamedTuple):
    type: MsgType
    session: int
    sequence: int
    ack: int
    t_send_ns: int
    t_echo_ns: int
    flags: int
    values: tuple


def encode(
    msg_type: MsgType,
    session: int,
    sequence: int,
    values: tuple | list = (),
    *,
    ack: int = 0,
    t_send_ns: int = 0,
    t_echo_ns: int = 0,
    key: bytes | None = None,
) -> bytes:
    """One datagram. ``values`` follow :data:`PAYLOADS` (floats, then the integer status fields); with
    ``key``, authenticated (flag :data:`FLAG_AUTH` and the tag)."""
    body = PAYLOADS[msg_type].pack(*values)
    flags = FLAG_AUTH if key is not None else 0
    seq = sequence & 0xFFFFFFFF
    head = HEADER.pack(
        MAGIC, VERSION, int(msg_type), session, seq, ack, t_send_ns, t_echo_ns, len(body), flags
    )
    data = head + body
    if key is not None:
        data += tag(key, data)
    return data + CRC.pack(zlib.crc32(data))


def decode(data: bytes, key: bytes | None = None) -> Datagram:
    """Parse and validate one datagram; raise :class:`WireError` naming what is wrong. With ``key`` the
    datagram must carry a valid tag under it (``auth``); without, a tag is skipped unread."""
    _, _, type_code, session, seq, ack, t_send, t_echo, length, flags = _frame(data)
    if key is not None:
        end = HEADER_SIZE + length
        if not flags & FLAG_AUTH or not hmac.compare_digest(tag(key, memoryview(data)[:end]),
                                                           data[end : end + TAG_SIZE]):  # fmt: skip
            raise WireError("auth", "no valid authentication tag for this link's key")
    try:
        msg_type = MsgType(type_code)
    except ValueError:
        raise WireError("type", f"unknown message type 0x{type_code:02x}") from None
    layout = PAYLOADS[msg_type]
    if length != layout.size:
        raise WireError("length", f"{msg_type.name} payload is {layout.size} bytes, got {length}")
    values = layout.unpack_from(data, HEADER_SIZE)
    n_floats = N_FLOATS[msg_type]
    for v in values[:n_floats]:
        if not math.isfinite(v):
            raise WireError("non_finite", f"{msg_type.name} carries a non-finite value")
    if msg_type in TELEMETRY and values[n_floats + 1] not in _DEVICE_STATES:  # after the fault bits
        raise WireError("state", f"{msg_type.name} carries an unknown device state {values[n_floats + 1]}")
    return Datagram(msg_type, session, seq, ack, t_send, t_echo, flags, values)


def _frame(data: bytes) -> tuple:
    """The header's fields once the frame is sound: magic, version, the length (with a tag when flagged)
    and the CRC."""
    n = len(data)
    if n < OVERHEAD:
        raise WireError("truncated", f"{n} bytes is shorter than the {OVERHEAD}-byte minimum")
    fields = HEADER.unpack_from(data)
    magic, version, length, flags = fields[0], fields[1], fields[8], fields[9]
    if magic != MAGIC:
        raise WireError("magic", f"bad magic {magic!r}")
    # The version is checked before anything else is trusted: another version may lay out the rest anew.
    if version != VERSION:
        raise WireError("version", f"version {version}, this console speaks {VERSION}")
    expected = OVERHEAD + length + (TAG_SIZE if flags & FLAG_AUTH else 0)
    if n != expected:
        kind = "truncated" if n < expected else "length"
        raise WireError(kind, f"{n} bytes but the header announces a {length}-byte payload")
    (crc,) = CRC.unpack_from(data, n - CRC.size)
    if zlib.crc32(memoryview(data)[: n - CRC.size]) != crc:
        raise WireError("crc", "CRC-32 mismatch")
    return fields

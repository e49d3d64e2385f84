"""The console's wire format: golden bytes, round trips, and every way a datagram is rejected."""

from __future__ import annotations

import struct
import zlib

import pytest
from hypothesis import given
from hypothesis import strategies as st

from console.link import wire
from console.link.wire import MsgType, WireError


def test_crc_is_the_ieee_crc32():
    # The standard check value of CRC-32/ISO-HDLC (zlib, Ethernet, PNG): a driver's CRC must match it.
    assert zlib.crc32(b"123456789") == 0xCBF43926


def test_hold_datagram_golden_bytes():
    data = wire.encode(MsgType.HOLD, 0x01020304, 5, ack=9, t_send_ns=0x0102030405060708, t_echo_ns=0x10)
    head = bytes.fromhex(
        "544c"  # 0  magic "TL"
        "01"  # 2  version 1
        "04"  # 3  type HOLD
        "04030201"  # 4  session 0x01020304, little-endian
        "05000000"  # 8  sequence 5
        "09000000"  # 12 ack 9
        "0807060504030201"  # 16 t_send_ns
        "1000000000000000"  # 24 t_echo_ns
        "0000"  # 32 payload length 0
        "0000"  # 34 flags
    )
    assert data == head + struct.pack("<I", zlib.crc32(head))
    assert len(data) == wire.OVERHEAD == 40


def test_slave_setpoint_payload_golden_bytes():
    values = (0.25, 0.5, -1.0, 0.0, 2.0, -0.5, 0.004)
    data = wire.encode(MsgType.SLAVE_SETPOINT, 1, 1, values)
    payload = data[wire.HEADER_SIZE : -4]
    assert payload == bytes.fromhex(
        "000000000000d03f"  # t_p3 0.25 m
        "000000000000e03f"  # l1 0.5 m
        "000000000000f0bf"  # l2 -1.0 m
        "0000000000000000"  # t_p6 0 rad
        "0000000000000040"  # t_s5 2 rad
        "000000000000e0bf"  # t_s6 -0.5 rad
        "fca9f1d24d62703f"  # gripper 0.004 m
    )
    assert data[32:34] == b"\x38\x00"  # 56-byte payload


@pytest.mark.parametrize(
    ("msg_type", "size"),
    [
        (MsgType.SLAVE_SETPOINT, 56),
        (MsgType.MASTER_COMMAND, 32),
        (MsgType.ENABLE, 0),
        (MsgType.HOLD, 0),
        (MsgType.HAND_TARGET, 56),
        (MsgType.SLAVE_STATE, 136),
        (MsgType.MASTER_STATE, 128),
    ],
)
def test_payload_sizes_are_the_documented_ones(msg_type, size):
    assert wire.PAYLOADS[msg_type].size == size


def _state_values():
    return (*(0.1 * i for i in range(16)), wire.Fault.WATCHDOG, int(wire.DeviceState.ENABLED))


def test_round_trip_keeps_every_field():
    values = _state_values()
    data = wire.encode(MsgType.SLAVE_STATE, 77, 0xFFFFFFFF, values, ack=3, t_send_ns=11, t_echo_ns=12)
    d = wire.decode(data)
    assert (d.type, d.session, d.sequence, d.ack, d.t_send_ns, d.t_echo_ns) == (
        MsgType.SLAVE_STATE, 77, 0xFFFFFFFF, 3, 11, 12,
    )  # fmt: skip
    assert d.values == pytest.approx(_state_values())


@given(st.lists(st.floats(allow_nan=False, allow_infinity=False, width=64), min_size=15, max_size=15))
def test_master_state_round_trip(floats):
    values = (*floats, 5, 1, 0b101)
    d = wire.decode(wire.encode(MsgType.MASTER_STATE, 1, 2, values))
    assert d.values == tuple(values)


def _good() -> bytes:
    return wire.encode(MsgType.SLAVE_STATE, 5, 6, _state_values())


def _recrc(body: bytes) -> bytes:
    return body + struct.pack("<I", zlib.crc32(body))


@pytest.mark.parametrize(
    ("mangle", "kind"),
    [
        (lambda b: b[:10], "truncated"),
        (lambda b: b[:-1], "truncated"),
        (lambda b: b + b"\x00", "length"),
        (lambda b: b"XX" + b[2:], "magic"),
        (lambda b: _recrc(b[:2] + b"\x02" + b[3:-4]), "version"),
        (lambda b: b[:-1] + bytes([b[-1] ^ 0xFF]), "crc"),
        (lambda b: b[:40] + bytes([b[40] ^ 0x01]) + b[41:], "crc"),
        (lambda b: _recrc(b[:3] + b"\x7f" + b[4:-4]), "type"),
    ],
)
def test_bad_datagrams_are_rejected_by_kind(mangle, kind):
    with pytest.raises(WireError) as exc:
        wire.decode(mangle(_good()))
    assert exc.value.kind == kind


def test_a_payload_of_the_wrong_size_for_its_type_is_rejected():
    body = wire.encode(MsgType.HOLD, 1, 1)[:-4]
    body = body[:3] + bytes([MsgType.ENABLE]) + body[4:32] + b"\x08\x00" + body[34:] + b"\x00" * 8
    with pytest.raises(WireError) as exc:
        wire.decode(_recrc(body))
    assert exc.value.kind == "length"


def test_non_finite_values_are_rejected():
    values = list(_state_values())
    values[3] = float("nan")
    with pytest.raises(WireError) as exc:
        wire.decode(wire.encode(MsgType.SLAVE_STATE, 1, 1, values))
    assert exc.value.kind == "non_finite"


@pytest.mark.parametrize("msg_type", [MsgType.SLAVE_STATE, MsgType.MASTER_STATE])
def test_an_unknown_device_state_is_rejected(msg_type):
    """A device that reports a state the console does not know (a newer firmware, a corrupted field that
    passed the CRC) is not believed: its telemetry is refused and counted, never turned into a crash."""
    n = wire.N_FLOATS[msg_type]
    values = [0.0] * n + [0, 7] + ([0] if msg_type is MsgType.MASTER_STATE else [])
    with pytest.raises(WireError) as exc:
        wire.decode(wire.encode(msg_type, 1, 1, values))
    assert exc.value.kind == "state"
    values[n + 1] = 2  # FAULT: known
    assert wire.decode(wire.encode(msg_type, 1, 1, values)).values[n + 1] == 2


@given(st.binary(max_size=300))
def test_random_bytes_raise_only_wire_errors(data):
    try:
        wire.decode(data)
    except WireError:
        pass

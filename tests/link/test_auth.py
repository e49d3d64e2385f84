"""Keyed links: every datagram authenticated (HMAC-SHA256, truncated to 16 bytes), so a local sender without
the key can neither take over the device nor poison the sequence numbers. Real processes, loopback only."""

from __future__ import annotations

import json
import socket
import struct
import time
import zlib

import numpy as np
import pytest

from console.link import wire
from console.link.url import parse_link_url
from console.worlds import console_world
from tests.link.peers import Emulator, step_realtime, tip, udp_port

KEY = bytes(range(32))


@pytest.fixture
def key_file(tmp_path):
    path = tmp_path / "link.key"
    path.write_text(KEY.hex())
    return path


def test_keyed_datagrams_round_trip_and_anything_else_is_refused():
    d = wire.encode(wire.MsgType.HOLD, 7, 3, key=KEY)
    assert len(d) == wire.OVERHEAD + wire.TAG_SIZE
    assert wire.decode(d, KEY).flags & wire.FLAG_AUTH
    assert wire.decode(d).type == wire.MsgType.HOLD  # an unkeyed receiver skips the tag
    for bad, why in (
        (wire.encode(wire.MsgType.HOLD, 7, 3), "unkeyed"),
        (wire.encode(wire.MsgType.HOLD, 7, 3, key=bytes(32)), "another key"),
    ):
        with pytest.raises(wire.WireError) as info:
            wire.decode(bad, KEY)
        assert info.value.kind == "auth", why
    # A forger who knows the layout rewrites the sequence and makes the CRC good again: the tag fails.
    body = d[:8] + struct.pack("<I", 3 + (1 << 31)) + d[12:-4]
    with pytest.raises(wire.WireError) as info:
        wire.decode(body + struct.pack("<I", zlib.crc32(body)), KEY)
    assert info.value.kind == "auth"


def test_a_link_url_reads_its_key_and_refuses_a_short_one(key_file, tmp_path):
    u = parse_link_url(f"udp://127.0.0.1:5005?key_file={key_file}")
    assert u.key == KEY and KEY.hex() not in repr(u)
    assert str(u) == "udp://127.0.0.1:5005"  # the key is never printed
    short = tmp_path / "short.key"
    short.write_text("abcd")
    with pytest.raises(ValueError, match="at least 16"):
        parse_link_url(f"udp://127.0.0.1:5005?key_file={short}")
    with pytest.raises(ValueError, match="unknown option"):
        parse_link_url(f"itp://127.0.0.1:36000?key_file={key_file}")  # ITP has no authentication


def _spray(port: int, seconds: float = 0.6) -> int:
    """A local sender without the key: a new session, ENABLE, then setpoints that would move the screws."""
    sent = 0
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        end, seq = time.monotonic() + seconds, 0
        while time.monotonic() < end and sent < 3000:
            seq += 1
            kind = wire.MsgType.ENABLE if seq < 50 else wire.MsgType.SLAVE_SETPOINT
            values = () if kind == wire.MsgType.ENABLE else (0.001, 0.001, 0.001, 0.0, 0.0, 0.0, 0.004)
            s.sendto(wire.encode(kind, 0xBADBAD, seq, values), ("127.0.0.1", port))
            sent += 1
            time.sleep(0.0005)
    return sent


@pytest.mark.parametrize("keyed", [False, True])
def test_a_sender_without_the_key_cannot_take_the_device_over(key_file, keyed):
    """Unkeyed, the idle device adopts the stranger's session and enables (the fault the key closes); keyed,
    it stays disabled and counts every stranger's datagram as unauthenticated."""
    port = udp_port()
    args = ["--role", "slave", "--port", port, "--stats", "--stats-every-s", "0.2"]
    emu = Emulator(*args, *(["--key-file", key_file] if keyed else [])).start()
    try:
        sent = _spray(int(port))
        time.sleep(0.3)
    finally:
        _code, out, _err = emu.stop()
    stats = emu.last_stats(out)
    states = {json.loads(line)["state"] for line in out.splitlines() if line.startswith("{")}
    if keyed:
        assert states == {"disabled"} and stats["rx"] == 0
        assert stats["rejected_auth"] >= sent
    else:
        assert "enabled" in states and stats["rx"] > 0  # taken over while the stranger sent


def test_a_keyed_console_drives_a_keyed_device(key_file):
    port = udp_port()
    with Emulator("--role", "slave", "--port", port, "--key-file", key_file):
        w = console_world(slave_link=f"udp://127.0.0.1:{port}?key_file={key_file}")
        try:
            home = tip(w)
            w.set_target(w.master.position_m + np.array([0.01, 0.0, 0.0]))
            step_realtime(w, 1.0)
            health = w.link_health()["slave"]
            assert health["status"] == "ok" and health["counters"]["rejected_auth"] == 0
            assert np.linalg.norm(tip(w) - home) > 0.002  # the device moved on authenticated commands
        finally:
            w.close()


def test_the_protocol_documents_test_vector():
    """PROTOCOL.md 2.3's test vector is what the console sends."""
    from pathlib import Path

    import console.link

    doc = (Path(console.link.__file__).parent / "PROTOCOL.md").read_text()
    d = wire.encode(wire.MsgType.HOLD, 7, 3, key=KEY)
    assert d[36:52].hex() in doc and d.hex() in doc

"""The Raven II's Interoperable Teleoperation Protocol: byte-exact packets and drift-free increments.

Golden bytes are built by hand from the field lists of ``uw-biorobotics/raven2``
``include/itp_teleoperation.h`` (``u_struct``/``v_struct``, packed, little-endian x86) and the checksum of
``src/raven/network_layer.cpp`` (``UDPChecksum``).
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from console.kinematics import se3
from console.link import itp
from console.link.itp_pose import IncrementReceiver, IncrementSender

D1 = "000000000000f03f"  # 1.0 as a little-endian IEEE double
D0 = "0000000000000000"
DH = "000000000000e03f"  # 0.5
DMH = "000000000000e0bf"  # -0.5


def _u() -> itp.UStruct:
    return itp.UStruct(
        sequence=7, pactyp=1, version=2, delx=[100, -200], dely=[3, 0], delz=[-4, 5],
        Qx=[0.0, 0.5], Qy=[0.0, -0.5], Qz=[0.0, 0.5], Qw=[1.0, 0.5],
        buttonstate=[0, 1], grasp=[-10, 20], surgeon_mode=1,
    )  # fmt: skip


U_GOLDEN = bytes.fromhex(
    "07000000"  # 0   sequence 7
    "01000000"  # 4   pactyp 1
    "02000000"  # 8   version 2
    "64000000"
    "38ffffff"  # 12  delx {100, -200} um
    "03000000"
    "00000000"  # 20  dely {3, 0}
    "fcffffff"
    "05000000"  # 28  delz {-4, 5}
    + D0
    + DH  # 36  Qx {0, 0.5}
    + D0
    + DMH  # 52  Qy {0, -0.5}
    + D0
    + DH  # 68  Qz {0, 0.5}
    + D1
    + DH  # 84  Qw {1, 0.5}
    + "00000000"
    "01000000"  # 100 buttonstate {0, 1}
    "f6ffffff"
    "14000000"  # 108 grasp {-10, 20} mrad
    "01000000"  # 116 surgeon_mode ENGAGED
    "a9ffffff"  # 120 checksum: 1 + (100-200) + (3+0) + (-4+5) + (0+1) + 7 = -87
)


def test_u_struct_is_124_bytes_packed():
    assert itp.U_STRUCT.size == 124
    assert itp.U_STRUCT_UNPACKED.size == 128
    assert itp.V_STRUCT.size == 52


def test_u_struct_golden_bytes():
    assert len(U_GOLDEN) == 124
    assert _u().pack() == U_GOLDEN


def test_u_struct_checksum_is_udpchecksum():
    u = _u()
    assert u.compute_checksum() == -87
    # grasp and the quaternions are not covered by the Raven's checksum
    u.grasp, u.Qw = [999, 999], [0.0, 0.0]
    assert u.compute_checksum() == -87


def test_u_struct_checksum_wraps_like_a_c_int():
    u = itp.UStruct(sequence=0xFFFFFFFF, delx=[2**31 - 1, 0], surgeon_mode=1)
    # (int)0xFFFFFFFF is -1; INT_MAX + 1 - 1 = INT_MAX
    assert u.compute_checksum() == 2**31 - 1


def test_u_struct_decodes_both_layouts():
    u = itp.UStruct.unpack(U_GOLDEN)
    expected = _u()
    expected.pack()  # fills in the checksum
    assert u == expected and u.checksum_ok()
    unpacked = U_GOLDEN[:36] + b"\x00" * 4 + U_GOLDEN[36:]  # the older header's alignment pad on x86-64
    assert itp.UStruct.unpack(unpacked) == u
    with pytest.raises(ValueError):
        itp.UStruct.unpack(U_GOLDEN[:-1])


def test_v_struct_golden_bytes():
    v = itp.VStruct(sequence=3, last_sequence=7, pactyp=0, version=0, fx=[1500, 0], fy=[-250, 0], fz=[0, 0],
                    runlevel=itp.RL_PEDAL_DN, jointflags=0b101)  # fmt: skip
    golden = bytes.fromhex(
        "03000000"  # 0  sequence
        "07000000"  # 4  last_sequence
        "00000000"  # 8  pactyp
        "00000000"  # 12 version
        "dc050000"
        "00000000"  # 16 fx {1500, 0} mN
        "06ffffff"
        "00000000"  # 24 fy {-250, 0}
        "00000000"
        "00000000"  # 32 fz
        "03000000"  # 40 runlevel RL_PEDAL_DN
        "05000000"  # 44 jointflags
        "f4040000"  # 48 checksum: 3 + 7 + 1500 - 250 + 3 + 5 = 1268 = 0x4f4
    )
    assert v.pack() == golden
    back = itp.VStruct.unpack(golden)
    assert back == v and back.checksum_ok()


def test_v_struct_zero_checksum_means_not_computed():
    data = bytearray(itp.VStruct(sequence=1, last_sequence=1).pack())
    data[48:52] = b"\x00\x00\x00\x00"
    assert itp.VStruct.unpack(bytes(data)).checksum_ok()
    data[48:52] = b"\x01\x00\x00\x00"
    assert not itp.VStruct.unpack(bytes(data)).checksum_ok()


def test_force_mn_rounds_and_saturates():
    assert itp.force_mn([1.5, -0.0004, 1e9]) == [1500, 0, 2**31 - 1]


def _rot(rx, ry, rz):
    return se3.exp_so3(np.array([rx, ry, rz]))


poses = st.tuples(
    st.floats(-0.05, 0.05), st.floats(-0.05, 0.05), st.floats(-0.05, 0.05),
    st.floats(-0.3, 0.3), st.floats(-0.3, 0.3), st.floats(-0.3, 0.3), st.floats(0.0, 0.008),
)  # fmt: skip


@settings(max_examples=30, deadline=None)
@given(st.lists(poses, min_size=1, max_size=60))
def test_increments_reproduce_the_pose_without_drift(path):
    p0, R0 = np.array([0.0, 0.0, 0.1]), np.eye(3)
    tx, rx = IncrementSender(p0, R0, 0.004), IncrementReceiver(p0, R0, 0.004)
    for x, y, z, a, b, c, g in path:
        # through the bytes, as a peer would see them
        u = itp.UStruct.unpack(_fill(tx, p0 + np.array([x, y, z]), _rot(a, b, c), g).pack())
        rx.apply(u, 0)
    x, y, z, a, b, c, g = path[-1]
    # one rounding to micrometres, never accumulated
    assert np.max(np.abs(rx.position_m - (p0 + np.array([x, y, z])))) <= 0.5e-6
    assert np.allclose(rx.R, _rot(a, b, c), atol=1e-9)
    assert abs(rx.opening_m - g) <= 0.5e-3 / itp.GRASP_RAD_PER_M + 1e-12


def _fill(tx, p, R, g, engaged=True, arm=0):
    u = itp.UStruct(sequence=1)
    tx.fill(u, arm, p, R, g, engaged)
    return u


def test_disengaged_sends_nothing_and_reengages_without_a_jump():
    p0 = np.array([0.0, 0.0, 0.1])
    tx, rx = IncrementSender(p0, np.eye(3)), IncrementReceiver(p0, np.eye(3))
    rx.apply(_fill(tx, p0 + np.array([0.001, 0, 0]), np.eye(3), 0.0), 0)
    # the master moves while the pedal is up
    u = _fill(tx, p0 + np.array([0.02, 0, 0]), _rot(0, 0, 0.5), 0.0, engaged=False)
    assert (u.surgeon_mode, u.delx[0], u.Qw[0]) == (0, 0, 1.0)
    assert not rx.apply(u, 0)
    rx.apply(_fill(tx, p0 + np.array([0.021, 0, 0]), _rot(0, 0, 0.5), 0.0), 0)  # pedal down, then 1 mm more
    assert rx.position_m == pytest.approx(p0 + np.array([0.002, 0, 0]), abs=1e-9)
    assert np.allclose(rx.R, np.eye(3), atol=1e-9)


def test_the_other_arm_is_left_alone():
    tx = IncrementSender(np.zeros(3), np.eye(3))
    u = _fill(tx, [0.001, 0, 0], np.eye(3), 0.0, arm=1)
    assert (u.delx, u.Qw) == ([0, 1000], [1.0, 1.0])

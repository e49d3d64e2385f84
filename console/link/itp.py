"""The Interoperable Teleoperation Protocol (ITP) of the Raven II: packet layouts, checksum, units.

Source: ``uw-biorobotics/raven2``, ``include/itp_teleoperation.h`` (the two structs, declared
``__attribute__((__packed__))`` in the current header), ``src/raven/network_layer.cpp`` (UDP on port 36000,
``UDPChecksum``, the sequence rule) and ``src/raven/local_io.cpp`` (``teleopIntoDS1``: how the slave applies
the increments). The C structs go on the wire as their memory image, so the byte order is the host's: x86,
little-endian.

``u_struct``, master to slave, 124 bytes (packed)::

    off  type          field
      0  uint32        sequence
      4  uint32        pactyp        protocol type (not read by the Raven)
      8  uint32        version       (not read by the Raven)
     12  int32[2]      delx          position increment per arm, micrometres (data1.xd is in microns)
     20  int32[2]      dely
     28  int32[2]      delz
     36  float64[2]    Qx            orientation increment per arm, unit quaternion; the slave
     52  float64[2]    Qy              pre-multiplies it: Q_ori = q_incr * Q_ori
     68  float64[2]    Qz
     84  float64[2]    Qw
    100  int32[2]      buttonstate
    108  int32[2]      grasp         grasp increment, milliradians; the slave subtracts it (positive closes)
    116  int32         surgeon_mode  1 engaged (pedal down), 0 disengaged
    120  int32         checksum      UDPChecksum: surgeon_mode + del{x,y,z}[0..1] + buttonstate[0..1]
                                     + sequence, 32-bit wrap-around

An older revision of the header had the packing commented out: on x86-64 its ``u_struct`` has 4 pad bytes
after ``delz`` (128 bytes, the doubles at offset 40). Both are decoded; the console sends the packed form.

``v_struct``, slave to master, 52 bytes: sequence, last_sequence (the u sequence it answers), pactyp,
version (uint32 each), fx[2], fy[2], fz[2] (int32), runlevel (int32), jointflags (uint32, a bit per joint at
a limit), checksum (int32). The Raven's sources do not fill ``v_struct`` (its send is compiled out) and give
no force unit or checksum rule: the console sends forces in millinewtons and the checksum as the 32-bit sum
of the other integer fields, and accepts a zero checksum as "not computed".
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass, field

U_STRUCT = struct.Struct("<3I6i8d4i2i")  # packed: 124 bytes
U_STRUCT_UNPACKED = struct.Struct("<3I6i4x8d4i2i")  # unpacked, x86-64 alignment: 128 bytes
V_STRUCT = struct.Struct("<4I6iiIi")  # 52 bytes

#: network_layer.cpp's SERVER_PORT.
RAVEN_PORT = 36000
SURGEON_ENGAGED, SURGEON_DISENGAGED = 1, 0
#: Runlevels, include/raven/defines.h.
RL_E_STOP, RL_INIT, RL_PEDAL_UP, RL_PEDAL_DN = 0, 1, 2, 3
MICRON_PER_M = 1_000_000.0
MRAD_PER_RAD = 1000.0
MN_PER_N = 1000.0
#: The console's gripper opening (m) to a grasp angle (rad): an 8 mm opening is 0.8 rad (46 degrees).
GRASP_RAD_PER_M = 100.0


def _i32(x: int) -> int:
    return ((x + (1 << 31)) & 0xFFFFFFFF) - (1 << 31)


@dataclass
class UStruct:
    sequence: int = 0
    pactyp: int = 0
    version: int = 0
    delx: list[int] = field(default_factory=lambda: [0, 0])
    dely: list[int] = field(default_factory=lambda: [0, 0])
    delz: list[int] = field(default_factory=lambda: [0, 0])
    Qx: list[float] = field(default_factory=lambda: [0.0, 0.0])
    Qy: list[float] = field(default_factory=lambda: [0.0, 0.0])
    Qz: list[float] = field(default_factory=lambda: [0.0, 0.0])
    Qw: list[float] = field(default_factory=lambda: [1.0, 1.0])
    buttonstate: list[int] = field(default_factory=lambda: [0, 0])
    grasp: list[int] = field(default_factory=lambda: [0, 0])
    surgeon_mode: int = SURGEON_DISENGAGED
    checksum: int = 0

    def compute_checksum(self) -> int:
        """``UDPChecksum`` of network_layer.cpp (int arithmetic, wraps at 32 bits)."""
        s = self.surgeon_mode + sum(self.delx) + sum(self.dely) + sum(self.delz) + sum(self.buttonstate)
        return _i32(s + _i32(self.sequence))

    def pack(self) -> bytes:
        self.checksum = self.compute_checksum()
        return U_STRUCT.pack(
            self.sequence, self.pactyp, self.version, *self.delx, *self.dely, *self.delz,
            *self.Qx, *self.Qy, *self.Qz, *self.Qw, *self.buttonstate, *self.grasp,
            self.surgeon_mode, self.checksum,
        )  # fmt: skip

    @classmethod
    def unpack(cls, data: bytes) -> UStruct:
        """Either layout, told apart by size; ``ValueError`` for any other size."""
        layout = {U_STRUCT.size: U_STRUCT, U_STRUCT_UNPACKED.size: U_STRUCT_UNPACKED}.get(len(data))
        if layout is None:
            raise ValueError(
                f"a u_struct is {U_STRUCT.size} (or {U_STRUCT_UNPACKED.size}) bytes, got {len(data)}"
            )
        f = layout.unpack(data)
        return cls(f[0], f[1], f[2], [f[3], f[4]], [f[5], f[6]], [f[7], f[8]], [f[9], f[10]], [f[11], f[12]],
                   [f[13], f[14]], [f[15], f[16]], [f[17], f[18]], [f[19], f[20]], f[21], f[22])  # fmt: skip

    def checksum_ok(self) -> bool:
        return self.checksum == self.compute_checksum()

    def quaternion_xyzw(self, arm: int) -> tuple[float, float, float, float]:
        return self.Qx[arm], self.Qy[arm], self.Qz[arm], self.Qw[arm]

    def finite(self) -> bool:
        return all(math.isfinite(v) for v in (*self.Qx, *self.Qy, *self.Qz, *self.Qw))


@dataclass
class VStruct:
    sequence: int = 0
    last_sequence: int = 0
    pactyp: int = 0
    version: int = 0
    fx: list[int] = field(default_factory=lambda: [0, 0])
    fy: list[int] = field(default_factory=lambda: [0, 0])
    fz: list[int] = field(default_factory=lambda: [0, 0])
    runlevel: int = RL_INIT
    jointflags: int = 0
    checksum: int = 0

    def compute_checksum(self) -> int:
        """The console's rule (the Raven gives none): the 32-bit sum of every other integer field."""
        s = self.sequence + self.last_sequence + self.pactyp + self.version
        s += sum(self.fx) + sum(self.fy) + sum(self.fz) + self.runlevel + self.jointflags
        return _i32(s)

    def pack(self) -> bytes:
        self.checksum = self.compute_checksum()
        return V_STRUCT.pack(
            self.sequence, self.last_sequence, self.pactyp, self.version, *self.fx, *self.fy, *self.fz,
            self.runlevel, self.jointflags, self.checksum,
        )  # fmt: skip

    @classmethod
    def unpack(cls, data: bytes) -> VStruct:
        if len(data) != V_STRUCT.size:
            raise ValueError(f"a v_struct is {V_STRUCT.size} bytes, got {len(data)}")
        f = V_STRUCT.unpack(data)
        return cls(f[0], f[1], f[2], f[3], [f[4], f[5]], [f[6], f[7]], [f[8], f[9]], f[10], f[11], f[12])

    def checksum_ok(self) -> bool:
        return self.checksum in (0, self.compute_checksum())


def force_mn(force_n) -> list[int]:
    """A force (N, 3) as the int32 millinewtons of a v_struct, saturated to the int32 range."""
    lim = (1 << 31) - 1
    return [int(max(-lim, min(lim, round(float(f) * MN_PER_N)))) for f in force_n]

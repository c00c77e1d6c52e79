"""The H1-2's low-level messages ("hg" family: `rt/lowcmd`, `rt/lowstate`) as packed C structs,
their CRC and the wireless remote, without DDS (docs/deploy.md has the facts).

LowCmd_ (1004 bytes): mode_pr u8, mode_machine u8, 2 pad, 35 x MotorCmd_ (mode u8, 3 pad,
q dq tau kp kd f32, reserve u32), reserve u32[4], crc u32.
LowState_ (2092 bytes): version u32[2], mode_pr u8, mode_machine u8, 2 pad, tick u32,
IMUState_ (quaternion f32[4] w x y z, gyroscope f32[3], accelerometer f32[3], rpy f32[3],
temperature i16, 2 pad), 35 x MotorState_ (mode u8, 3 pad, q dq ddq tau_est f32,
temperature i16[2], vol f32, sensor u32[2], motorstate u32, reserve u32[4]),
wireless_remote u8[40], reserve u32[4], crc u32.

CRC: the packed struct as little-endian u32 words without the last (the crc), CRC-32 with
polynomial 0x04C11DB7, init 0xFFFFFFFF, one word at a time MSB first, no reflection, no final
XOR (= CRC-32/MPEG-2 over each word's big-endian bytes), computed through zlib.
"""

from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass, field

import numpy as np

from dbhl.errors import DbhlError

NUM_MOTORS = 35
MOTOR_CMD = "B3x5fI"
LOW_CMD = "<2B2x" + MOTOR_CMD * NUM_MOTORS + "5I"
IMU = "4f3f3f3fh2x"
MOTOR_STATE = "B3x4f2hf2II4I"
LOW_STATE = "<2I2B2xI" + IMU + MOTOR_STATE * NUM_MOTORS + "40B5I"
LOW_CMD_SIZE = struct.calcsize(LOW_CMD)  # 1004
LOW_STATE_SIZE = struct.calcsize(LOW_STATE)  # 2092


# CRC-32/MPEG-2 is the non-reflected twin of zlib's CRC-32 (same polynomial): feeding zlib each
# byte bit-reversed and bit-reversing its result (without zlib's final XOR) gives MPEG-2's value,
# at C speed (a Python loop over a LowState's 2,088 bytes costs ~1 ms; this ~10 us).
_REVERSED_BYTE = bytes(int(f"{i:08b}"[::-1], 2) for i in range(256))


def _reverse32(x: int) -> int:
    return int(f"{x:032b}"[::-1], 2)


def crc32_words(words: np.ndarray) -> int:
    """Unitree's CRC over u32 words (each fed MSB first)."""
    be = np.asarray(words, dtype="<u4").astype(">u4").tobytes()  # each word's MSB first
    return _reverse32(zlib.crc32(be.translate(_REVERSED_BYTE)) ^ 0xFFFFFFFF)


def crc_of(packed: bytes) -> int:
    """The CRC of a packed message: all words but the last (the crc field)."""
    if len(packed) % 4:
        raise DbhlError(f"a packed message has {len(packed)} bytes; allowed: a multiple of 4")
    return crc32_words(np.frombuffer(packed[:-4], dtype="<u4"))


def _sealed(raw: bytes, with_crc: bool, crc: int) -> tuple[bytes, int]:
    """The packed message with its CRC in the last word (or `crc` as given)."""
    crc = crc_of(raw) if with_crc else crc
    return raw[:-4] + struct.pack("<I", crc), crc


def _zeros(n: int) -> tuple[int, ...]:
    return (0,) * n


@dataclass
class MotorCmd:
    mode: int = 0
    q: float = 0.0
    dq: float = 0.0
    tau: float = 0.0
    kp: float = 0.0
    kd: float = 0.0
    reserve: int = 0


@dataclass
class LowCmd:
    mode_pr: int = 0
    mode_machine: int = 0
    motor_cmd: list[MotorCmd] = field(default_factory=lambda: [MotorCmd()
                                                               for _ in range(NUM_MOTORS)])
    reserve: tuple[int, ...] = _zeros(4)
    crc: int = 0

    def values(self) -> list:
        """Every field, flattened in declaration order (the order of LOW_CMD's fields)."""
        if len(self.motor_cmd) != NUM_MOTORS:
            raise DbhlError(f"LowCmd has {len(self.motor_cmd)} motor commands; allowed: "
                            f"{NUM_MOTORS}")
        values: list = [self.mode_pr, self.mode_machine]
        for m in self.motor_cmd:
            values += [m.mode, m.q, m.dq, m.tau, m.kp, m.kd, m.reserve]
        return values + [*self.reserve, self.crc]

    @classmethod
    def from_values(cls, v: tuple) -> LowCmd:
        motors = [MotorCmd(*v[2 + 7 * i: 2 + 7 * i + 7]) for i in range(NUM_MOTORS)]
        return cls(v[0], v[1], motors, tuple(v[-5:-1]), v[-1])

    def pack(self, *, with_crc: bool = True) -> bytes:
        """The C struct; with_crc: seal it with its CRC (also stored in self.crc)."""
        raw, self.crc = _sealed(struct.pack(LOW_CMD, *self.values()), with_crc, self.crc)
        return raw

    @classmethod
    def unpack(cls, raw: bytes) -> LowCmd:
        if len(raw) != LOW_CMD_SIZE:
            raise DbhlError(f"LowCmd of {len(raw)} bytes; allowed: {LOW_CMD_SIZE}")
        return cls.from_values(struct.unpack(LOW_CMD, raw))

    def crc_ok(self) -> bool:
        """Whether the crc field is the CRC of the rest (what the robot checks)."""
        return crc_of(self.pack(with_crc=False)) == self.crc


@dataclass
class MotorState:
    mode: int = 0
    q: float = 0.0
    dq: float = 0.0
    ddq: float = 0.0
    tau_est: float = 0.0
    temperature: tuple[int, int] = (0, 0)
    vol: float = 0.0
    sensor: tuple[int, int] = (0, 0)
    motorstate: int = 0
    reserve: tuple[int, ...] = _zeros(4)


@dataclass
class LowState:
    mode_pr: int = 0
    mode_machine: int = 0
    tick: int = 0
    quaternion: tuple[float, ...] = (1.0, 0.0, 0.0, 0.0)  # w, x, y, z
    gyroscope: tuple[float, ...] = (0.0, 0.0, 0.0)
    accelerometer: tuple[float, ...] = (0.0, 0.0, 0.0)
    rpy: tuple[float, ...] = (0.0, 0.0, 0.0)
    motor_state: list[MotorState] = field(default_factory=lambda: [MotorState()
                                                                   for _ in range(NUM_MOTORS)])
    wireless_remote: bytes = bytes(40)
    crc: int = 0
    version: tuple[int, int] = (0, 0)
    imu_temperature: int = 0
    reserve: tuple[int, ...] = _zeros(4)

    def values(self) -> list:
        """Every field, flattened in declaration order (the order of LOW_STATE's fields)."""
        if len(self.motor_state) != NUM_MOTORS:
            raise DbhlError(f"LowState has {len(self.motor_state)} motor states; allowed: "
                            f"{NUM_MOTORS}")
        values: list = [*self.version, self.mode_pr, self.mode_machine, self.tick,
                        *self.quaternion, *self.gyroscope, *self.accelerometer, *self.rpy,
                        self.imu_temperature]
        for m in self.motor_state:
            values += [m.mode, m.q, m.dq, m.ddq, m.tau_est, *m.temperature, m.vol, *m.sensor,
                       m.motorstate, *m.reserve]
        return values + [*self.wireless_remote, *self.reserve, self.crc]

    @classmethod
    def from_values(cls, v: tuple) -> LowState:
        i = 5
        quat, gyro, acc, rpy = v[i:i + 4], v[i + 4:i + 7], v[i + 7:i + 10], v[i + 10:i + 13]
        imu_temperature = v[i + 13]
        i += 14
        motors = []
        for _ in range(NUM_MOTORS):
            m = v[i:i + 15]
            motors.append(MotorState(*m[:5], tuple(m[5:7]), m[7], tuple(m[8:10]), m[10],
                                     tuple(m[11:15])))
            i += 15
        remote = bytes(v[i:i + 40])
        return cls(v[2], v[3], v[4], quat, gyro, acc, rpy, motors, remote, v[-1],
                   version=tuple(v[0:2]), imu_temperature=imu_temperature,
                   reserve=tuple(v[-5:-1]))

    def pack(self, *, with_crc: bool = True) -> bytes:
        """The C struct; with_crc: seal it with its CRC (also stored in self.crc)."""
        raw, self.crc = _sealed(struct.pack(LOW_STATE, *self.values()), with_crc, self.crc)
        return raw

    @classmethod
    def unpack(cls, raw: bytes) -> LowState:
        if len(raw) != LOW_STATE_SIZE:
            raise DbhlError(f"LowState of {len(raw)} bytes; allowed: {LOW_STATE_SIZE}")
        return cls.from_values(struct.unpack(LOW_STATE, raw))

    def crc_ok(self) -> bool:
        """Whether the crc field is the CRC of the rest."""
        return crc_of(self.pack(with_crc=False)) == self.crc


# ---------------------------------------------------------------- the wireless remote
BUTTONS = ("R1", "L1", "start", "select", "R2", "L2", "F1", "F2", "A", "B", "X", "Y", "up",
           "right", "down", "left")


@dataclass(frozen=True)
class Remote:
    buttons: frozenset[str]
    lx: float
    ly: float
    rx: float
    ry: float

    def velocity_command(self, scale: tuple[float, float, float] = (1.0, 1.0, 1.0)
                         ) -> tuple[float, float, float]:
        """Unitree's mapping: [ly, -lx, -rx] (times per-axis scales)."""
        return (self.ly * scale[0], -self.lx * scale[1], -self.rx * scale[2])


def parse_remote(raw: bytes) -> Remote:
    if len(raw) != 40:
        raise DbhlError(f"wireless_remote has {len(raw)} bytes; allowed: 40")
    keys = struct.unpack_from("<H", raw, 2)[0]
    lx, rx, ry = struct.unpack_from("<3f", raw, 4)
    ly = struct.unpack_from("<f", raw, 20)[0]
    return Remote(frozenset(b for i, b in enumerate(BUTTONS) if keys >> i & 1), lx, ly, rx, ry)


def make_remote(buttons: tuple[str, ...] = (), lx: float = 0.0, ly: float = 0.0,
                rx: float = 0.0, ry: float = 0.0) -> bytes:
    """The 40 bytes a remote with these buttons pressed and stick values sends."""
    unknown = set(buttons) - set(BUTTONS)
    if unknown:
        raise DbhlError(f"unknown buttons {sorted(unknown)}; allowed: {', '.join(BUTTONS)}")
    raw = bytearray(40)
    struct.pack_into("<H", raw, 2, sum(1 << BUTTONS.index(b) for b in set(buttons)))
    struct.pack_into("<3f", raw, 4, lx, rx, ry)
    struct.pack_into("<f", raw, 20, ly)
    return bytes(raw)

"""The "hg" message types as Cyclone DDS IDL structs (the type names the robot's firmware and
Unitree's SDK use), and their conversion to and from `dbhl.deploy.messages`' dataclasses, which
carry the CRC logic. Importing this module needs the `deploy` extra (cyclonedds 0.10.x).

IdlLowCmd and IdlLowState (de)serialize plain little-endian CDR, what Cyclone writes for these final
types, through `dbhl.deploy.cdr` (15x faster than the binding's generic serializer, which stays
the path for any other encoding).

No `from __future__ import annotations` here: cyclonedds reads the field types at class creation."""

from dataclasses import dataclass

import cyclonedds.idl.annotations as annotate
from cyclonedds.idl import IdlStruct
from cyclonedds.idl.types import array, float32, int16, uint8, uint32

from dbhl.deploy import cdr
from dbhl.deploy.messages import NUM_MOTORS, LowCmd, LowState, MotorCmd, MotorState

PREFIX = "unitree_hg.msg.dds_."


@dataclass
@annotate.final
@annotate.autoid("sequential")
class IdlMotorCmd(IdlStruct, typename=PREFIX + "MotorCmd_"):
    mode: uint8
    q: float32
    dq: float32
    tau: float32
    kp: float32
    kd: float32
    reserve: uint32


@dataclass
@annotate.final
@annotate.autoid("sequential")
class IdlLowCmd(IdlStruct, typename=PREFIX + "LowCmd_"):
    mode_pr: uint8
    mode_machine: uint8
    motor_cmd: array[IdlMotorCmd, NUM_MOTORS]
    reserve: array[uint32, 4]
    crc: uint32


@dataclass
@annotate.final
@annotate.autoid("sequential")
class IdlImuState(IdlStruct, typename=PREFIX + "IMUState_"):
    quaternion: array[float32, 4]
    gyroscope: array[float32, 3]
    accelerometer: array[float32, 3]
    rpy: array[float32, 3]
    temperature: int16


@dataclass
@annotate.final
@annotate.autoid("sequential")
class IdlMotorState(IdlStruct, typename=PREFIX + "MotorState_"):
    mode: uint8
    q: float32
    dq: float32
    ddq: float32
    tau_est: float32
    temperature: array[int16, 2]
    vol: float32
    sensor: array[uint32, 2]
    motorstate: uint32
    reserve: array[uint32, 4]


@dataclass
@annotate.final
@annotate.autoid("sequential")
class IdlLowState(IdlStruct, typename=PREFIX + "LowState_"):
    version: array[uint32, 2]
    mode_pr: uint8
    mode_machine: uint8
    tick: uint32
    imu_state: IdlImuState
    motor_state: array[IdlMotorState, NUM_MOTORS]
    wireless_remote: array[uint8, 40]
    reserve: array[uint32, 4]
    crc: uint32


# ---------------------------------------------------------------- conversions
def cmd_to_idl(cmd: LowCmd) -> IdlLowCmd:
    motors = [IdlMotorCmd(m.mode, m.q, m.dq, m.tau, m.kp, m.kd, m.reserve) for m in cmd.motor_cmd]
    return IdlLowCmd(cmd.mode_pr, cmd.mode_machine, motors, list(cmd.reserve), cmd.crc)


def cmd_from_idl(msg: IdlLowCmd) -> LowCmd:
    motors = [MotorCmd(m.mode, m.q, m.dq, m.tau, m.kp, m.kd, m.reserve) for m in msg.motor_cmd]
    return LowCmd(msg.mode_pr, msg.mode_machine, motors, tuple(msg.reserve), msg.crc)


def state_to_idl(st: LowState) -> IdlLowState:
    imu = IdlImuState(list(st.quaternion), list(st.gyroscope), list(st.accelerometer),
                    list(st.rpy), st.imu_temperature)
    motors = [IdlMotorState(m.mode, m.q, m.dq, m.ddq, m.tau_est, list(m.temperature), m.vol,
                          list(m.sensor), m.motorstate, list(m.reserve))
              for m in st.motor_state]
    return IdlLowState(list(st.version), st.mode_pr, st.mode_machine, st.tick, imu, motors,
                     bytes(st.wireless_remote), list(st.reserve), st.crc)


def state_from_idl(msg: IdlLowState) -> LowState:
    imu = msg.imu_state
    motors = [MotorState(m.mode, m.q, m.dq, m.ddq, m.tau_est, tuple(m.temperature), m.vol,
                         tuple(m.sensor), m.motorstate, tuple(m.reserve))
              for m in msg.motor_state]
    return LowState(msg.mode_pr, msg.mode_machine, msg.tick, tuple(imu.quaternion),
                    tuple(imu.gyroscope), tuple(imu.accelerometer), tuple(imu.rpy), motors,
                    bytes(msg.wireless_remote), msg.crc, version=tuple(msg.version),
                    imu_temperature=imu.temperature, reserve=tuple(msg.reserve))


def _plain_cdr_fast_path(cls: type, to_wire, from_wire) -> None:
    """Give an IDL class `dbhl.deploy.cdr`'s (de)serializer for plain CDR, what the writer and
    reader ask for; any other encoding keeps the binding's generic path. (Installed after the
    class is made: a mixin base would be taken for an IDL base struct.)"""
    generic_serialize, generic_deserialize = cls.serialize, cls.deserialize

    def serialize(self, buffer=None, endianness=None, use_version_2=None) -> bytes:
        if buffer is None and endianness is None and not use_version_2:
            return to_wire(self)
        return generic_serialize(self, buffer, endianness, use_version_2)

    def deserialize(klass, data: bytes, has_header: bool = True, use_version_2=None):
        if has_header and not use_version_2 and cdr.is_plain_cdr(data):
            return from_wire(data)
        return generic_deserialize(data, has_header=has_header, use_version_2=use_version_2)

    cls.serialize, cls.deserialize = serialize, classmethod(deserialize)


_plain_cdr_fast_path(IdlLowCmd, lambda msg: cdr.encode_cmd(cmd_from_idl(msg)),
                     lambda data: cmd_to_idl(cdr.decode_cmd(data)))
_plain_cdr_fast_path(IdlLowState, lambda msg: cdr.encode_state(state_from_idl(msg)),
                     lambda data: state_to_idl(cdr.decode_state(data)))

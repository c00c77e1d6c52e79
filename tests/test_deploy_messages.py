"""The H1-2 low-level messages: sizes of the C structs, pack/unpack round trips, the CRC against
an independent bitwise CRC-32/MPEG-2 (itself checked on the standard check string) and the
remote's buttons and sticks."""

from __future__ import annotations

import struct

import numpy as np
import pytest

from dbhl.deploy.messages import (
    LOW_CMD_SIZE,
    LOW_STATE_SIZE,
    LowCmd,
    LowState,
    MotorCmd,
    MotorState,
    crc32_words,
    make_remote,
    parse_remote,
)
from dbhl.errors import DbhlError


def mpeg2_bitwise(data: bytes) -> int:
    """CRC-32/MPEG-2 bit by bit: poly 0x04C11DB7, init 0xFFFFFFFF, no reflection, no xorout."""
    crc = 0xFFFFFFFF
    for byte in data:
        crc ^= byte << 24
        for _ in range(8):
            crc = ((crc << 1) ^ 0x04C11DB7) & 0xFFFFFFFF if crc & 0x80000000 else \
                (crc << 1) & 0xFFFFFFFF
    return crc


def test_reference_crc_matches_the_standard_check_value():
    assert mpeg2_bitwise(b"123456789") == 0x0376E6E7  # the catalogue's check value


def test_word_crc_equals_mpeg2_over_big_endian_words():
    rng = np.random.default_rng(0)
    words = rng.integers(0, 2**32, size=37, dtype=np.uint64).astype(np.uint32)
    assert crc32_words(words) == mpeg2_bitwise(words.astype(">u4").tobytes())
    assert crc32_words(np.array([0], dtype=np.uint32)) == mpeg2_bitwise(bytes(4))


def test_struct_sizes_match_the_c_layouts():
    assert LOW_CMD_SIZE == 1004 and LOW_STATE_SIZE == 2092


def test_lowcmd_round_trip_and_crc():
    cmd = LowCmd(mode_pr=0, mode_machine=6)
    cmd.motor_cmd[3] = MotorCmd(mode=1, q=0.3, dq=-0.1, tau=1.5, kp=200.0, kd=4.0)
    raw = cmd.pack()
    back = LowCmd.unpack(raw)
    assert back.mode_machine == 6 and back.motor_cmd[3].kp == 200.0
    assert back.motor_cmd[3].q == pytest.approx(0.3) and back.crc == cmd.crc
    words = np.frombuffer(raw, dtype="<u4")
    assert cmd.crc == mpeg2_bitwise(words[:-1].astype(">u4").tobytes())
    assert back.crc_ok()
    bad = bytearray(raw)
    bad[20] ^= 1
    assert not LowCmd.unpack(bytes(bad)).crc_ok()
    with pytest.raises(DbhlError, match="1004"):
        LowCmd.unpack(raw[:-1])


def test_lowstate_round_trip():
    st = LowState(mode_machine=6, tick=1234, quaternion=(0.9, 0.1, 0.0, 0.0),
                  gyroscope=(0.1, -0.2, 0.3), wireless_remote=make_remote(("A",), ly=0.5))
    st.motor_state[12] = MotorState(q=0.2, dq=-0.5)
    raw = st.pack()
    back = LowState.unpack(raw)
    assert back.tick == 1234 and back.mode_machine == 6 and back.crc == st.crc
    assert back.quaternion == pytest.approx((0.9, 0.1, 0.0, 0.0))
    assert back.motor_state[12].q == pytest.approx(0.2)
    assert parse_remote(back.wireless_remote).buttons == {"A"}
    assert back.crc_ok() and back.pack() == raw


def test_lowstate_crc_covers_every_field():
    """A robot fills fields dbhl never reads (temperatures, voltages, version): the CRC check
    must cover them, so they round-trip and a change in one breaks the CRC."""
    st = LowState(tick=7, version=(3, 1), imu_temperature=41, reserve=(1, 2, 3, 4))
    st.motor_state[0] = MotorState(q=0.1, temperature=(35, 40), vol=48.5, sensor=(9, 10),
                                   motorstate=2, reserve=(5, 6, 7, 8))
    raw = st.pack()
    words = np.frombuffer(raw, dtype="<u4")
    assert st.crc == mpeg2_bitwise(words[:-1].astype(">u4").tobytes())
    back = LowState.unpack(raw)
    assert back.motor_state[0].temperature == (35, 40) and back.version == (3, 1)
    assert back.motor_state[0].vol == pytest.approx(48.5) and back.reserve == (1, 2, 3, 4)
    assert back.crc_ok()
    back.motor_state[0].temperature = (36, 40)
    assert not back.crc_ok()


def test_remote_buttons_and_sticks():
    raw = make_remote(("start", "select"), lx=0.25, ly=-0.5, rx=1.0, ry=0.0)
    assert struct.unpack_from("<H", raw, 2)[0] == (1 << 2) | (1 << 3)
    r = parse_remote(raw)
    assert r.buttons == {"start", "select"}
    assert r.velocity_command() == pytest.approx((-0.5, -0.25, -1.0))
    with pytest.raises(DbhlError, match="unknown buttons"):
        make_remote(("Z",))

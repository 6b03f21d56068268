"""The Inspire RH56 drivers against fakes that speak the real protocols.

Serial: a fake hand on a pseudo-terminal, so the driver's pyserial code runs unchanged.
Modbus: a pymodbus TCP server on 127.0.0.1.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from real.fakes.inspire import FakeInspireModbusServer, FakeInspireSerialHand
from real.inspire import (
    ANGLE_ACT,
    ANGLE_SET,
    CLEAR_ERROR,
    ERROR,
    FORCE_ACT,
    FORCE_SET,
    REPLY_HEADER,
    REQUEST_HEADER,
    SPEED_SET,
    STATUS,
    TEMPERATURE,
    FrameParser,
    InspireModbusConfig,
    InspireModbusHand,
    InspireSerialConfig,
    InspireSerialHand,
    checksum,
    decode_frame,
    encode_read,
    encode_reply,
    encode_write,
)
from real.interfaces import ConnectionLost, DriverTimeout, ProtocolError

# --- frames ---------------------------------------------------------------------------------------


def test_read_frame_layout_and_checksum():
    frame = encode_read(1, ANGLE_ACT.address, 12)
    # EB 90 | id len cmd addrL addrH n | sum ; 1546 = 0x060A
    assert frame.hex(" ") == "eb 90 01 04 11 0a 06 0c 32"
    assert frame[-1] == (0x01 + 0x04 + 0x11 + 0x0A + 0x06 + 0x0C) & 0xFF


def test_write_frame_layout():
    data = b"".join(v.to_bytes(2, "little") for v in (1000, 0, 500, 500, 500, 500))
    frame = encode_write(1, ANGLE_SET.address, data)
    assert frame[:2] == REQUEST_HEADER
    assert frame[3] == len(data) + 3 and frame[4] == 0x12
    assert frame[5] | (frame[6] << 8) == 1486
    assert frame[-1] == checksum(frame[2:-1])


def test_decode_rejects_bad_checksum_clearly():
    reply = bytearray(encode_reply(1, 0x11, 1546, bytes(12)))
    reply[-1] ^= 0x55
    with pytest.raises(ProtocolError, match="checksum mismatch"):
        decode_frame(bytes(reply))


@settings(max_examples=60, deadline=None)
@given(hand_id=st.integers(0, 254), address=st.integers(0, 0xFFFF),
       data=st.binary(min_size=1, max_size=40), garbage=st.binary(max_size=20))
def test_parser_round_trips_frames_after_garbage(hand_id, address, data, garbage):
    frame = encode_write(hand_id, address, data)
    parser = FrameParser(REQUEST_HEADER)
    garbage = garbage.replace(b"\xeb", b"\x00")  # garbage without a header start
    items = []
    for i in range(0, len(garbage + frame), 7):  # arbitrary chunking of the stream
        items += parser.feed((garbage + frame)[i:i + 7])
    assert len(items) == 1
    got = items[0]
    assert (got.hand_id, got.cmd, got.address, got.data) == (hand_id, 0x12, address, data)


# --- serial, over a pseudo-terminal ---------------------------------------------------------------


@pytest.fixture
def serial_hand():
    with FakeInspireSerialHand(hand_id=1) as fake:
        hand = InspireSerialHand(InspireSerialConfig(fake.port, hand_id=1, timeout=0.1))
        with hand:
            yield hand, fake


def test_serial_round_trips_every_command(serial_hand):
    hand, fake = serial_hand
    model = fake.model
    hand.set_angles([0, 100, 200, 300, 400, 1000])
    assert model.get(ANGLE_SET) == [0, 100, 200, 300, 400, 1000]
    assert hand.angles().tolist() == [0, 100, 200, 300, 400, 1000]
    assert hand.angle_targets().tolist() == [0, 100, 200, 300, 400, 1000]
    hand.set_forces([10, 20, 30, 40, 50, 60])
    assert model.get(FORCE_SET) == [10, 20, 30, 40, 50, 60]
    hand.set_speeds([900, 800, 700, 600, 500, 400])
    assert hand.speeds().tolist() == [900, 800, 700, 600, 500, 400]
    model.set_forces_measured([-3, 0, 5, 120, 7, 1])  # measured force can be negative (int16)
    assert hand.forces().tolist() == [-3, 0, 5, 120, 7, 1]
    assert hand.temperatures().tolist() == [30] * 6
    model.inject_error(3, 4)
    assert hand.errors().tolist() == [0, 0, 0, 4, 0, 0]
    assert hand.status()[3] != 0
    hand.clear_errors()
    assert hand.errors().tolist() == [0] * 6
    np.testing.assert_allclose(hand.normalized_angles(), [0, 0.1, 0.2, 0.3, 0.4, 1.0])
    # -1 leaves an actuator where it is
    hand.set_angles([-1, -1, -1, -1, -1, 500])
    assert model.get(ANGLE_SET) == [0, 100, 200, 300, 400, 500]
    sent = [(c.cmd, c.register) for c in model.log]
    for expected in [("write", "angle_set"), ("read", "angle_act"), ("read", "angle_set"),
                     ("write", "force_set"), ("write", "speed_set"), ("read", "speed_set"),
                     ("read", "force_act"), ("read", "temperature"), ("read", "error"),
                     ("read", "status"), ("write", "clear_error")]:
        assert expected in sent
    assert model.rejected == []


def test_corrupt_reply_raises_clearly_and_nothing_moves(serial_hand):
    hand, fake = serial_hand
    hand.set_angles([500] * 6)
    writes_before = fake.model.angle_writes
    fake.corrupt_next_reply()
    with pytest.raises(ProtocolError, match="checksum mismatch.*discarded"):
        hand.angles()
    assert fake.model.angle_writes == writes_before
    assert fake.model.get(ANGLE_SET) == [500] * 6
    assert hand.angles().tolist() == [500] * 6  # the link resynchronizes


def test_corrupt_request_is_ignored_by_the_hand_no_motion(serial_hand):
    hand, fake = serial_hand
    fake.corrupt_next_request()
    with pytest.raises(DriverTimeout, match="no reply to write angle_set"):
        hand.set_angles([0] * 6)
    assert fake.model.get(ANGLE_SET) == [1000] * 6
    assert fake.model.angle_writes == 0
    assert any("checksum mismatch" in r for r in fake.model.rejected)


def test_dropped_reply_times_out(serial_hand):
    hand, fake = serial_hand
    fake.drop_next_reply()
    with pytest.raises(DriverTimeout, match="within 0.1 s"):
        hand.errors()
    assert hand.errors().tolist() == [0] * 6


def test_out_of_range_values_are_refused_before_sending(serial_hand):
    hand, fake = serial_hand
    for bad in ([1001] * 6, [-5] * 6, [float("nan")] * 6, [0] * 5):
        with pytest.raises(ValueError):
            hand.set_angles(bad)
    assert fake.model.log == []


def test_wrong_hand_id_gets_no_answer():
    with FakeInspireSerialHand(hand_id=2) as fake:
        with InspireSerialHand(InspireSerialConfig(fake.port, hand_id=1, timeout=0.05)) as hand:
            with pytest.raises(DriverTimeout, match="hand id"):
                hand.angles()


def test_missing_port_is_a_connection_error():
    with pytest.raises(ConnectionLost, match="/dev/ttyNOPE"):
        InspireSerialHand(InspireSerialConfig("/dev/ttyNOPE")).connect()


# --- Modbus TCP against a pymodbus server on loopback ---------------------------------------------


@pytest.fixture(scope="module")
def modbus_server():
    with FakeInspireModbusServer() as server:
        yield server


def test_modbus_round_trips_every_command(modbus_server):
    model = modbus_server.model
    with InspireModbusHand(InspireModbusConfig("127.0.0.1", port=modbus_server.port)) as hand:
        hand.set_angles([0, 100, 200, 300, 400, 1000])
        assert model.get(ANGLE_SET) == [0, 100, 200, 300, 400, 1000]
        assert hand.angles().tolist() == [0, 100, 200, 300, 400, 1000]
        hand.set_forces([10, 20, 30, 40, 50, 60])
        assert model.get(FORCE_SET) == [10, 20, 30, 40, 50, 60]
        hand.set_speeds([900, 800, 700, 600, 500, 400])
        assert model.get(SPEED_SET) == [900, 800, 700, 600, 500, 400]
        assert hand.speeds().tolist() == [900, 800, 700, 600, 500, 400]
        model.set_forces_measured([-3, 0, 5, 120, 7, 1])
        assert hand.forces().tolist() == [-3, 0, 5, 120, 7, 1]
        assert hand.temperatures().tolist() == [30] * 6
        model.inject_error(4, 9)
        assert hand.errors().tolist() == [0, 0, 0, 0, 9, 0]
        assert hand.status()[4] != 0
        hand.clear_errors()
        assert hand.errors().tolist() == [0] * 6
        assert hand.status().tolist() == [0] * 6
    links = {c.link for c in model.log}
    assert links == {"modbus"}
    regs = {(c.cmd, c.register) for c in model.log}
    assert {("write", "angle_set"), ("write", "force_set"), ("write", "speed_set"),
            ("write", "clear_error"), ("read", "angle_act"), ("read", "force_act"),
            ("read", "error"), ("read", "status"), ("read", "temperature")} <= regs


def test_modbus_refused_address_is_a_protocol_error(modbus_server):
    from real.inspire import Register

    with InspireModbusHand(InspireModbusConfig("127.0.0.1", port=modbus_server.port)) as hand:
        with pytest.raises(ProtocolError, match="refused"):
            hand.read_register(Register("nowhere", 1200, "int16"))
        assert hand.angles().shape == (6,)  # the link is still usable


def test_modbus_unreachable_hand_is_a_connection_error():
    from real.fakes.inspire import _free_port

    port = _free_port("127.0.0.1")
    with pytest.raises(ConnectionLost, match=f"127.0.0.1:{port}"):
        InspireModbusHand(InspireModbusConfig("127.0.0.1", port=port, timeout=0.2)).connect()


def test_register_map_matches_the_platform_notes():
    assert [r.address for r in (ANGLE_SET, FORCE_SET, SPEED_SET, ANGLE_ACT, FORCE_ACT, ERROR,
                                STATUS, TEMPERATURE, CLEAR_ERROR)] == [
        1486, 1498, 1522, 1546, 1582, 1606, 1612, 1618, 1004]
    assert REPLY_HEADER == b"\x90\xeb"

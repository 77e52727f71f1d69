"""Boundary 6: MAVLink datagrams into the simulated vehicle (SimVehicle.feed, the same
path as its UDP datagram handler).

Contract: random bytes, truncated frames and well-framed messages with random payloads
(every message id of the common dialect, a correct CRC, any field values: NaN, inf,
huge, negative, unknown commands and modes) never raise out of the parser, never make
a handler fail (an exception caught by the vehicle's last line of defence is a bug
too: it is logged as "error handling"), and leave the vehicle's state finite.
"""

from __future__ import annotations

import logging
import math
import struct

from hypothesis import given
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as M
from pymavlink.generator.mavcrc import x25crc

from t3p_mission.clock import SimClock
from t3p_mission.simvehicle import SimVehicle, VehicleConfig
from tests.fuzz._fuzz import count, floats_any, fuzz

B = "mavlink"
IDS = sorted(M.mavlink_map)
#: the messages the vehicle acts on: weighted up so most frames reach a handler
HANDLED = [M.MAVLINK_MSG_ID_COMMAND_LONG, M.MAVLINK_MSG_ID_COMMAND_INT,
           M.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED, M.MAVLINK_MSG_ID_PARAM_REQUEST_READ,
           M.MAVLINK_MSG_ID_PARAM_REQUEST_LIST, M.MAVLINK_MSG_ID_PARAM_SET,
           M.MAVLINK_MSG_ID_HEARTBEAT, M.MAVLINK_MSG_ID_SET_MODE]


def frame(msgid: int, payload: bytes, seq: int = 0, sysid: int = 245, compid: int = 190) -> bytes:
    """A MAVLink 2 frame with a correct CRC around any payload."""
    cls = M.mavlink_map[msgid]
    hdr = struct.pack("<BBBBBBBHB", 0xFD, len(payload), 0, 0, seq & 0xFF, sysid, compid,
                      msgid & 0xFFFF, msgid >> 16)
    crc = x25crc(hdr[1:] + payload)
    crc.accumulate(struct.pack("B", cls.crc_extra))
    return hdr + payload + struct.pack("<H", crc.crc)


def _f32(x: float) -> bytes:
    try:
        return struct.pack("<f", x)
    except OverflowError:
        return struct.pack("<f", math.copysign(math.inf, x))


@st.composite
def payloads(draw, msgid: int) -> bytes:
    cls = M.mavlink_map[msgid]
    size = cls.unpacker.size
    how = draw(st.sampled_from(["random", "floats", "short", "zero"]))
    if how == "random":
        return draw(st.binary(min_size=size, max_size=size))
    if how == "short":      # MAVLink 2 drops trailing zeros: a short payload is legal
        return draw(st.binary(max_size=max(size - 1, 0)))
    if how == "zero":
        return b"\x00" * size
    # every 4 bytes a float, often a nasty one (commands and setpoints are floats)
    out = b"".join(_f32(draw(floats_any())) for _ in range(size // 4))
    return out + draw(st.binary(min_size=size % 4, max_size=size % 4))


@st.composite
def datagrams(draw) -> bytes:
    kind = draw(st.sampled_from(["frame", "frame", "frame", "bytes", "cut", "many"]))
    if kind == "bytes":
        return draw(st.binary(max_size=300))
    msgid = draw(st.one_of(st.sampled_from(HANDLED), st.sampled_from(IDS)))
    sysid = draw(st.sampled_from([245, 1, 0, 255]))
    f = frame(msgid, draw(payloads(msgid)), draw(st.integers(0, 255)), sysid)
    if kind == "cut":
        return f[:draw(st.integers(0, len(f)))]
    if kind == "many":
        return f + draw(st.binary(max_size=20)) + f
    return f


def _new_handler_errors(records) -> list[str]:
    out = []
    for r in records:
        if "error handling" not in r.getMessage():
            continue
        exc = r.exc_info[1] if r.exc_info else None
        out.append(f"{r.getMessage()}: {exc!r}")
    return out


def _vehicle() -> tuple[SimVehicle, SimClock]:
    clock = SimClock()
    v = SimVehicle(VehicleConfig(port=14540, takeoff_alt_m=5.0), clock=clock)
    v.tap = lambda buf: None
    return v, clock


def _state_finite(v: SimVehicle) -> bool:
    s = v.true_state()
    return all(math.isfinite(getattr(s, f)) for f in s.__slots__
               if isinstance(getattr(s, f), float))


@fuzz(60)
@given(grams=st.lists(datagrams(), min_size=1, max_size=30), airborne=st.booleans())
def test_vehicle_survives_any_datagram(grams, airborne, caplog) -> None:
    count(B)
    caplog.set_level(logging.ERROR, logger="t3p_mission.simvehicle")
    v, clock = _vehicle()
    mav = M.MAVLink(None, srcSystem=245, srcComponent=190)
    if airborne:
        v.feed(mav.command_long_encode(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1,
                                       0, 0, 0, 0, 0, 0).pack(mav))
        v.feed(mav.command_long_encode(1, 1, M.MAV_CMD_NAV_TAKEOFF, 0, *[math.nan] * 7).pack(mav))
        for _ in range(100):
            clock.advance(0.05)
            v.step()
    for g in grams:
        v.feed(g)          # must not raise
        clock.advance(0.02)
        v.step()
        assert _state_finite(v), v.true_state()
    for _ in range(20):    # and it keeps flying
        clock.advance(0.05)
        v.step()
    assert _state_finite(v), v.true_state()
    errors = _new_handler_errors(caplog.records)
    assert not errors, "a handler raised: " + "; ".join(errors)


@fuzz(40)
@given(cmd=st.one_of(st.integers(0, 65535), st.sampled_from(
    [M.MAV_CMD_COMPONENT_ARM_DISARM, M.MAV_CMD_NAV_TAKEOFF, M.MAV_CMD_NAV_LAND,
     M.MAV_CMD_DO_SET_MODE, M.MAV_CMD_NAV_RETURN_TO_LAUNCH, M.MAV_CMD_REQUEST_MESSAGE,
     M.MAV_CMD_SET_MESSAGE_INTERVAL])),
       params=st.lists(floats_any().map(lambda x: struct.unpack("<f", _f32(x))[0]),
                       min_size=7, max_size=7))
def test_commands_with_any_parameters(cmd, params, caplog) -> None:
    """A COMMAND_LONG with any id and any float parameters is acknowledged (or ignored)
    and never breaks the vehicle."""
    count(B)
    caplog.set_level(logging.ERROR, logger="t3p_mission.simvehicle")
    v, clock = _vehicle()
    acks = []
    rx = M.MAVLink(None)
    rx.robust_parsing = True
    v.tap = lambda buf: acks.extend(m for m in (rx.parse_buffer(buf) or [])
                                    if m.get_type() == "COMMAND_ACK")
    mav = M.MAVLink(None, srcSystem=245, srcComponent=190)
    v.feed(mav.command_long_encode(1, 1, cmd, 0, *params).pack(mav))
    for _ in range(20):
        clock.advance(0.05)
        v.step()
    assert _state_finite(v)
    errors = _new_handler_errors(caplog.records)
    assert not errors, "a handler raised: " + "; ".join(errors)
    if not any("error handling" in r.getMessage() for r in caplog.records):
        assert any(a.command == cmd for a in acks), f"command {cmd} not acknowledged"

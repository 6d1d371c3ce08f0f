"""The protocol's numbers: versions, capability bits, flags, message types, error codes,
faults and states (docs/rig-protocol.md). ``twin.rig.protocol.codec`` re-exports them all."""

from __future__ import annotations

import enum

PROTOCOL_VERSION = 3  # the newest this host speaks; it also talks to v1 and v2 boards
PROTOCOL_VERSIONS = (1, 2, 3)
CAP_SMC, CAP_PID = 0x01, 0x02  # CAPS v2 capability bits: controller on board
CAP_SMC_OPTIONS = 0x04  # CAPS v2 (firmware 0.2): the 140-byte SMC image with the reference model
CAP_TRACK = 0x08  # CAPS v2: the tracking SMC's feedback (KIND_TRACK, the 12-byte CTRL_REF)
CAP_REF_STEP = 0x10  # CAPS v2: CTRL_START flag CTRL_REF_STEP (CTRL_REF by step, a ring of 4)
# CTRL_START flags; CTRL_REF_STEP: CTRL_REF leads with the step it is for, CTRL_STATUS 34 bytes
CTRL_OPPOSITE, CTRL_FEED_PRESSURE, CTRL_REF_STEP = 0x01, 0x02, 0x04
REF_SLOTS = 4  # CTRL_REFs a CAP_REF_STEP board holds ahead of its step
KIND_SMC, KIND_PID, KIND_TRACK = 1, 2, 3
N_CHAMBERS = 6
PRESSURE_ABSENT = -32768  # int16 marker: chamber has no pressure sensor
AGE_NONE = 0xFFFF  # sample_age_ms when no sensor sample was ever received


class MsgType(enum.IntEnum):
    HELLO = 0x01
    PING = 0x02
    ARM = 0x03
    DISARM = 0x04
    SET_VALVES = 0x05
    SET_PRESSURES = 0x06
    EXHAUST_ALL = 0x07
    CTRL_PARAMS = 0x08
    CTRL_START = 0x09
    CTRL_REF = 0x0A
    CAPS = 0x81
    PONG = 0x82
    ACK = 0x83
    TELEMETRY = 0x84
    CTRL_STATUS = 0x85
    ERROR = 0x8F


class ErrorCode(enum.IntEnum):
    UNKNOWN_TYPE = 1
    BAD_LENGTH = 2
    BAD_VALUE = 3
    NOT_ARMED = 4
    FAULT_LATCHED = 5
    NO_PRESSURE_SENSOR = 6
    SETPOINT_OUT_OF_RANGE = 7
    SENSOR_LINK_DOWN = 8
    LIMIT_ACTIVE = 9
    CTRL_ACTIVE = 10
    CTRL_PARAMS_INVALID = 11
    CTRL_NOT_RUNNING = 12


ERROR_TEXT = {
    ErrorCode.UNKNOWN_TYPE: "unknown message type",
    ErrorCode.BAD_LENGTH: "wrong body length",
    ErrorCode.BAD_VALUE: "valve state outside 1..3",
    ErrorCode.NOT_ARMED: "not armed",
    ErrorCode.FAULT_LATCHED: "fault latched; re-arm first",
    ErrorCode.NO_PRESSURE_SENSOR: "pressure setpoint for a chamber without a pressure sensor",
    ErrorCode.SETPOINT_OUT_OF_RANGE: "pressure setpoint outside 0..max_pressure",
    ErrorCode.SENSOR_LINK_DOWN: "orientation sensor link down; arming refused",
    ErrorCode.LIMIT_ACTIVE: "angle or pressure above its limit; arming refused",
    ErrorCode.CTRL_ACTIVE: "parameter upload while the on-board controller runs",
    ErrorCode.CTRL_PARAMS_INVALID: "controller parameter image refused (length, CRC or value)",
    ErrorCode.CTRL_NOT_RUNNING: "reference sent while the on-board controller does not run",
}


class Fault(enum.IntFlag):
    WATCHDOG = 0x01
    PRESSURE_LIMIT = 0x02
    ANGLE_LIMIT = 0x04
    SENSOR_LINK = 0x08


FAULT_TEXT = {
    Fault.WATCHDOG: "watchdog (no valid host command in time)",
    Fault.PRESSURE_LIMIT: "pressure limit exceeded",
    Fault.ANGLE_LIMIT: "angle limit exceeded",
    Fault.SENSOR_LINK: "orientation sensor link lost",
}


def describe_faults(bits: int) -> str:
    names = [txt for f, txt in FAULT_TEXT.items() if bits & f]
    return ", ".join(names) if names else "none"


class RigState(enum.IntEnum):
    DISARMED = 0
    ARMED = 1
    FAULT = 2

"""The unitree_hg IDL types as CycloneDDS Python structs (the type names and field order the
robot's firmware and unitree_sdk2 use) and their conversion to and from the numpy records of
`protocol`, where the CRC is computed. Importing this module loads CycloneDDS. No
``from __future__ import annotations``: CycloneDDS reads the evaluated field types."""

from dataclasses import dataclass

import numpy as np

from ams.bridge import dds, protocol

dds.load()

from cyclonedds.idl import IdlStruct  # noqa: E402
from cyclonedds.idl import annotations as annotate  # noqa: E402
from cyclonedds.idl import types as t  # noqa: E402

N = protocol.NUM_MOTORS


@dataclass
@annotate.final
@annotate.autoid("sequential")
class MotorCmd_(IdlStruct, typename="unitree_hg.msg.dds_.MotorCmd_"):
    mode: t.uint8
    q: t.float32
    dq: t.float32
    tau: t.float32
    kp: t.float32
    kd: t.float32
    reserve: t.uint32


@dataclass
@annotate.final
@annotate.autoid("sequential")
class LowCmd_(IdlStruct, typename="unitree_hg.msg.dds_.LowCmd_"):
    mode_pr: t.uint8
    mode_machine: t.uint8
    motor_cmd: t.array[MotorCmd_, N]
    reserve: t.array[t.uint32, 4]
    crc: t.uint32


@dataclass
@annotate.final
@annotate.autoid("sequential")
class IMUState_(IdlStruct, typename="unitree_hg.msg.dds_.IMUState_"):
    quaternion: t.array[t.float32, 4]
    gyroscope: t.array[t.float32, 3]
    accelerometer: t.array[t.float32, 3]
    rpy: t.array[t.float32, 3]
    temperature: t.int16


@dataclass
@annotate.final
@annotate.autoid("sequential")
class MotorState_(IdlStruct, typename="unitree_hg.msg.dds_.MotorState_"):
    mode: t.uint8
    q: t.float32
    dq: t.float32
    ddq: t.float32
    tau_est: t.float32
    temperature: t.array[t.int16, 2]
    vol: t.float32
    sensor: t.array[t.uint32, 2]
    motorstate: t.uint32
    reserve: t.array[t.uint32, 4]


@dataclass
@annotate.final
@annotate.autoid("sequential")
class LowState_(IdlStruct, typename="unitree_hg.msg.dds_.LowState_"):
    version: t.array[t.uint32, 2]
    mode_pr: t.uint8
    mode_machine: t.uint8
    tick: t.uint32
    imu_state: IMUState_
    motor_state: t.array[MotorState_, N]
    wireless_remote: t.array[t.uint8, 40]
    reserve: t.array[t.uint32, 4]
    crc: t.uint32


def _value(field: np.ndarray):
    return field.tolist()


def cmd_to_message(rec: np.ndarray) -> "LowCmd_":
    m = rec["motor_cmd"]
    motors = [MotorCmd_(int(a), float(b), float(c), float(d), float(e), float(f), int(g))
              for a, b, c, d, e, f, g in zip(m["mode"], m["q"], m["dq"], m["tau"], m["kp"],
                                             m["kd"], m["reserve"], strict=True)]
    return LowCmd_(int(rec["mode_pr"]), int(rec["mode_machine"]), motors,
                   _value(rec["reserve"]), int(rec["crc"]))


def cmd_from_message(msg: LowCmd_) -> np.ndarray:
    rec = np.zeros((), protocol.LOW_CMD)
    rec["mode_pr"], rec["mode_machine"] = msg.mode_pr, msg.mode_machine
    rec["motor_cmd"] = [(c.mode, (0, 0, 0), c.q, c.dq, c.tau, c.kp, c.kd, c.reserve)
                        for c in msg.motor_cmd]
    rec["reserve"], rec["crc"] = msg.reserve, msg.crc
    return rec


def state_to_message(rec: np.ndarray) -> LowState_:
    i = rec["imu_state"]
    imu = IMUState_(_value(i["quaternion"]), _value(i["gyroscope"]),
                    _value(i["accelerometer"]), _value(i["rpy"]), int(i["temperature"]))
    motors = [MotorState_(int(s["mode"]), float(s["q"]), float(s["dq"]), float(s["ddq"]),
                          float(s["tau_est"]), _value(s["temperature"]), float(s["vol"]),
                          _value(s["sensor"]), int(s["motorstate"]), _value(s["reserve"]))
              for s in rec["motor_state"]]
    return LowState_(_value(rec["version"]), int(rec["mode_pr"]), int(rec["mode_machine"]),
                     int(rec["tick"]), imu, motors, _value(rec["wireless_remote"]),
                     _value(rec["reserve"]), int(rec["crc"]))


def state_from_message(msg: LowState_) -> np.ndarray:
    rec = np.zeros((), protocol.LOW_STATE)
    rec["version"], rec["mode_pr"], rec["mode_machine"] = msg.version, msg.mode_pr, \
        msg.mode_machine
    rec["tick"] = msg.tick
    i = msg.imu_state
    rec["imu_state"] = (i.quaternion, i.gyroscope, i.accelerometer, i.rpy, i.temperature,
                        (0, 0))
    rec["motor_state"] = [(s.mode, (0, 0, 0), s.q, s.dq, s.ddq, s.tau_est, s.temperature,
                           s.vol, s.sensor, s.motorstate, s.reserve) for s in msg.motor_state]
    remote = msg.wireless_remote  # CycloneDDS hands uint8 arrays back as bytes
    rec["wireless_remote"] = np.frombuffer(remote, np.uint8) if isinstance(remote, bytes) \
        else remote
    rec["reserve"], rec["crc"] = msg.reserve, msg.crc
    return rec


class Link:
    """One DDS participant on a domain and interface, with a writer and a reader."""

    def __init__(self, domain: int, interface: str, write_topic: str, write_type: type,
                 read_topic: str, read_type: type):
        from cyclonedds.core import (
            InstanceState,
            Policy,
            Qos,
            ReadCondition,
            SampleState,
            ViewState,
            WaitSet,
        )
        from cyclonedds.domain import Domain, DomainParticipant
        from cyclonedds.pub import DataWriter
        from cyclonedds.sub import DataReader
        from cyclonedds.topic import Topic

        self.domain = Domain(domain, dds.loopback_config(interface))
        self.participant = DomainParticipant(domain)
        # Best effort: a late command or state is worth nothing. The reader keeps what
        # arrived between two takes (the controller takes states as they arrive, but a
        # busy period can leave several) so that each is CRC-checked and counted; the
        # newest valid one is used.
        self.writer = DataWriter(self.participant, Topic(self.participant, write_topic,
                                                         write_type),
                                 qos=Qos(Policy.Reliability.BestEffort,
                                         Policy.History.KeepLast(1)))
        self.reader = DataReader(self.participant, Topic(self.participant, read_topic,
                                                         read_type),
                                 qos=Qos(Policy.Reliability.BestEffort,
                                         Policy.History.KeepLast(64)))
        # wait() wakes when a sample is there to take.
        self.waitset = WaitSet(self.participant)
        self.waitset.attach(ReadCondition(self.reader, SampleState.Any | ViewState.Any
                                          | InstanceState.Any))

    def wait(self, seconds: float) -> None:
        """Block until a sample is ready to take or ``seconds`` have passed."""
        if seconds > 0:
            self.waitset.wait(int(seconds * 1e9))

    def write(self, message) -> None:
        self.writer.write(message)

    def take(self) -> list:
        """Every sample that arrived since the last call (oldest first); the notices of a
        peer that went away (CycloneDDS's InvalidSample) are not samples."""
        from cyclonedds.internal import InvalidSample

        return [s for s in self.reader.take(N=64) if not isinstance(s, InvalidSample)]

"""The G1's low-level messages (``unitree_hg`` LowCmd_/LowState_) as C memory layouts, their
CRC and the motor-index maps; no DDS here, so the checks run without the bridge's extra.

The robot checks a CRC-32/MPEG-2 (poly 0x04C11DB7, init 0xFFFFFFFF, MSB first, no final
xor) over the little-endian 32-bit words of the message as C lays it out, the crc word
left out. The structured dtypes below are that layout, padding included.
"""

from __future__ import annotations

import zlib

import numpy as np

NUM_MOTORS = 35  # slots in every unitree_hg message, whatever the variant uses
LOWSTATE_TOPIC = "rt/lowstate"
LOWCMD_TOPIC = "rt/lowcmd"
DEFAULT_DOMAIN = 1  # Unitree's MuJoCo simulator's domain; the real robot uses 0
MODE_ENABLE = 1  # MotorCmd_.mode: 1 enables the motor (PMSM servo), 0 disables it

# Padding is written out as zero-filled fields, so every byte of a record is defined and a
# copy keeps its CRC (numpy's implicit padding bytes are not copied).
MOTOR_CMD = np.dtype([("mode", "u1"), ("_pad", "u1", (3,)), ("q", "<f4"), ("dq", "<f4"),
                      ("tau", "<f4"), ("kp", "<f4"), ("kd", "<f4"), ("reserve", "<u4")])
LOW_CMD = np.dtype([("mode_pr", "u1"), ("mode_machine", "u1"), ("_pad", "u1", (2,)),
                    ("motor_cmd", MOTOR_CMD, (NUM_MOTORS,)), ("reserve", "<u4", (4,)),
                    ("crc", "<u4")])
IMU_STATE = np.dtype([("quaternion", "<f4", (4,)), ("gyroscope", "<f4", (3,)),
                      ("accelerometer", "<f4", (3,)), ("rpy", "<f4", (3,)),
                      ("temperature", "<i2"), ("_pad", "u1", (2,))])
MOTOR_STATE = np.dtype([("mode", "u1"), ("_pad", "u1", (3,)), ("q", "<f4"), ("dq", "<f4"),
                        ("ddq", "<f4"), ("tau_est", "<f4"), ("temperature", "<i2", (2,)),
                        ("vol", "<f4"), ("sensor", "<u4", (2,)), ("motorstate", "<u4"),
                        ("reserve", "<u4", (4,))])
LOW_STATE = np.dtype([("version", "<u4", (2,)), ("mode_pr", "u1"), ("mode_machine", "u1"),
                      ("_pad", "u1", (2,)), ("tick", "<u4"), ("imu_state", IMU_STATE),
                      ("motor_state", MOTOR_STATE, (NUM_MOTORS,)),
                      ("wireless_remote", "u1", (40,)), ("reserve", "<u4", (4,)),
                      ("crc", "<u4")])

# The real G1's motor order (29-DoF layout). The 23-DoF robot leaves waist roll/pitch and
# the wrist pitch/yaw slots unused; Unitree's MuJoCo model of it numbers its 23 motors
# contiguously instead ("contiguous").
G1_MOTOR_ORDER = (
    "left_hip_pitch_joint", "left_hip_roll_joint", "left_hip_yaw_joint", "left_knee_joint",
    "left_ankle_pitch_joint", "left_ankle_roll_joint",
    "right_hip_pitch_joint", "right_hip_roll_joint", "right_hip_yaw_joint", "right_knee_joint",
    "right_ankle_pitch_joint", "right_ankle_roll_joint",
    "waist_yaw_joint", "waist_roll_joint", "waist_pitch_joint",
    "left_shoulder_pitch_joint", "left_shoulder_roll_joint", "left_shoulder_yaw_joint",
    "left_elbow_joint", "left_wrist_roll_joint", "left_wrist_pitch_joint",
    "left_wrist_yaw_joint",
    "right_shoulder_pitch_joint", "right_shoulder_roll_joint", "right_shoulder_yaw_joint",
    "right_elbow_joint", "right_wrist_roll_joint", "right_wrist_pitch_joint",
    "right_wrist_yaw_joint",
)
MOTOR_MAPS = ("g1-29", "contiguous")
DEFAULT_MOTOR_MAP = "g1-29"  # the real robot's

_REVERSED_BITS = np.array([int(f"{i:08b}"[::-1], 2) for i in range(256)], dtype=np.uint8)


def crc32_mpeg2(data: bytes) -> int:
    """CRC-32/MPEG-2 of ``data``, via zlib's reflected CRC-32 on bit-reversed bytes (the same
    polynomial and init; reflecting input and output turns one into the other)."""
    reflected = zlib.crc32(_REVERSED_BITS[np.frombuffer(data, np.uint8)].tobytes())
    return int(f"{reflected ^ 0xFFFFFFFF:032b}"[::-1], 2)


def message_crc(record: np.ndarray) -> int:
    """The CRC the robot expects of one LOW_CMD / LOW_STATE record (its crc word left out).

    The robot feeds each little-endian 32-bit word to the CRC most significant bit first,
    which is the CRC of the words written big-endian."""
    words = np.frombuffer(record.tobytes(), dtype="<u4")[:-1]
    return crc32_mpeg2(words.astype(">u4").tobytes())


def seal(record: np.ndarray) -> np.ndarray:
    """Write the record's crc field; returns the record."""
    record["crc"] = message_crc(record)
    return record


def crc_ok(record: np.ndarray) -> bool:
    return int(record["crc"]) == message_crc(record)


def motor_indices(joint_names: list[str], motor_map: str) -> np.ndarray:
    """The message slot of each joint, in the policy's joint order."""
    from ams.errors import AmsError

    if motor_map == "contiguous":
        return np.arange(len(joint_names))
    if motor_map != "g1-29":
        raise AmsError(f"motor map must be one of {', '.join(MOTOR_MAPS)}, got {motor_map!r}")
    unknown = [j for j in joint_names if j not in G1_MOTOR_ORDER]
    if unknown:
        raise AmsError(f"joints {', '.join(unknown)} have no motor on the G1")
    return np.array([G1_MOTOR_ORDER.index(j) for j in joint_names])

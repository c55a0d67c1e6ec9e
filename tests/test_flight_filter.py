"""Retargeted flights become free falls: no frame with both feet up asks the floor for force."""

from __future__ import annotations

import numpy as np

from ams.retarget.balance_filter import feet_and_com
from ams.retarget.flight_filter import flight_filter
from ams.robot.dynamics import GRAVITY, unsupported_frames
from ams.robot.floor import floor_problems
from ams.robot.kinematics import forward_kinematics, qpos_batch

from .conftest import standing_clip

FLIGHT = slice(40, 60)  # 0.4 s with no foot down, 0.8 s of stance either side


def _slow_hop(robot):
    """The default pose whose root rises 4 cm and back over 0.4 s labelled airborne: a
    hop at ~2.5 m/s² of lift, where a free fall needs 9.81 — the scaled-human kind."""
    frames = 100
    phase = np.clip((np.arange(frames) - FLIGHT.start) / (FLIGHT.stop - FLIGHT.start), 0, 1)
    clip = standing_clip(robot, frames=frames, lift=0.04 * np.sin(np.pi * phase))
    contacts = np.ones((frames, 2), bool)
    contacts[FLIGHT] = False
    qpos = qpos_batch(robot, clip.root_pos, clip.root_quat, clip.joint_pos)
    return qpos, contacts, clip.fps


def test_a_slow_hop_becomes_a_free_fall_with_feet_held(g1_23) -> None:
    qpos, contacts, fps = _slow_hop(g1_23)
    assert unsupported_frames(g1_23, qpos, contacts, fps)[FLIGHT].sum() >= 15
    out, report = flight_filter(g1_23, qpos, contacts, fps)
    assert report.unsupported_before >= 15 and report.unsupported_after == 0
    assert not unsupported_frames(g1_23, out, contacts, fps).any()
    # The whole body's CoM falls at g through the flight, by finite differences.
    com = forward_kinematics(g1_23, out[:, :3], out[:, 3:7], out[:, g1_23.qpos_adr]).com
    acc = (com[2:] - 2 * com[1:-1] + com[:-2]) * fps**2
    inner = slice(FLIGHT.start, FLIGHT.stop - 1)  # rows whose three frames are all airborne
    np.testing.assert_allclose(acc[inner, 2], -GRAVITY, atol=0.5)
    np.testing.assert_allclose(acc[inner, :2], 0.0, atol=0.5)
    # Feet stay where they stood on every supported frame, and nothing enters the floor.
    before, _, _ = feet_and_com(g1_23, qpos)
    after, _, _ = feet_and_com(g1_23, out)
    stance = contacts.any(1)
    assert np.abs(after - before)[stance].max() < 0.005
    assert report.max_foot_error_m < 0.005 and report.max_shift_m > 0.02
    kin = forward_kinematics(g1_23, out[:, :3], out[:, 3:7], out[:, g1_23.qpos_adr])
    assert floor_problems(g1_23, kin.body_pos, kin.body_quat, contacts) == []
    # A free fall of 0.4 s rises g·T²/8 ≈ 0.2 m over its ends: the take-off comes from a
    # crouch the filter adds to the stance before it.
    assert out[FLIGHT, 2].max() - qpos[FLIGHT.start - 1, 2] > 0.1
    crouch = slice(FLIGHT.start - 10, FLIGHT.start)
    assert (out[crouch, 2] - qpos[crouch, 2]).min() < -0.05


def test_a_clip_without_flights_is_left_as_it_is(g1_23) -> None:
    qpos, contacts, fps = _slow_hop(g1_23)
    contacts[:] = True
    out, report = flight_filter(g1_23, qpos, contacts, fps)
    assert out is qpos and report.flight_frames == 0 and report.max_shift_m == 0.0

"""The retargeting's dynamics filter on real MoCap (CMU 01_03 from Debian's assimp test
models) and the real G1: the centre of pressure its inverse dynamics needs moves into the
soles, the feet stay put, and a motion that is already balanced is left as it is."""

from __future__ import annotations

import numpy as np
import pytest

from ams.assets import cmu_bvh
from ams.motion.clip import Clip
from ams.motion.validate import check_clip
from ams.retarget.balance_filter import LEG_JOINT_WORDS, REPORT_LEVEL_M, balance_filter
from ams.retarget.pipeline import Result, retarget_points
from ams.retarget.sources import read_bvh
from ams.robot import Robot
from ams.robot.dynamics import dynamic_report
from ams.robot.kinematics import qpos_batch
from ams.task.motions import standing_reference

# CMU 01_03's first 3.4 s: the subject shifts its weight from foot to foot and holds the
# right foot up (the milestone library's 01_03_part0).
WINDOW = slice(0, 410)


@pytest.fixture(scope="module")
def both(g1_23: Robot) -> tuple[Result, Result]:
    human = read_bvh(cmu_bvh("01_03"))
    points = human.keypoints()[WINDOW]
    raw = retarget_points("raw", human.origin, points, human.fps, g1_23, balance=False)
    filtered = retarget_points("filtered", human.origin, points, human.fps, g1_23)
    return raw, filtered


def _outside_share(robot: Robot, clip: Clip) -> float:
    """Share of frames whose required CoP is over REPORT_LEVEL_M (5 cm) outside the labelled
    soles, by the inverse dynamics the retargeting's balance rule reads (not the filter's
    own measure)."""
    return dynamic_report(robot, clip.root_pos, clip.root_quat, clip.joint_pos,
                          clip.contacts, clip.fps).share_beyond(REPORT_LEVEL_M)


def test_cop_moves_into_the_soles(both: tuple[Result, Result], g1_23: Robot) -> None:
    raw, filtered = both
    assert [len(c.root_pos) for c in raw.clips] == [len(c.root_pos) for c in filtered.clips]
    longest = max(range(len(raw.clips)), key=lambda k: len(raw.clips[k].root_pos))
    before = _outside_share(g1_23, raw.clips[longest])
    after = _outside_share(g1_23, filtered.clips[longest])
    assert before > 0.3, before  # retargeted as is, the G1 could not balance this
    assert after < before / 2, (before, after)
    report = filtered.summary()["balance_filter"][filtered.clips[longest].name]
    assert report["outside_5cm_after"] < report["outside_5cm_before"]


def test_only_the_pelvis_moves_and_the_feet_stay(both: tuple[Result, Result],
                                                 g1_23: Robot) -> None:
    raw, filtered = both
    feet = [g1_23.body_index(b) for b in g1_23.foot_bodies]
    for a, b in zip(raw.clips, filtered.clips, strict=True):
        assert not check_clip(b), check_clip(b)
        shift = np.linalg.norm(b.root_pos[:, :2] - a.root_pos[:, :2], axis=1)
        assert shift.max() <= 0.1 * np.sqrt(2) + 1e-9  # the filter's cap per axis
        np.testing.assert_allclose(b.root_pos[:, 2], a.root_pos[:, 2])
        np.testing.assert_allclose(b.root_quat, a.root_quat, atol=1e-12)
        arms = [i for i, n in enumerate(g1_23.joint_names)
                if not any(w in n for w in LEG_JOINT_WORDS)]
        np.testing.assert_allclose(b.joint_pos[:, arms], a.joint_pos[:, arms])
        # Stance feet hold their place on the floor (the ankle roll's soft range of
        # ±0.24 rad bounds how far the pelvis can move sideways over a planted foot).
        down = a.contacts
        slip = np.linalg.norm(b.body_pos_w[:, feet] - a.body_pos_w[:, feet], axis=-1)[down]
        assert np.median(slip) < 0.002 and slip.max() < 0.05, (np.median(slip), slip.max())


def test_a_balanced_motion_is_left_as_it_is(g1_23: Robot) -> None:
    clip = standing_reference(g1_23, seconds=2.0)
    qpos = qpos_batch(g1_23, clip.root_pos, clip.root_quat, clip.joint_pos)
    out, report = balance_filter(g1_23, qpos, np.ones((len(qpos), 2), dtype=bool), clip.fps)
    np.testing.assert_array_equal(out, qpos)
    assert report.outside_5cm_before == report.outside_5cm_after == 0.0
    assert report.max_shift_m == 0.0

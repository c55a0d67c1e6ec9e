import copy

import numpy as np
import pytest

from ams.motion.validate import check_clip

from .conftest import standing_clip


def _broken(clip, **changes):
    clip = copy.deepcopy(clip)
    for key, value in changes.items():
        setattr(clip, key, value(getattr(clip, key)) if callable(value) else value)
    return clip


@pytest.fixture(scope="module")
def clip(g1_23):
    return standing_clip(g1_23, frames=12)


def test_a_clip_made_by_our_fk_is_valid(clip):
    assert check_clip(clip) == []


@pytest.mark.parametrize("changes, phrase", [
    (dict(fps=0.0), "fps must be positive"),
    (dict(fps=float("nan")), "fps must be positive"),
    (dict(source="dream"), "source must be one of"),
    (dict(support_foot="middle"), "support_foot must be"),
    (dict(robot="h1"), "unknown robot 'h1'"),
    (dict(joint_names=lambda n: ["tail_joint", *n[1:]]), "unknown to g1_23dof: tail_joint"),
    (dict(joint_names=lambda n: n[::-1]), "not in g1_23dof's action order"),
    (dict(joint_pos=lambda a: a[:, :5]), "joint_pos has shape (12, 5), expected (12, 23)"),
    (dict(contacts=lambda a: a.astype(np.float32)), "contacts has dtype float32"),
    (dict(joint_vel=lambda a: np.where(np.arange(23) == 4, np.nan, a)), "joint_vel has NaN"),
    (dict(body_quat_w=lambda q: q * 1.1), "quaternions are not unit"),
    (dict(joint_pos=lambda a: a.astype(np.int64)), "joint_pos has dtype int64"),
])
def test_each_rule_names_its_problem(clip, changes, phrase):
    problems = check_clip(_broken(clip, **changes))
    assert any(phrase in p for p in problems), problems


def _shift_limbs(offset):
    """Move every body but the pelvis (the root, which FK starts from)."""
    return lambda p: np.concatenate([p[:, :1], p[:, 1:] + [offset, 0, 0]], axis=1)


def test_fk_consistency_threshold_is_one_millimetre(clip):
    assert check_clip(_broken(clip, body_pos_w=_shift_limbs(0.0005))) == []
    two = _broken(clip, body_pos_w=_shift_limbs(0.002))
    assert any("disagree with FK by 2.0 mm" in p for p in check_clip(two))

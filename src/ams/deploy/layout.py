"""The deployable observation, written once for the exporter, the file and the player.

The student sees ``history`` steps of proprioception (oldest first), then the reference
relative to the robot. Sizes are in the ONNX metadata (``observation_layout``) so a reader
rebuilds the vector without this code; ``ams play`` does exactly that.
"""

from __future__ import annotations

PROPRIOCEPTION = ("joint_pos_rel", "joint_vel", "base_ang_vel", "projected_gravity",
                  "last_action")
REFERENCE = ("ref_joint_pos", "ref_anchor_ori_6d", "ref_root_lin_vel_b", "ref_root_ang_vel_b")


def term_sizes(num_joints: int) -> dict[str, int]:
    j = num_joints
    return {"joint_pos_rel": j, "joint_vel": j, "base_ang_vel": 3, "projected_gravity": 3,
            "last_action": j, "ref_joint_pos": j, "ref_anchor_ori_6d": 6,
            "ref_root_lin_vel_b": 3, "ref_root_ang_vel_b": 3}


def student_layout(num_joints: int, history: int) -> list[dict]:
    """[{name, size, history}] in the order the vector is concatenated."""
    sizes = term_sizes(num_joints)
    return ([{"name": n, "size": sizes[n], "history": history} for n in PROPRIOCEPTION]
            + [{"name": n, "size": sizes[n], "history": 1} for n in REFERENCE])


def layout_size(layout: list[dict]) -> int:
    return sum(t["size"] * t["history"] for t in layout)

"""Build the simulation scene of a G1 variant from the registry MJCF and our G1 constants.

The raw MJCF has no actuators and no floor. We add a floor, G1 position actuators (kp, kd,
effort limits), joint armature, foot contact settings and a default keyframe, then write the
scene next to the meshes so the simulator and sim2sim tools load the same file.
"""

from __future__ import annotations

import copy
import functools
import re
from dataclasses import dataclass, field, replace
from pathlib import Path

import mujoco
import numpy as np

from ams.assets import G1_MODELS, require
from ams.atomic import write_text_atomic
from ams.errors import AmsError
from ams.robot import g1

TIMESTEP = 0.005
DECIMATION = 4  # physics steps per policy step: the 50 Hz control period
_FOOT_GEOM = re.compile(r"^(left|right)_foot\d+_collision$")


@dataclass
class Robot:
    """A compiled G1 variant with names and constants in action order."""

    name: str
    model: mujoco.MjModel
    mjcf_path: Path
    joint_names: list[str]
    body_names: list[str]  # pelvis first (world excluded)
    default_joint_pos: np.ndarray
    default_root_pos: np.ndarray
    kp: np.ndarray
    kd: np.ndarray
    effort_limit: np.ndarray
    velocity_limit: np.ndarray
    armature: np.ndarray
    joint_limits: np.ndarray  # (J, 2)
    foot_bodies: tuple[str, str] = g1.FOOT_BODIES
    foot_sites: tuple[str, str] = g1.FOOT_SITES
    anchor_body: str = g1.ANCHOR_BODY
    qpos_adr: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))

    @property
    def num_dof(self) -> int:
        return len(self.joint_names)

    @property
    def soft_joint_limits(self) -> np.ndarray:
        """(J, 2) the ranges motions should stay in (``g1.SOFT_LIMIT_FACTOR``)."""
        return g1.soft_limits(self.joint_limits)

    @property
    def mass_kg(self) -> float:
        return float(self.model.body_subtreemass[0])

    def body_index(self, name: str) -> int:
        """Index into ``body_names`` (and clip body arrays) of a body."""
        try:
            return self.body_names.index(name)
        except ValueError:
            raise AmsError(f"{self.name} has no body named {name!r}") from None

    def info(self) -> dict:
        """The facts a user or a tool needs about this robot, JSON-ready."""
        return {
            "robot": self.name,
            "mjcf_path": str(self.mjcf_path),
            "num_dof": self.num_dof,
            "joint_names": self.joint_names,
            "body_names": self.body_names,
            "mass_kg": round(self.mass_kg, 4),
            "foot_bodies": list(self.foot_bodies),
            "foot_sites": list(self.foot_sites),
            "anchor_body": self.anchor_body,
            "default_joint_pos": self.default_joint_pos.round(6).tolist(),
            "default_root_pos": self.default_root_pos.round(6).tolist(),
            "kp": self.kp.round(4).tolist(),
            "kd": self.kd.round(4).tolist(),
            "effort_limit": self.effort_limit.tolist(),
            "velocity_limit": self.velocity_limit.tolist(),
            "armature": self.armature.round(6).tolist(),
            "joint_limits": self.joint_limits.round(6).tolist(),
            "timestep": float(self.model.opt.timestep),
        }


def latency_substeps(latency_ms: float, timestep_s: float, decimation: int) -> int:
    """A command latency in whole physics steps, below one control period."""
    substeps = round(latency_ms * 1e-3 / timestep_s)
    if latency_ms < 0 or abs(substeps * timestep_s - latency_ms * 1e-3) > 1e-9 \
            or substeps >= decimation:
        raise AmsError(f"latency {latency_ms:g} ms: a multiple of the physics step "
                       f"({timestep_s * 1e3:g} ms) below the control period "
                       f"({decimation * timestep_s * 1e3:g} ms)")
    return substeps


def build_scene_spec(xml: Path) -> mujoco.MjSpec:
    """The raw G1 MJCF plus floor, actuators, armature, contact settings and keyframe."""
    spec = mujoco.MjSpec.from_file(str(xml))
    spec.modelname = f"ams_{spec.modelname}"
    spec.option.timestep = TIMESTEP
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    spec.worldbody.add_light(
        pos=[0, 0, 3.0], dir=[0, 0, -1], type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL
    )
    spec.worldbody.add_geom(
        name="floor",
        type=mujoco.mjtGeom.mjGEOM_PLANE,
        size=[0, 0, 0.05],
        rgba=[0.45, 0.5, 0.55, 1],
        contype=1,
        conaffinity=1,
        condim=3,
        friction=[g1.FOOT_FRICTION, 0.005, 0.0001],
    )
    for geom in spec.geoms:
        if geom.name.endswith("_collision"):
            foot = bool(_FOOT_GEOM.match(geom.name))
            geom.contype, geom.conaffinity = 1, 1
            geom.condim = 3 if foot else 1
            geom.priority = 1 if foot else 0
            if foot:
                geom.friction = [g1.FOOT_FRICTION, 0.005, 0.0001]
    for joint in spec.joints:
        if joint.type != mujoco.mjtJoint.mjJNT_HINGE:
            continue
        motor = g1.motor_for(joint.name)
        joint.armature = motor.armature
        actuator = spec.add_actuator(
            name=joint.name.removesuffix("_joint"),
            target=joint.name,
            trntype=mujoco.mjtTrn.mjTRN_JOINT,
        )
        actuator.set_to_position(kp=motor.kp, kv=motor.kd)
        actuator.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
        actuator.forcerange = [-motor.effort_limit, motor.effort_limit]
        # PD targets are not clamped to the joint's range: the G1's motor drivers take any q
        # target, and a clamp caps the torque towards a nearby limit at kp·(limit − q) —
        # 8 N·m of the ankle roll's 50 when the reference stands 0.03 rad from its limit,
        # too little to hold one-leg balance. The joint limits themselves still hold.
        actuator.ctrllimited = mujoco.mjtLimited.mjLIMITED_FALSE
    return spec


# The stiffest joint-limit constraint MuJoCo keeps stable at a model's step: a time constant
# of two steps (its floor) and impedance 0.95-0.99, against the MJCF's soft default (0.02 s,
# 0.9-0.95). A robot's mechanical stop is harder still; under the default an ankle driven
# into its stop at its 50 N·m sinks 0.33 rad past it in 0.5 s, under this 0.15.
STIFF_LIMIT_IMPEDANCE = (0.95, 0.99, 0.001)


def stiffen_joint_limits(model: mujoco.MjModel) -> None:
    """Every hinge's range as the stiffest stable stop (STIFF_LIMIT_IMPEDANCE): a sim2sim
    check of whether a policy trained on the soft default leans past stops a robot has."""
    hinge = model.jnt_type == mujoco.mjtJoint.mjJNT_HINGE
    model.jnt_solref[hinge] = [2 * model.opt.timestep, 1.0]
    model.jnt_solimp[hinge, :3] = STIFF_LIMIT_IMPEDANCE


def with_stiff_joint_limits(robot: Robot) -> Robot:
    """The robot on its own copy of the model with the stiff stops (the cached robot is
    shared): a training scene nearer a robot's hard stops. ``mjcf_path`` stays the soft
    scene a deployment check loads (``ams play --stiff-limits`` stiffens it the same way)."""
    model = copy.deepcopy(robot.model)
    stiffen_joint_limits(model)
    return replace(robot, model=model)


def derive_after_substeps(model: mujoco.MjModel, data: mujoco.MjData,
                          contact_forces: bool = True) -> None:
    """Kinematics and velocities at the state the substeps ended in (mj_step leaves them
    at the state before its last integration). Contact forces (cfrc_ext) stay those of the
    last constraint solve; ``contact_forces=False`` where mj_step already computed them
    (a sensor needs them). The training backend and ``ams play`` both read state this way."""
    if contact_forces:
        mujoco.mj_rnePostConstraint(model, data)
    mujoco.mj_kinematics(model, data)
    mujoco.mj_comPos(model, data)
    mujoco.mj_comVel(model, data)


def _add_default_keyframe(spec: mujoco.MjSpec, model: mujoco.MjModel) -> None:
    joints = [model.joint(j).name for j in range(model.njnt) if model.jnt_type[j] == 3]
    q_joints = [g1.default_position(n) for n in joints]
    qpos = [0.0, 0.0, g1.DEFAULT_ROOT_HEIGHT, 1.0, 0.0, 0.0, 0.0, *q_joints]
    spec.add_key(name="default", qpos=qpos, ctrl=q_joints)


@functools.lru_cache(maxsize=4)
def load_robot(name: str = g1.DEFAULT_ROBOT) -> Robot:
    """Compile the scene of a G1 variant (cached per process)."""
    if name not in g1.VARIANTS:
        raise AmsError(f"unknown robot {name!r}; choose one of {', '.join(g1.VARIANTS)}")
    variant = g1.VARIANTS[name]
    xml = require(G1_MODELS) / variant.xml_file
    if not xml.exists():
        raise AmsError(f"{xml} is missing from the asset cache; run `ams fetch --force`")
    spec = build_scene_spec(xml)
    _add_default_keyframe(spec, spec.compile())
    scene_path = xml.with_name(f"scene_ams_{name}.xml")
    scene_xml = spec.to_xml()
    if not scene_path.exists() or scene_path.read_text() != scene_xml:
        write_text_atomic(scene_path, scene_xml)
    # Compile from the written file: the XML rounds numbers, and training, evaluation and
    # sim2sim must all see exactly the model that a user loads from mjcf_path.
    model = mujoco.MjModel.from_xml_path(str(scene_path))

    hinge = [j for j in range(model.njnt) if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE]
    joint_names = [model.joint(j).name for j in hinge]
    if len(joint_names) != variant.num_dof:
        raise AmsError(f"{xml}: expected {variant.num_dof} joints, found {len(joint_names)}")
    if model.nu != len(joint_names) or any(
        model.actuator_trnid[a, 0] != hinge[a] for a in range(model.nu)
    ):
        raise AmsError(f"{scene_path}: actuators are not one per joint in joint order")
    dof = model.jnt_dofadr[hinge]
    return Robot(
        name=name,
        model=model,
        mjcf_path=scene_path.resolve(),
        joint_names=joint_names,
        body_names=[model.body(b).name for b in range(1, model.nbody)],
        default_joint_pos=np.array([g1.default_position(n) for n in joint_names]),
        default_root_pos=np.array([0.0, 0.0, g1.DEFAULT_ROOT_HEIGHT]),
        kp=model.actuator_gainprm[:, 0].copy(),
        kd=-model.actuator_biasprm[:, 2].copy(),
        effort_limit=model.actuator_forcerange[:, 1].copy(),
        velocity_limit=np.array([g1.motor_for(n).velocity_limit for n in joint_names]),
        armature=model.dof_armature[dof].copy(),
        joint_limits=model.jnt_range[hinge].copy(),
        qpos_adr=model.jnt_qposadr[hinge].copy(),
    )

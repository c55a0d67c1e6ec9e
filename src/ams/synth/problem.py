"""Residuals and analytic Jacobians of the trajectory cost, evaluated by MuJoCo per frame.

One ``MjData`` per frame holds that frame's kinematics, so Jacobians of an accepted LM step
reuse the trial's forward pass. Every array has a fixed shape (frames × rows × nv), built
once per robot: nothing is recompiled per clip. Variables are MuJoCo's tangent space
(free joint: world linear, local angular; then the hinges).
"""

from __future__ import annotations

import copy

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation

from ams.robot import Robot
from ams.robot.dynamics import GRAVITY
from ams.synth.config import SynthConfig
from ams.synth.limits import generator_limits
from ams.synth.references import References

# Row layout of the per-frame residual block.
SUP, SWING, PELVIS = 0, 6, 12
LIM = 18
LIFT_OFF_RAMP_FRAMES = 5


class Problem:
    """The cost of one clip's segment, with buffers reused from clip to clip."""

    def __init__(self, robot: Robot, cfg: SynthConfig):
        # A private copy whose collision margin reports near-contacts before they touch.
        model = copy.copy(robot.model)
        model.geom_margin[:] = cfg.self_margin_m
        floor = model.geom_bodyid == 0
        model.geom_contype[floor], model.geom_conaffinity[floor] = 0, 0  # ground rows instead
        self.robot, self.cfg, self.model = robot, cfg, model
        self.frames = cfg.frames
        self.nv = model.nv
        self.nj = robot.num_dof
        hinge = [j for j in range(model.njnt) if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE]
        self.joint_dof = model.jnt_dofadr[hinge].copy()
        self.joint_qpos = robot.qpos_adr.copy()
        self.low, self.high = generator_limits(robot, cfg).T
        self.datas = [mujoco.MjData(model) for _ in range(self.frames)]
        self.sites = [model.site(s).id for s in robot.foot_sites]
        collide = [g for g in range(model.ngeom)
                   if model.geom_contype[g] and model.geom_bodyid[g] != 0]
        feet = [model.body(b).id for b in robot.foot_bodies]
        # Ground rows: every collision geom except those of the support foot (per side).
        self.ground = {side: np.array([g for g in collide if model.geom_bodyid[g] != feet[i]])
                       for i, side in enumerate(("left", "right"))}
        self.ng = len(self.ground["left"])
        self.rest_row = LIM + self.nj
        self.com_row = self.rest_row + self.nj
        self.bal_row = self.com_row + 2
        self.ground_row = self.bal_row + 2
        self.self_row = self.ground_row + self.ng
        self.rows = self.self_row + cfg.self_contacts
        self._jac = np.zeros((self.frames, self.rows, self.nv))
        capsule = model.geom_type == mujoco.mjtGeom.mjGEOM_CAPSULE
        self._half = np.where(capsule, model.geom_size[:, 1], 0.0)  # lowest point as in
        self._radius = model.geom_size[:, 0].copy()  # sampling.lowest_point_z
        self._jp = np.zeros((3, self.nv))
        self._jr = np.zeros((3, self.nv))
        self._jc = np.zeros((3, self.nv))
        self.set_task("left", None, np.zeros(model.nq), stage=1)

    def set_task(self, support: str, refs: References | None, qpos_init: np.ndarray,
                 stage: int) -> None:
        """Point the cost at one clip's references and stage (1: tracking, 2: + balance)."""
        self.support, self.refs, self.stage = support, refs, stage
        self.qpos_init = qpos_init
        self.sup_site = self.sites[0 if support == "left" else 1]
        self.swing_site = self.sites[1 if support == "left" else 0]
        self.geoms = self.ground[support]
        # Clearance above the floor; the swing foot may rest on it while both feet are down.
        margin = np.full((self.frames, self.ng), self.cfg.ground_margin_m)
        if refs is not None:
            swing_body = self.model.body(self.robot.foot_bodies[1 if support == "left" else 0]).id
            on_swing = self.model.geom_bodyid[self.geoms] == swing_body
            margin[np.ix_(~refs.single, on_swing)] = 0.0
            # After lift-off the swing foot's clearance grows over a few frames: a step in
            # the clearance would be a jolt of the whole body at lift-off.
            since = np.cumsum(refs.single)
            ramp = np.clip(since / LIFT_OFF_RAMP_FRAMES, 0.0, 1.0)
            margin[:, on_swing] *= ramp[:, None]
        self.ground_margin = margin

    # -- forward pass -----------------------------------------------------------------------
    def forward(self, q: np.ndarray) -> np.ndarray:
        """Kinematics of every frame into its MjData; returns the per-frame residuals."""
        model, cfg, refs = self.model, self.cfg, self.refs
        assert refs is not None
        frames = self.frames
        site_pos = np.empty((frames, 2, 3))
        site_mat = np.empty((frames, 2, 9))
        pelvis = np.empty((frames, 3))
        pelvis_mat = np.empty((frames, 9))
        com3 = np.empty((frames, 3))
        geom_z = np.empty((frames, self.ng))
        geom_axis_z = np.empty((frames, self.ng))
        ids = [self.sup_site, self.swing_site]
        contacts: list[list[tuple[float, int]]] = [[] for _ in range(frames)]
        for t, data in enumerate(self.datas):
            data.qpos[:] = q[t]
            mujoco.mj_kinematics(model, data)
            mujoco.mj_comPos(model, data)  # also the cdof that MuJoCo's Jacobians read
            com3[t] = data.subtree_com[1]
            site_pos[t] = data.site_xpos[ids]
            site_mat[t] = data.site_xmat[ids]
            pelvis[t] = data.xpos[1]
            pelvis_mat[t] = data.xmat[1]
            geom_z[t] = data.geom_xpos[self.geoms, 2]
            geom_axis_z[t] = data.geom_xmat[self.geoms, 8]
            mujoco.mj_collision(model, data)
            contacts[t] = self._self_contacts(data)
        com = com3[:, :2]
        ground = geom_z - np.abs(self._half[self.geoms] * geom_axis_z) - self._radius[self.geoms]
        r = np.zeros((frames, self.rows))
        w = np.sqrt
        r[:, SUP:SUP + 3] = w(cfg.w_support_pos) * (site_pos[:, 0] - refs.support_pos)
        r[:, SUP + 3:SUP + 6] = w(cfg.w_support_rot) * _rot_error(site_mat[:, 0], refs.support_mat)
        r[:, SWING:SWING + 3] = w(refs.w_swing_pos)[:, None] * (site_pos[:, 1] - refs.swing_pos)
        r[:, SWING + 3:SWING + 6] = w(refs.w_swing_rot)[:, None] * _rot_error(
            site_mat[:, 1], refs.swing_mat)
        r[:, PELVIS:PELVIS + 3] = w(np.array(cfg.w_pelvis_pos)) * (pelvis - refs.pelvis_pos)
        r[:, PELVIS + 3:PELVIS + 6] = w(cfg.w_pelvis_rot) * _rot_error(pelvis_mat,
                                                                         refs.pelvis_mat)
        joints = q[:, self.joint_qpos]
        excess = np.maximum(joints - self.high, 0.0) + np.minimum(joints - self.low, 0.0)
        r[:, LIM:LIM + self.nj] = w(cfg.w_limits) * excess
        r[:, self.rest_row:self.com_row] = w(cfg.w_rest) * (
            joints - self.qpos_init[self.joint_qpos])
        if self.stage == 2:
            r[:, self.com_row:self.bal_row] = w(cfg.w_com) * (com - refs.com_xy)
            r[:, self.bal_row:self.ground_row] = w(cfg.w_balance) * self._hinge(com)
        r[:, self.ground_row:self.self_row] = w(cfg.w_ground) * np.minimum(
            ground - self.ground_margin, 0.0)
        for t, found in enumerate(contacts):
            for k, (dist, _) in enumerate(found):
                r[t, self.self_row + k] = w(cfg.w_self) * (dist - cfg.self_clearance_m)
        self._state = (joints, com, ground, contacts)
        self._com3 = com3
        return r

    def _self_contacts(self, data: mujoco.MjData) -> list[tuple[float, int]]:
        """The deepest body–body contacts closer than the clearance: (distance, index)."""
        if data.ncon == 0:
            return []
        dist = data.contact.dist
        close = np.flatnonzero(dist < self.cfg.self_clearance_m)
        order = close[np.argsort(dist[close])][: self.cfg.self_contacts]
        return [(float(dist[i]), int(i)) for i in order]

    def _hinge(self, com: np.ndarray) -> np.ndarray:
        refs = self.refs
        assert refs is not None
        half = refs.sole_half - np.array(self.cfg.com_margin) + refs.rect_extra
        return box_hinge(com - refs.rect_center, half)

    # -- centre of pressure: residuals that couple each frame to its neighbours ---------------
    def cop_residuals(self) -> np.ndarray:
        """(T, 2) hinge of the cart-table centre of pressure against its region, weighted;
        zeros outside stage 2. Needs the last ``forward``."""
        if self.stage != 2:
            return np.zeros((self.frames, 2))
        refs = self.refs
        assert refs is not None
        cop, self._cop_height = self._cop(self._com3)
        half = refs.sole_half - np.array(self.cfg.cop_margin) + refs.cop_extra
        self._cop_offset = cop - refs.cop_center
        self._cop_half = half
        return np.sqrt(self.cfg.w_cop) * box_hinge(self._cop_offset, half)

    def _cop(self, com: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Cart-table CoP p = c_xy − h·c̈_xy, h = c_z / (g + c̈_z), with the segment at rest
        before its first frame and after its last (the clip holds its last frame)."""
        fps2 = self.cfg.fps ** 2
        padded = np.concatenate([com[:1], com, com[-1:]])
        acc = (padded[2:] - 2 * padded[1:-1] + padded[:-2]) * fps2
        height = com[:, 2] / np.maximum(GRAVITY + acc[:, 2], 1.0)
        return com[:, :2] - height[:, None] * acc[:, :2], height

    def cop_jacobian(self) -> np.ndarray:
        """(T, 3, 2, nv): d r_t / d q_{t−1}, d q_t, d q_{t+1} of ``cop_residuals`` (the
        height h held fixed, a Gauss–Newton approximation); needs ``jacobian`` first."""
        out = np.zeros((self.frames, 3, 2, self.nv))
        if self.stage != 2:
            return out
        jc = self._jcom[:, :2]  # (T, 2, nv)
        k = self._cop_height[:, None, None] * self.cfg.fps ** 2
        out[:, 1] = jc * (1.0 + 2.0 * k)
        out[1:, 0] = -k[1:] * jc[:-1]
        out[:-1, 2] = -k[:-1] * jc[1:]
        # The padded ends repeat the edge frame: its two coefficients fold together.
        out[0, 1] -= k[0] * jc[0]
        out[-1, 1] -= k[-1] * jc[-1]
        outside = np.abs(self._cop_offset) > self._cop_half  # (T, 2)
        return out * (np.sqrt(self.cfg.w_cop) * outside)[:, None, :, None]

    # -- Jacobians of the last forward pass -------------------------------------------------
    def jacobian(self) -> np.ndarray:
        """(frames, rows, nv) Jacobian at the configuration of the last ``forward``."""
        model, cfg, refs = self.model, self.cfg, self.refs
        assert refs is not None
        joints, com, ground, contacts = self._state
        jp2 = self._jr
        jac = self._jac
        jac[:] = 0.0
        jcom = np.zeros((self.frames, 3, self.nv))
        active = ground < self.ground_margin
        jp, jr, jc = self._jp, self._jr, self._jc  # MuJoCo writes only into whole arrays
        for t, data in enumerate(self.datas):
            for row, site in ((SUP, self.sup_site), (SWING, self.swing_site)):
                mujoco.mj_jacSite(model, data, jp, jr, site)
                jac[t, row:row + 3] = jp
                jac[t, row + 3:row + 6] = jr
            mujoco.mj_jacBody(model, data, jp, jr, 1)
            jac[t, PELVIS:PELVIS + 3] = jp
            jac[t, PELVIS + 3:PELVIS + 6] = jr
            if self.stage == 2:
                mujoco.mj_jacSubtreeCom(model, data, jc, 1)
                jcom[t] = jc
            for k in np.flatnonzero(active[t]).tolist():
                g = self.geoms[k]
                point = data.geom_xpos[g].copy()
                point[2] = ground[t, k]
                mujoco.mj_jac(model, data, jp, None, point, model.geom_bodyid[g])
                jac[t, self.ground_row + k] = jp[2]
            for k, (_, index) in enumerate(contacts[t]):
                geom = data.contact.geom[index]  # the normal points from geom 0 to geom 1
                pos = data.contact.pos[index]
                mujoco.mj_jac(model, data, jp, None, pos, model.geom_bodyid[geom[0]])
                mujoco.mj_jac(model, data, jp2, None, pos, model.geom_bodyid[geom[1]])
                jac[t, self.self_row + k] = data.contact.frame[index, :3] @ (jp2 - jp)
        w = np.sqrt
        jac[:, SUP:SUP + 3] *= w(cfg.w_support_pos)
        jac[:, SUP + 3:SUP + 6] *= w(cfg.w_support_rot)
        jac[:, SWING:SWING + 3] *= w(refs.w_swing_pos)[:, None, None]
        jac[:, SWING + 3:SWING + 6] *= w(refs.w_swing_rot)[:, None, None]
        jac[:, PELVIS:PELVIS + 3] *= w(np.array(cfg.w_pelvis_pos))[None, :, None]
        jac[:, PELVIS + 3:PELVIS + 6] *= w(cfg.w_pelvis_rot)
        j = np.arange(self.nj)
        outside = (joints > self.high) | (joints < self.low)
        jac[:, LIM + j, self.joint_dof] = w(cfg.w_limits) * outside
        jac[:, self.rest_row + j, self.joint_dof] = w(cfg.w_rest)
        if self.stage == 2:
            jac[:, self.com_row:self.bal_row] = w(cfg.w_com) * jcom[:, :2]
            outside = self._hinge(com) != 0.0  # d/dp of sign(p)·max(|p| − s, 0) is 1 outside
            jac[:, self.bal_row:self.ground_row] = (w(cfg.w_balance) * outside[:, :, None]
                                                    * jcom[:, :2])
        self._jcom = jcom
        jac[:, self.ground_row:self.self_row] *= w(cfg.w_ground)
        jac[:, self.self_row:] *= w(cfg.w_self)
        return jac


def box_hinge(offset: np.ndarray, half: np.ndarray) -> np.ndarray:
    """sign(o)·max(|o| − s, 0): zero inside the box, the signed excess outside."""
    return np.sign(offset) * np.maximum(np.abs(offset) - half, 0.0)


def _rot_error(mat: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """World-frame rotation vector of R · R_refᵀ (matches MuJoCo's world angular Jacobian)."""
    delta = np.einsum("tij,tkj->tik", mat.reshape(-1, 3, 3), ref)
    return Rotation.from_matrix(delta).as_rotvec()


def integrate(q: np.ndarray, delta: np.ndarray, joint_qpos: np.ndarray) -> np.ndarray:
    """q ⊕ δ for every frame: world root translation, local root rotation, joints."""
    out = q.copy()
    out[:, 0:3] += delta[:, 0:3]
    rot = Rotation.from_quat(q[:, [4, 5, 6, 3]]) * Rotation.from_rotvec(delta[:, 3:6])
    xyzw = rot.as_quat()
    out[:, 3:7] = xyzw[:, [3, 0, 1, 2]]
    out[:, joint_qpos] += delta[:, 6:]
    return out


def difference(q: np.ndarray, joint_qpos: np.ndarray) -> np.ndarray:
    """q_{t+1} ⊖ q_t in the tangent space, (T−1, nv)."""
    rot = Rotation.from_quat(q[:, [4, 5, 6, 3]])
    out = np.empty((q.shape[0] - 1, 6 + len(joint_qpos)))
    out[:, 0:3] = q[1:, 0:3] - q[:-1, 0:3]
    out[:, 3:6] = (rot[:-1].inv() * rot[1:]).as_rotvec()
    out[:, 6:] = q[1:, joint_qpos] - q[:-1, joint_qpos]
    return out


def pin_support(problem: Problem, q: np.ndarray) -> np.ndarray:
    """Move each frame rigidly so the support sole sits exactly on its reference pose.

    The optimiser leaves millimetres of drift; this removes it without touching the joints.
    Validation runs afterwards, on the pinned result.
    """
    refs = problem.refs
    assert refs is not None
    model, data = problem.model, problem.datas[0]
    out = q.copy()
    for t in range(q.shape[0]):
        data.qpos[:] = q[t]
        mujoco.mj_kinematics(model, data)
        rot_a = data.site_xmat[problem.sup_site].reshape(3, 3)
        fix = refs.support_mat[t] @ rot_a.T
        shift = refs.support_pos[t] - fix @ data.site_xpos[problem.sup_site]
        out[t, 0:3] = fix @ q[t, 0:3] + shift
        root = Rotation.from_matrix(fix) * Rotation.from_quat(q[t, [4, 5, 6, 3]])
        out[t, 3:7] = root.as_quat()[[3, 0, 1, 2]]
    return out

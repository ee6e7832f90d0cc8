"""Inverse kinematics on MuJoCo's Jacobians: damped least squares for the end-effector site's position
and orientation, solved on a scratch copy of the state so the world is not disturbed."""

import mujoco
import numpy as np


class Ik:
    def __init__(self, model, limits, site="end_effector"):
        """`limits` [7, 2]: the arm joint range the solution must stay in."""
        self.model, self.site, self.limits = model, model.site(site).id, limits
        self.scratch = mujoco.MjData(model)

    def pose(self, data_or_q, q=None):
        d = self.scratch
        if q is not None:
            d.qpos[:] = data_or_q.qpos
            d.qpos[:7] = q
            mujoco.mj_kinematics(self.model, d)
        return d.site_xpos[self.site].copy(), d.site_xmat[self.site].reshape(3, 3).copy()

    def solve(self, data, target_pos, target_rot, q0=None, iters=100, damping=0.05, rot_weight=0.5, tol=1e-3):
        """Arm joints that put the site at `target_pos` with orientation `target_rot` (3x3), from q0."""
        d, m = self.scratch, self.model
        d.qpos[:] = data.qpos
        if q0 is not None:
            d.qpos[:7] = q0
        jacp, jacr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
        lo, hi = self.limits[:, 0], self.limits[:, 1]
        for _ in range(iters):
            mujoco.mj_kinematics(m, d)
            mujoco.mj_comPos(m, d)
            pos, rot = d.site_xpos[self.site], d.site_xmat[self.site].reshape(3, 3)
            e_pos = target_pos - pos
            e_rot = 0.5 * (
                np.cross(rot[:, 0], target_rot[:, 0]) + np.cross(rot[:, 1], target_rot[:, 1]) + np.cross(rot[:, 2], target_rot[:, 2])
            )
            if np.linalg.norm(e_pos) < tol and np.linalg.norm(e_rot) < 10 * tol:
                break
            mujoco.mj_jacSite(m, d, jacp, jacr, self.site)
            J = np.vstack([jacp[:, :7], rot_weight * jacr[:, :7]])
            e = np.concatenate([e_pos, rot_weight * e_rot])
            dq = J.T @ np.linalg.solve(J @ J.T + damping**2 * np.eye(6), e)
            d.qpos[:7] = np.clip(d.qpos[:7] + np.clip(dq, -0.2, 0.2), lo, hi)
        return d.qpos[:7].copy(), float(np.linalg.norm(e_pos))

"""Damped-least-squares inverse kinematics for the UR5e TCP site.

Why DLS and not ``mink``: the arm has exactly 6 joints and one 6-D task, so a QP (mink + a QP solver, two more
dependencies) buys nothing but joint-limit handling, which clipping each iterate already gives here. DLS on
MuJoCo's own site Jacobian is ~50 lines, deterministic, and stays bounded near singularities (the damping term)
and for unreachable targets (it converges to the closest reachable pose instead of diverging).
"""

from __future__ import annotations

import numpy as np

from lerobot_hep.envs.headless_mujoco import mujoco
from lerobot_hep.sim.transforms import rotation_error


class DLSIK:
    """Solve ``q`` so the ``site`` reaches ``(pos, rot)``; works on a private ``MjData`` (the sim is untouched).

    Args:
        model: the ``MjModel``.
        site: name of the end-effector site.
        joint_names: the arm joints (hinges, one dof each).
        damping: DLS damping ``lambda`` (m / rad); larger = slower but safer near singularities.
        rot_weight: metres per radian when mixing position and orientation error.
        max_iters / tol_pos / tol_rot: stopping rule.
        max_step: largest joint change (rad) per iteration.
    """

    def __init__(self, model, site: str, joint_names, damping: float = 0.03, rot_weight: float = 0.3,
                 max_iters: int = 40, tol_pos: float = 2e-4, tol_rot: float = 2e-3, max_step: float = 0.25):
        self.model = model
        self.data = mujoco.MjData(model)
        self.site_id = model.site(site).id
        joints = [model.joint(n) for n in joint_names]
        self.qpos_adr = np.array([j.qposadr[0] for j in joints])
        self.dof_adr = np.array([j.dofadr[0] for j in joints])
        self.lower = np.array([j.range[0] for j in joints])
        self.upper = np.array([j.range[1] for j in joints])
        self.damping, self.rot_weight = damping, rot_weight
        self.max_iters, self.tol_pos, self.tol_rot, self.max_step = max_iters, tol_pos, tol_rot, max_step
        self._jacp = np.zeros((3, model.nv))
        self._jacr = np.zeros((3, model.nv))

    def forward(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Site pose ``(pos (3,), rot (3, 3))`` at joint angles ``q`` (6,)."""
        self.data.qpos[self.qpos_adr] = q
        mujoco.mj_kinematics(self.model, self.data)
        return self.data.site_xpos[self.site_id].copy(), self.data.site_xmat[self.site_id].reshape(3, 3).copy()

    def solve(self, q0: np.ndarray, pos: np.ndarray, rot: np.ndarray) -> tuple[np.ndarray, float, float]:
        """Iterate from ``q0`` towards the target. Returns ``(q (6,), position error m, rotation error rad)``.

        Joint limits are enforced by clipping every iterate; an unreachable target yields the closest pose found.
        """
        q = np.clip(np.asarray(q0, dtype=np.float64).copy(), self.lower, self.upper)
        lam2 = self.damping**2
        w = np.array([1, 1, 1, self.rot_weight, self.rot_weight, self.rot_weight])
        best = (q.copy(), np.inf, np.inf, np.inf)
        for _ in range(self.max_iters):
            cur_pos, cur_rot = self.forward(q)
            e_pos = pos - cur_pos
            e_rot = rotation_error(rot, cur_rot)
            ep, er = float(np.linalg.norm(e_pos)), float(np.linalg.norm(e_rot))
            cost = ep + self.rot_weight * er
            if cost < best[3]:
                best = (q.copy(), ep, er, cost)
            if ep < self.tol_pos and er < self.tol_rot:
                break
            mujoco.mj_comPos(self.model, self.data)  # cdof for the Jacobian
            mujoco.mj_jacSite(self.model, self.data, self._jacp, self._jacr, self.site_id)
            jac = np.vstack([self._jacp[:, self.dof_adr], self._jacr[:, self.dof_adr]]) * w[:, None]
            err = np.concatenate([e_pos, e_rot]) * w
            dq = jac.T @ np.linalg.solve(jac @ jac.T + lam2 * np.eye(6), err)
            norm = np.abs(dq).max()
            if norm > self.max_step:
                dq *= self.max_step / norm
            q = np.clip(q + dq, self.lower, self.upper)
        return best[0], best[1], best[2]

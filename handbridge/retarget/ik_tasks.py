"""The tasks of the fingertip IK, as mink tasks: the tips' positions and the couplings.

`FingertipPositionTask` pulls k sites to their targets (k mink `FrameTask`s with zero
orientation cost, at a fraction of the cost); `JointCouplingTask` is the coupled joints'
linear relation, an equality constraint of the QP. Units: m, rad.
"""

from __future__ import annotations

import mink
import mujoco
import numpy as np

from handbridge.retarget.settings import CouplingSpec


class FingertipPositionTask(mink.Task):
    """Positions of k sites in the world frame, stacked: error (3k,) [m] = p - target,
    Jacobian (3k, nv) from ``mj_jacSite``. Equivalent to k mink `FrameTask`s with zero
    orientation cost, at a fraction of the cost (no SE(3) logs for unused rows)."""

    def __init__(self, model: mujoco.MjModel, sites: np.ndarray, cost: float) -> None:
        k = 3 * len(sites)
        super().__init__(cost=np.full(k, float(cost)), gain=1.0)
        self.k = k
        self.sites = np.asarray(sites, dtype=int)
        self.targets = np.zeros((len(sites), 3))
        self._jac = np.zeros((k, model.nv))
        self._jacp = np.zeros((3, model.nv))

    def set_targets(self, targets: np.ndarray) -> None:
        """(k, 3) [m] world-frame targets of the sites."""
        self.targets = np.array(targets, dtype=float).reshape(len(self.sites), 3)

    def compute_error(self, configuration: mink.Configuration) -> np.ndarray:
        pos = configuration.data.site_xpos[self.sites]
        return np.asarray((pos - self.targets).reshape(-1))

    def compute_jacobian(self, configuration: mink.Configuration) -> np.ndarray:
        m, d = configuration.model, configuration.data
        for i, site in enumerate(self.sites):
            mujoco.mj_jacSite(m, d, self._jacp, None, int(site))
            self._jac[3 * i : 3 * i + 3] = self._jacp
        return self._jac


class JointCouplingTask(mink.Task):
    """``q[joint] - ratio * q[follows] - offset = 0`` for each coupling (used as an equality
    constraint of the IK QP)."""

    def __init__(self, model: mujoco.MjModel, couplings: tuple[CouplingSpec, ...]) -> None:
        m = model
        k = len(couplings)
        super().__init__(cost=np.ones(k), gain=1.0)
        self.k = k
        self._qa = np.array([m.jnt_qposadr[m.joint(c.joint).id] for c in couplings], int)
        self._qb = np.array([m.jnt_qposadr[m.joint(c.follows).id] for c in couplings], int)
        va = np.array([m.jnt_dofadr[m.joint(c.joint).id] for c in couplings], int)
        vb = np.array([m.jnt_dofadr[m.joint(c.follows).id] for c in couplings], int)
        self._ratio = np.array([c.ratio for c in couplings])
        self._offset = np.array([c.offset for c in couplings])
        jac = np.zeros((k, m.nv))
        jac[np.arange(k), va] = 1.0
        jac[np.arange(k), vb] -= self._ratio
        self._jac = jac

    def compute_error(self, configuration: mink.Configuration) -> np.ndarray:
        q = configuration.q
        return np.asarray(q[self._qa] - self._ratio * q[self._qb] - self._offset)

    def compute_jacobian(self, configuration: mink.Configuration) -> np.ndarray:
        return self._jac


__all__ = ["FingertipPositionTask", "JointCouplingTask"]

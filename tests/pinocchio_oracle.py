"""Oracles for trajectories, independent of liftbench's code: Pinocchio's RNEA, scipy's quintic
Hermite (``BPoly.from_derivatives``) and scipy's adaptive quadrature."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
from scipy.integrate import quad
from scipy.interpolate import BPoly


def pinocchio_model(arm):
    """Revolute joints about z, links along x, gravity along -y, payload a point mass at the tip."""
    model = pin.Model()
    parent = 0
    for i, (L, m) in enumerate(zip(arm.lengths, arm.masses, strict=True)):
        offset = 0.0 if i == 0 else arm.lengths[i - 1]
        placement = pin.SE3(np.eye(3), np.array([offset, 0.0, 0.0]))
        parent = model.addJoint(parent, pin.JointModelRZ(), placement, f"j{i + 1}")
        rod = np.diag([0.0, m * L**2 / 12, m * L**2 / 12])
        inertia = pin.Inertia(m, np.array([L / 2, 0.0, 0.0]), rod)
        if i == arm.n - 1 and arm.payload > 0:
            inertia = inertia + pin.Inertia(arm.payload, np.array([L, 0.0, 0.0]), np.zeros((3, 3)))
        model.appendBodyToJoint(parent, inertia, pin.SE3.Identity())
    model.gravity.linear = np.array([0.0, -arm.gravity, 0.0])
    return model


class TrajectoryOracle:
    """A collocation trajectory re-built from its knots by scipy, with torques from Pinocchio.

    Args:
        problem: the problem (arm, limits).
        traj: the plan's trajectory, sampled ``per_interval`` times per knot interval (the knots are
            every ``per_interval``-th sample, where q, qd, qdd are the knot values themselves).
    """

    def __init__(self, problem, traj, per_interval: int) -> None:
        self.problem = problem
        S = per_interval
        self.tk = traj.times[::S]
        Q, QD, QDD = traj.q[::S], traj.qd[::S], traj.qdd[::S]
        # one quintic per interval through (q, qd, qdd) at both ends: scipy's own construction
        self.poly = [BPoly.from_derivatives(self.tk, np.stack([Q[:, j], QD[:, j], QDD[:, j]], axis=1))
                     for j in range(problem.n)]
        self.model = pinocchio_model(problem.arm)
        self.data = self.model.createData()

    def kinematics(self, t: np.ndarray):
        q = np.stack([p(t) for p in self.poly], axis=1)
        qd = np.stack([p.derivative(1)(t) for p in self.poly], axis=1)
        qdd = np.stack([p.derivative(2)(t) for p in self.poly], axis=1)
        return q, qd, qdd

    def torques(self, q, qd, qdd) -> np.ndarray:
        return np.array([pin.rnea(self.model, self.data, q[k], qd[k], qdd[k]) for k in range(len(q))])

    def dense(self, per_interval: int = 64):
        """t, q, qd, qdd, tau (Pinocchio) on a grid ``per_interval`` times finer than the knots."""
        t = np.concatenate([np.linspace(a, b, per_interval, endpoint=False) for a, b in zip(self.tk[:-1], self.tk[1:],
                                                                                           strict=True)]
                           + [self.tk[-1:]])
        q, qd, qdd = self.kinematics(t)
        return t, q, qd, qdd, self.torques(q, qd, qdd)

    def cost(self) -> float:
        """integral of ||W tau||^2 dt by scipy's adaptive quadrature on every interval, tau from Pinocchio."""
        W = self.problem.torque_weight

        def rate(t: float) -> float:
            q, qd, qdd = self.kinematics(np.array([t]))
            tau = pin.rnea(self.model, self.data, q[0], qd[0], qdd[0])
            return float(np.sum((W * tau) ** 2))

        return float(sum(quad(rate, a, b, epsabs=0, epsrel=1e-10, limit=200)[0]
                         for a, b in zip(self.tk[:-1], self.tk[1:], strict=True)))

    def worst_excess(self, per_interval: int = 64) -> dict[str, float]:
        """max over a dense grid of |x_j| / x_max_j - 1 for torque, speed, acceleration; joint bounds as
        the largest excursion beyond a bound over the joint's range."""
        p = self.problem
        _, q, qd, qdd, tau = self.dense(per_interval)
        out = {"torque": float(np.max(np.abs(tau) / p.tau_max) - 1)}
        if p.qd_max is not None:
            out["speed"] = float(np.max(np.abs(qd) / p.qd_max) - 1)
        if p.qdd_max is not None:
            out["acceleration"] = float(np.max(np.abs(qdd) / p.qdd_max) - 1)
        out["bounds"] = float(np.max(np.maximum(q - p.q_max, p.q_min - q) / (p.q_max - p.q_min)))
        return out

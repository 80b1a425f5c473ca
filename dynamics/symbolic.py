"""The arm's dynamics as CasADi expressions, generated from the one RNEA in :mod:`dynamics.arm`."""

from __future__ import annotations

from typing import Any

from dynamics.arm import PlanarArm, rnea


def inverse_dynamics_expr(arm: PlanarArm, q: Any, qd: Any, qdd: Any) -> Any:
    """tau = RNEA(q, qd, qdd) as a CasADi column (n x 1) from CasADi column vectors q, qd, qdd."""
    import casadi as ca

    n = arm.n
    tau = rnea(
        arm.lengths, arm.masses, arm.payload, arm.gravity,
        [q[i] for i in range(n)], [qd[i] for i in range(n)], [qdd[i] for i in range(n)], xp=ca,
    )
    return ca.vertcat(*tau)


def static_torques_expr(arm: PlanarArm, q: Any) -> Any:
    """Static (gravity + payload) torques as a CasADi column from a CasADi column q."""
    import casadi as ca

    tau = rnea(arm.lengths, arm.masses, arm.payload, arm.gravity, [q[i] for i in range(arm.n)], None, None, xp=ca)
    return ca.vertcat(*tau)


def inverse_dynamics_function(arm: PlanarArm, kind: str = "SX") -> Any:
    """A ``casadi.Function('rnea', [q, qd, qdd], [tau])`` for the arm."""
    import casadi as ca

    sym = getattr(ca, kind)
    q, qd, qdd = sym.sym("q", arm.n), sym.sym("qd", arm.n), sym.sym("qdd", arm.n)
    return ca.Function("rnea", [q, qd, qdd], [inverse_dynamics_expr(arm, q, qd, qdd)], ["q", "qd", "qdd"], ["tau"])


def forward_kinematics_expr(arm: PlanarArm, q: Any) -> list[tuple[Any, Any]]:
    """Base, joint and tip positions [(x, y), ...] (n+1 points, m) as CasADi expressions."""
    import casadi as ca

    pts = [(0.0, 0.0)]
    phi = 0.0
    x = y = 0.0
    for i in range(arm.n):
        phi = phi + q[i]
        x = x + arm.lengths[i] * ca.cos(phi)
        y = y + arm.lengths[i] * ca.sin(phi)
        pts.append((x, y))
    return pts

"""The arm's dynamics against independent references: Pinocchio, the closed-form 3R equations
(ERRATA.md secs. 4-5, typed here and only here), and the thesis's printed torques."""

from __future__ import annotations

import numpy as np
import pytest

from dynamics import PlanarArm
from dynamics.symbolic import inverse_dynamics_function, static_torques_expr

pin = pytest.importorskip("pinocchio")
from pinocchio_oracle import pinocchio_model  # noqa: E402  (the one Pinocchio model of the arm)


def random_arm(rng: np.random.Generator, n: int) -> PlanarArm:
    return PlanarArm(rng.uniform(0.2, 1.5, n), rng.uniform(0.5, 5.0, n), rng.uniform(0, 10), 9.81)


def random_states(rng: np.random.Generator, k: int, n: int):
    return rng.uniform(-np.pi, np.pi, (k, n)), rng.uniform(-3, 3, (k, n)), rng.uniform(-5, 5, (k, n))


@pytest.mark.parametrize("n", [1, 2, 3, 4])
def test_inverse_dynamics_matches_pinocchio(n):
    rng = np.random.default_rng(100 + n)
    worst = 0.0
    for _ in range(5):
        arm = random_arm(rng, n)
        model = pinocchio_model(arm)
        data = model.createData()
        q, qd, qdd = random_states(rng, 250, n)
        ours = arm.inverse_dynamics(q, qd, qdd)
        ref = np.array([pin.rnea(model, data, q[k], qd[k], qdd[k]) for k in range(len(q))])
        worst = max(worst, np.max(np.abs(ours - ref)))
        # static torques and the mass matrix too
        g_ref = np.array([pin.computeGeneralizedGravity(model, data, q[k]) for k in range(20)])
        assert np.max(np.abs(arm.static_torques(q[:20]) - g_ref)) < 1e-9
        m_ref = np.array([pin.crba(model, data, q[k]) for k in range(20)])
        m_ref = np.triu(m_ref) + np.transpose(np.triu(m_ref, 1), (0, 2, 1))
        assert np.max(np.abs(arm.mass_matrix(q[:20]) - m_ref)) < 1e-9
    assert worst < 1e-9, f"max |tau - pin.rnea| = {worst:.3g} N·m"


def closed_form_3r(arm: PlanarArm, q, qd):
    """M, h = C qd and G of ERRATA.md sec. 5 (and sec. 4 for G), for one state."""
    (l1, l2, l3), (m1, m2, m3), M, g = arm.lengths, arm.masses, arm.payload, arm.gravity
    p1 = (m1 / 3 + m2 + m3 + M) * l1**2
    p2 = (m2 / 3 + m3 + M) * l2**2
    p3 = (m3 / 3 + M) * l3**2
    p4 = (m2 / 2 + m3 + M) * l1 * l2
    p5 = (m3 / 2 + M) * l2 * l3
    p6 = (m3 / 2 + M) * l1 * l3
    c2, c3, c23 = np.cos(q[1]), np.cos(q[2]), np.cos(q[1] + q[2])
    s2, s3, s23 = np.sin(q[1]), np.sin(q[2]), np.sin(q[1] + q[2])
    M11 = p1 + p2 + p3 + 2 * p4 * c2 + 2 * p5 * c3 + 2 * p6 * c23
    M12 = p2 + p3 + p4 * c2 + 2 * p5 * c3 + p6 * c23
    M13 = p3 + p5 * c3 + p6 * c23
    M22 = p2 + p3 + 2 * p5 * c3
    M23 = p3 + p5 * c3
    Mm = np.array([[M11, M12, M13], [M12, M22, M23], [M13, M23, p3]])
    d1, d2, d3 = qd
    C = np.array([
        [-p4 * s2 * d2 - p5 * s3 * d3 - p6 * s23 * (d2 + d3),
         -(p4 * s2 + p6 * s23) * (d1 + d2) - (p5 * s3 + p6 * s23) * d3,
         -(p5 * s3 + p6 * s23) * (d1 + d2 + d3)],
        [(p4 * s2 + p6 * s23) * d1 - p5 * s3 * d3, -p5 * s3 * d3, -p5 * s3 * (d1 + d2 + d3)],
        [(p5 * s3 + p6 * s23) * d1 + p5 * s3 * d2, p5 * s3 * (d1 + d2), 0.0],
    ])
    c1, c12, c123 = np.cos(q[0]), np.cos(q[0] + q[1]), np.cos(q[0] + q[1] + q[2])
    G = g * np.array([
        (m1 / 2 + m2 + m3 + M) * l1 * c1 + (m2 / 2 + m3 + M) * l2 * c12 + (m3 / 2 + M) * l3 * c123,
        (m2 / 2 + m3 + M) * l2 * c12 + (m3 / 2 + M) * l3 * c123,
        (m3 / 2 + M) * l3 * c123,
    ])
    return Mm, C, G


def test_closed_form_3r_equations():
    rng = np.random.default_rng(7)
    for _ in range(10):
        arm = random_arm(rng, 3)
        q, qd, qdd = random_states(rng, 100, 3)
        tau = arm.inverse_dynamics(q, qd, qdd)
        for k in range(len(q)):
            Mm, C, G = closed_form_3r(arm, q[k], qd[k])
            np.testing.assert_allclose(tau[k], Mm @ qdd[k] + C @ qd[k] + G, atol=1e-9, rtol=0)
            np.testing.assert_allclose(arm.mass_matrix(q[k]), Mm, atol=1e-10, rtol=0)
            np.testing.assert_allclose(arm.static_torques(q[k]), G, atol=1e-10, rtol=0)


def test_coriolis_form_is_skew_consistent():
    """Mdot - 2C is skew-symmetric for the Christoffel C of ERRATA sec. 5 (checks the typed formulas)."""
    rng = np.random.default_rng(8)
    arm = random_arm(rng, 3)
    q, qd, _ = random_states(rng, 20, 3)
    h = 1e-6
    for k in range(len(q)):
        plus, minus = closed_form_3r(arm, q[k] + h * qd[k], qd[k]), closed_form_3r(arm, q[k] - h * qd[k], qd[k])
        Mdot = (plus[0] - minus[0]) / (2 * h)
        S = Mdot - 2 * closed_form_3r(arm, q[k], qd[k])[1]
        np.testing.assert_allclose(S, -S.T, atol=1e-6)


def thesis_printed_torques(arm: PlanarArm, q, qd, qdd, tau1_c23: bool = True):
    """The thesis's printed closed forms, term by term as printed: (2-34) tau3, (2-36) tau2, (2-37) tau1.

    ``tau1_c23=True`` keeps the printed c23 in the -(m3/2+M) l1 l3 c23 W123 term of (2-37);
    False reads it as s23 (the erratum).
    """
    (l1, l2, l3), (m1, m2, m3), M, g = arm.lengths, arm.masses, arm.payload, arm.gravity
    s2, s3, s23 = np.sin(q[1]), np.sin(q[2]), np.sin(q[1] + q[2])
    c2, c3, c23 = np.cos(q[1]), np.cos(q[2]), np.cos(q[1] + q[2])
    c1, c12, c123 = np.cos(q[0]), np.cos(q[0] + q[1]), np.cos(q[0] + q[1] + q[2])
    d1 = qd[0]
    a1, A12, A123 = qdd[0], qdd[0] + qdd[1], qdd[0] + qdd[1] + qdd[2]
    W12, W123 = (qd[0] + qd[1]) ** 2, (qd[0] + qd[1] + qd[2]) ** 2
    k3 = m3 / 2 + M
    tau3 = (m3 * l3**2 / 12 * A123 + k3 * l1 * l3 * a1 * c23 + k3 * l3 * g * c123 + k3 * l1 * l3 * d1**2 * s23
            + k3 * l2 * l3 * s3 * W12 + k3 * l2 * l3 * c3 * A12 + (m3 / 4 + M) * l3**2 * A123)  # (2-34)
    tau2 = (m2 * l2**2 / 12 * A12 + tau3 + m2 * l2**2 / 4 * A12 + m2 / 2 * l1 * l2 * a1 * c2
            + m2 / 2 * l1 * l2 * d1**2 * s2 + m2 / 2 * l2 * g * c12 + (m3 + M) * l1 * l2 * a1 * c2
            + (m3 + M) * l2 * g * c12 + (m3 + M) * l1 * l2 * d1**2 * s2 + (m3 + M) * l2**2 * A12
            - k3 * l2 * l3 * s3 * W123 + k3 * l2 * l3 * c3 * A123)  # (2-36)
    printed = c23 if tau1_c23 else s23
    tau1 = (m1 * l1**2 / 12 * a1 + tau2 + m1 / 4 * l1**2 * a1 + m1 / 2 * l1 * g * c1
            + m2 / 2 * l1 * l2 * c2 * A12 - m2 / 2 * l1 * l2 * s2 * W12 + m2 * l1**2 * a1 + m2 * l1 * g * c1
            + (m3 + M) * l1**2 * a1 + (m3 + M) * l1 * g * c1 + (m3 + M) * l1 * l2 * c2 * A12
            - (m3 + M) * l1 * l2 * s2 * W12 - k3 * l1 * l3 * printed * W123 + k3 * l1 * l3 * c23 * A123)  # (2-37)
    return np.array([tau1, tau2, tau3])


def test_thesis_printed_torques_and_the_c23_erratum():
    """(2-34) tau3 and (2-36) tau2 agree with the RNEA; (2-37) tau1 does only with c23 read as s23."""
    rng = np.random.default_rng(9)
    arm = PlanarArm([0.4, 0.35, 0.25], [4.0, 3.0, 2.0], 5.0)
    q, qd, qdd = random_states(rng, 200, 3)
    tau = arm.inverse_dynamics(q, qd, qdd)
    printed = np.array([thesis_printed_torques(arm, q[k], qd[k], qdd[k]) for k in range(len(q))])
    fixed = np.array([thesis_printed_torques(arm, q[k], qd[k], qdd[k], tau1_c23=False) for k in range(len(q))])
    np.testing.assert_allclose(printed[:, 1:], tau[:, 1:], atol=1e-9)
    np.testing.assert_allclose(fixed, tau, atol=1e-9)
    assert np.max(np.abs(printed[:, 0] - tau[:, 0])) > 1.0  # the printed c23 is wrong by N·m
    # the error is exactly -(m3/2 + M) l1 l3 (c23 - s23) W123
    (l1, _, l3), (_, _, m3), M = arm.lengths, arm.masses, arm.payload
    W123 = np.sum(qd, axis=1) ** 2
    s23, c23 = np.sin(q[:, 1] + q[:, 2]), np.cos(q[:, 1] + q[:, 2])
    np.testing.assert_allclose(printed[:, 0] - tau[:, 0], -(m3 / 2 + M) * l1 * l3 * (c23 - s23) * W123, atol=1e-9)
    # at rest the printed equations are right (ERRATA sec. 4)
    z = np.zeros_like(q)
    rest = np.array([thesis_printed_torques(arm, q[k], z[k], z[k]) for k in range(len(q))])
    np.testing.assert_allclose(rest, arm.static_torques(q), atol=1e-10)


def test_static_torques_equal_rnea_at_rest_batched():
    rng = np.random.default_rng(10)
    arm = random_arm(rng, 4)
    q = rng.uniform(-np.pi, np.pi, (7, 11, 4))
    z = np.zeros_like(q)
    assert arm.static_torques(q).shape == (7, 11, 4)
    np.testing.assert_allclose(arm.static_torques(q), arm.inverse_dynamics(q, z, z), atol=1e-10)
    np.testing.assert_allclose(arm.static_torques(q), arm.gravity_torques(q))


def _pin_gravity(model, q: np.ndarray) -> np.ndarray:
    data = model.createData()
    return np.array([pin.computeGeneralizedGravity(model, data, qk) for qk in q])


@pytest.mark.parametrize("n", [1, 2, 3, 4, 5])
def test_vectorised_static_torques_equal_rnea_at_rest_to_1e12(n):
    """The vectorised kernel (polynomial cosine) against Pinocchio's gravity torques and our numpy RNEA at rest.

    Measure: |tau_i - ref_i| <= 1e-12 * s_i, with s_i = sum_{j >= i} |k_j| the torque of joint i with the
    arm horizontal (taken from Pinocchio at q = 0): the scale of tau_i, which stays meaningful where
    tau_i itself crosses zero (a plain relative error is unbounded there for any implementation)."""
    from dynamics._kernels import BLOCK

    rng = np.random.default_rng(500 + n)
    for _ in range(4):
        arm = random_arm(rng, n)
        model = pinocchio_model(arm)
        scale = np.abs(_pin_gravity(model, np.zeros((1, n)))[0])
        q = rng.uniform(-np.pi, np.pi, (3 * BLOCK + 17, n))  # several blocks and a partial one
        ours = arm.static_torques(q)
        ref = _pin_gravity(model, q)
        z = np.zeros_like(q)
        rnea = arm.inverse_dynamics(q, z, z)
        assert np.max(np.abs(ours - ref) / scale) <= 1e-12
        assert np.max(np.abs(ours - rnea) / scale) <= 1e-12


@pytest.mark.parametrize("n", [1, 3, 5])
def test_static_torques_near_pi_keep_ulp_agreement(n):
    """Joint angles at and next to +-pi (cumulative angles near multiples of pi): ulp-level agreement with Pinocchio.

    Bound: 4 (n + 1) eps * s_i (s_i as above): the cumulative angle phi_j carries up to j roundings of
    ulp(j pi) and the cosine 1 ulp, each term is at most |k_j|."""
    rng = np.random.default_rng(600 + n)
    arm = random_arm(rng, n)
    model = pinocchio_model(arm)
    scale = np.abs(_pin_gravity(model, np.zeros((1, n)))[0])
    eps = np.finfo(float).eps
    base = rng.choice([-np.pi, np.pi], (2000, n))
    tiny = rng.integers(-4, 5, (2000, n)) * np.spacing(np.pi) * rng.choice([1.0, 1e3, 1e6], (2000, 1))
    q = base + tiny
    err = np.abs(arm.static_torques(q) - _pin_gravity(model, q)) / scale
    assert np.max(err) <= 4 * (n + 1) * eps


def test_polynomial_cosine_within_one_ulp_of_libm():
    from dynamics._kernels import poly_cos_array

    rng = np.random.default_rng(7)
    x = np.concatenate([
        rng.uniform(-6 * np.pi, 6 * np.pi, 200_000),
        np.pi + np.arange(-2000, 2001) * np.spacing(np.pi), -np.pi + np.arange(-2000, 2001) * 1e-9,
        np.arange(-24, 25) * (np.pi / 2) + rng.uniform(-1e-6, 1e-6, 49),  # near the zeros and the quadrant edges
        np.arange(-24, 25) * (np.pi / 4), [0.0, -0.0, 1e-300, 5e-324]])
    ours = poly_cos_array(x, np.empty_like(x))
    ref = np.cos(x)
    assert np.max(np.abs(ours - ref) / np.spacing(np.abs(ref))) <= 1.0


def test_parallel_static_torques_equal_serial_exactly(monkeypatch):
    from dynamics import _kernels
    from dynamics._kernels import _static_parallel, _static_serial

    monkeypatch.setattr(_kernels, "PARALLEL_MIN", 1 << 12)
    rng = np.random.default_rng(8)
    arm = random_arm(rng, 3)
    q = rng.uniform(-np.pi, np.pi, ((1 << 16) + 300, 3))
    k = arm.gravity_coefficients()
    a = _static_serial(q, k, np.empty_like(q))
    b = _static_parallel(q, k, np.empty_like(q))
    assert np.array_equal(a, b)
    assert np.array_equal(arm.static_torques(q), a)  # large batches take the parallel path


def test_one_row_static_torques_equal_the_batched_kernel_bit_for_bit():
    """The row kernel the compiled validity calls and the batched kernel are the same arithmetic."""
    from dynamics._kernels import static_torques_row

    rng = np.random.default_rng(12)
    for n in (1, 2, 3, 5):
        arm = random_arm(rng, n)
        q = np.concatenate([rng.uniform(-np.pi, np.pi, (200, n)), np.full((2, n), np.pi), np.full((2, n), -np.pi)])
        k = arm.gravity_coefficients()
        batched = arm.static_torques(q)
        rows = np.array([static_torques_row(np.ascontiguousarray(r), k, np.empty(n)) for r in q])
        assert np.array_equal(rows, batched)


def test_mass_matrix_spd_and_forward_dynamics_inverts():
    rng = np.random.default_rng(11)
    for n in (1, 2, 3, 5):
        arm = random_arm(rng, n)
        q, qd, qdd = random_states(rng, 300, n)
        Mm = arm.mass_matrix(q)
        np.testing.assert_allclose(Mm, np.swapaxes(Mm, -1, -2), atol=1e-12)
        assert np.all(np.linalg.eigvalsh(Mm) > 0)
        tau = arm.inverse_dynamics(q, qd, qdd)
        np.testing.assert_allclose(arm.forward_dynamics(q, qd, tau), qdd, atol=1e-8)


def test_casadi_form_equals_numpy():
    rng = np.random.default_rng(12)
    for n in (2, 3, 4):
        arm = random_arm(rng, n)
        f = inverse_dynamics_function(arm)
        q, qd, qdd = random_states(rng, 50, n)
        out = np.array(f(q.T, qd.T, qdd.T)).T  # CasADi maps over columns
        np.testing.assert_allclose(out, arm.inverse_dynamics(q, qd, qdd), atol=1e-10)
        import casadi as ca

        qs = ca.SX.sym("q", n)
        g = ca.Function("g", [qs], [static_torques_expr(arm, qs)])
        np.testing.assert_allclose(np.array(g(q.T)).T, arm.static_torques(q), atol=1e-10)


def test_kinematics_hanging_and_tip():
    arm = PlanarArm([0.4, 0.35, 0.25], [4, 3, 2], 5.0)
    pts = arm.joint_positions(np.deg2rad([-90, 0, 0]))
    np.testing.assert_allclose(pts, [[0, 0], [0, -0.4], [0, -0.75], [0, -1.0]], atol=1e-12)
    np.testing.assert_allclose(arm.static_torques(np.deg2rad([-90, 0, 0])), 0, atol=1e-12)
    q = np.deg2rad([30, -60, 45])
    phi = np.cumsum(q)
    np.testing.assert_allclose(arm.tip(q), [np.sum(np.array(arm.lengths) * np.cos(phi)),
                                            np.sum(np.array(arm.lengths) * np.sin(phi))])


@pytest.mark.parametrize("bad", [dict(lengths=[0.4, -1], masses=[1, 1]), dict(lengths=[0.4, 1], masses=[1]),
                                 dict(lengths=[1], masses=[0]), dict(lengths=[], masses=[])])
def test_arm_rejects_bad_parameters(bad):
    with pytest.raises(ValueError):
        PlanarArm(**bad)


def test_the_cosine_fma_rounds_once():
    """dynamics._kernels.fma is a fused multiply-add: (1 + 2^-30)(1 - 2^-30) - 1 = -2^-60 exactly, where the
    product rounded first gives 0 (closed form)."""
    import numba

    from dynamics._kernels import fma

    f = numba.njit(lambda a, b, c: fma(a, b, c))
    a, b = 1.0 + 2.0**-30, 1.0 - 2.0**-30
    assert a * b - 1.0 == 0.0
    assert f(a, b, -1.0) == -(2.0**-60)
    assert f(3.0, 0.5, 0.25) == 1.75

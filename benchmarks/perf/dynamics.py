"""``liftbench perf dynamics``: configurations per second of the batched dynamics against Pinocchio.

Pinocchio (``pip install pin``, part of the test extra) is the reference a user would otherwise
pick; it is called per configuration from Python, as a user would loop over a batch.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from benchmarks.scenarios import load_scenario
from dynamics.arm import PlanarArm


def _rates(fns: list[tuple[Callable[[], object], int]], min_time_s: float = 0.2, turn_s: float = 0.02) -> list[float]:
    """Configurations per second of each ``fn`` (which handles ``count`` configurations), best of its calls.

    The functions take turns, round after round, until each has run ``min_time_s`` in all and every one
    3 turns; a turn calls its function again and again for ``turn_s``. A ratio of two of them is then
    measured in the same phases of a shared machine (this VM's speed changes by up to 2x from minute to
    minute), not one before the other, and a fast function gets as many calls as a slow one gets time
    (``grid._interleaved_best`` times one call per turn, after a garbage collection: right for runs of
    seconds, not for the 10 us of a 10^3 batch).
    """
    best = [np.inf] * len(fns)
    total = [0.0] * len(fns)
    turns = 0
    while min(total) < min_time_s or turns < 3:
        for i, (fn, _) in enumerate(fns):
            spent = 0.0
            while spent < turn_s or spent == 0.0:
                t0 = time.perf_counter()
                fn()
                dt = time.perf_counter() - t0
                best[i] = min(best[i], dt)
                spent += dt
            total[i] += spent
        turns += 1
    return [count / b for (_, count), b in zip(fns, best, strict=True)]


def _against(ours: Callable[[], object], size: int, ref: Callable[[], object] | None,
             ref_n: int) -> tuple[float, float]:
    """(ours, reference) configurations per second, measured interleaved; the reference nan without one."""
    if ref is None:
        return _rates([(ours, size)])[0], float("nan")
    a, b = _rates([(ours, size), (ref, ref_n)])
    return a, b


def pinocchio_model(arm: PlanarArm):
    import pinocchio as pin

    model = pin.Model()
    parent = 0
    for i, (L, m) in enumerate(zip(arm.lengths, arm.masses, strict=True)):
        offset = 0.0 if i == 0 else arm.lengths[i - 1]
        parent = model.addJoint(parent, pin.JointModelRZ(), pin.SE3(np.eye(3), np.array([offset, 0, 0])), f"j{i}")
        inertia = pin.Inertia(m, np.array([L / 2, 0, 0]), np.diag([0, m * L**2 / 12, m * L**2 / 12]))
        if i == arm.n - 1 and arm.payload > 0:
            inertia = inertia + pin.Inertia(arm.payload, np.array([L, 0, 0]), np.zeros((3, 3)))
        model.appendBodyToJoint(parent, inertia, pin.SE3.Identity())
    model.gravity.linear = np.array([0.0, -arm.gravity, 0.0])
    return model


def perf_dynamics(quick: bool = False) -> list[dict]:
    """Rows: (what, batch, ours configs/s, pinocchio configs/s, ratio)."""
    arm = load_scenario("thesis-lift").arm
    rng = np.random.default_rng(0)
    try:
        import pinocchio as pin
    except ImportError:
        pin = None
    rows = []
    sizes = [10**3, 10**4] if quick else [10**3, 10**4, 10**5, 10**6]
    ref_n = 2000 if quick else 20000
    qr, vr, ar = (rng.uniform(-np.pi, np.pi, (ref_n, arm.n)) for _ in range(3))
    loop_gravity = loop_rnea = None
    if pin is not None:
        model = pinocchio_model(arm)
        data = model.createData()

        def loop_gravity():
            for k in range(ref_n):
                pin.computeGeneralizedGravity(model, data, qr[k])

        def loop_rnea():
            for k in range(ref_n):
                pin.rnea(model, data, qr[k], vr[k], ar[k])

    for size in sizes:
        q, qd, qdd = (rng.uniform(-np.pi, np.pi, (size, arm.n)) for _ in range(3))
        ours_static, ref_static = _against(lambda q=q: arm.static_torques(q), size, loop_gravity, ref_n)
        ours_rnea, ref_rnea = _against(lambda q=q, qd=qd, qdd=qdd: arm.inverse_dynamics(q, qd, qdd), size,
                                       loop_rnea, ref_n)
        rows.append(dict(section="dynamics", case="static_torques", size=size, ours_per_s=ours_static,
                         reference="pinocchio computeGeneralizedGravity loop", reference_per_s=ref_static,
                         ratio=ours_static / ref_static))
        rows.append(dict(section="dynamics", case="inverse_dynamics", size=size, ours_per_s=ours_rnea,
                         reference="pinocchio rnea loop", reference_per_s=ref_rnea, ratio=ours_rnea / ref_rnea))
    return rows


def format_dynamics(rows: list[dict]) -> str:
    """The dynamics section as a table."""
    from benchmarks.perf.common import _fmt

    lines = ["[dynamics] thesis-lift arm: configurations per second, batched numpy vs Pinocchio per configuration",
             f"  {'case':<18} {'batch':>8} {'ours /s':>10} {'reference':<40} {'ref /s':>10} {'ratio':>8}"]
    for r in rows:
        lines.append(f"  {r['case']:<18} {r['size']:>8.0e} {_fmt(r['ours_per_s']):>10} {r['reference']:<40} "
                     f"{_fmt(r['reference_per_s']):>10} {_fmt(r['ratio']):>8}")
    return "\n".join(lines)


if __name__ == "__main__":
    for r in perf_dynamics():
        print(r)

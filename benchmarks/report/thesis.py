"""``liftbench thesis``: the seed's worked examples, reproduced, as tables and figures.

What it writes into ``--out DIR`` (default ``results/thesis``):

- ``dijkstra_3x3.csv`` / ``.md``: the search trace of thesis sec. 2.2 (figure 2.3, steps 1-10):
  per step the selected node, its children, the OPEN list and the CLOSE list, each entry written
  as the thesis does, ``node_parent cost`` (``3_S 1``), by the same kernel the planners use.
- ``fig2_5.png`` / ``fig2_6.png``: the searched cells of a 2-D shortest path without and with an
  obstacle, shaded by cost-to-come (darker: nearer the start), as the thesis's figures 2.5 / 2.6.
- ``bspline_example.md``: the three-control-point order-3 example of sec. 2.3.1 (knots
  0,0,0,1,1,1 and P(u) = (1-u)^2 P0 + 2u(1-u) P1 + u^2 P2), checked numerically.
- ``fig2_8.png`` / ``fig2_9.png`` and ``bspline_errors.csv``: y = sin x on [0, pi] with 5 control
  points and y = cos x with 10, orders 3 (green) and 4 (blue) against the true curve (red), the
  thesis's colours; with the max errors.
- ``torque_check.csv`` / ``.md``: the thesis's printed closed-form torques (2-34) tau3, (2-36)
  tau2, (2-37) tau1 against liftbench's corrected RNEA on random states, printed and with the
  c23 -> s23 erratum of (2-37) applied (ERRATA sec. 3).
- ``thesis.md``: all tables in one page.

The printed closed forms below (:func:`thesis_printed_torques`) are a copy of the thesis's
equations as typed, errors included, used only for this report; liftbench's dynamics never use
them.
"""

from __future__ import annotations

import argparse
import csv
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.errors import LiftbenchError
from dynamics.arm import PlanarArm

# --------------------------------------------------------------------------- torque equations


def thesis_printed_torques(
    arm: PlanarArm, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, tau1_c23: bool = True
) -> np.ndarray:
    """The thesis's PRINTED closed forms of the 3R arm's joint torques, term by term as printed.

    (2-34) tau3, (2-36) tau2, (2-37) tau1, for report purposes only (ERRATA sec. 3): the printed
    tau1 has ``c23`` where ``s23`` belongs in its -(m3/2 + M) l1 l3 c23 W123 term.

    Args:
        arm: a 3-link :class:`PlanarArm`.
        q, qd, qdd: (..., 3) joint angles rad, rates rad/s, accelerations rad/s^2.
        tau1_c23: True keeps the printed c23 in (2-37); False reads it as s23 (the erratum).

    Returns:
        (..., 3) torques tau1, tau2, tau3 in N·m.
    """
    if arm.n != 3:
        raise ValueError(f"the thesis's closed forms are for a 3-link arm, got n = {arm.n}")
    q, qd, qdd = (np.asarray(a, dtype=float) for a in (q, qd, qdd))
    (l1, l2, l3), (m1, m2, m3), M, g = arm.lengths, arm.masses, arm.payload, arm.gravity
    q1, q2, q3 = q[..., 0], q[..., 1], q[..., 2]
    s2, s3, s23 = np.sin(q2), np.sin(q3), np.sin(q2 + q3)
    c2, c3, c23 = np.cos(q2), np.cos(q3), np.cos(q2 + q3)
    c1, c12, c123 = np.cos(q1), np.cos(q1 + q2), np.cos(q1 + q2 + q3)
    d1 = qd[..., 0]
    a1 = qdd[..., 0]
    A12, A123 = qdd[..., 0] + qdd[..., 1], qdd[..., 0] + qdd[..., 1] + qdd[..., 2]
    W12, W123 = (qd[..., 0] + qd[..., 1]) ** 2, (qd[..., 0] + qd[..., 1] + qd[..., 2]) ** 2
    k3 = m3 / 2 + M
    tau3 = (
        m3 * l3**2 / 12 * A123
        + k3 * l1 * l3 * a1 * c23
        + k3 * l3 * g * c123
        + k3 * l1 * l3 * d1**2 * s23
        + k3 * l2 * l3 * s3 * W12
        + k3 * l2 * l3 * c3 * A12
        + (m3 / 4 + M) * l3**2 * A123
    )  # (2-34)
    tau2 = (
        m2 * l2**2 / 12 * A12
        + tau3
        + m2 * l2**2 / 4 * A12
        + m2 / 2 * l1 * l2 * a1 * c2
        + m2 / 2 * l1 * l2 * d1**2 * s2
        + m2 / 2 * l2 * g * c12
        + (m3 + M) * l1 * l2 * a1 * c2
        + (m3 + M) * l2 * g * c12
        + (m3 + M) * l1 * l2 * d1**2 * s2
        + (m3 + M) * l2**2 * A12
        - k3 * l2 * l3 * s3 * W123
        + k3 * l2 * l3 * c3 * A123
    )  # (2-36)
    printed = c23 if tau1_c23 else s23
    tau1 = (
        m1 * l1**2 / 12 * a1
        + tau2
        + m1 / 4 * l1**2 * a1
        + m1 / 2 * l1 * g * c1
        + m2 / 2 * l1 * l2 * c2 * A12
        - m2 / 2 * l1 * l2 * s2 * W12
        + m2 * l1**2 * a1
        + m2 * l1 * g * c1
        + (m3 + M) * l1**2 * a1
        + (m3 + M) * l1 * g * c1
        + (m3 + M) * l1 * l2 * c2 * A12
        - (m3 + M) * l1 * l2 * s2 * W12
        - k3 * l1 * l3 * printed * W123
        + k3 * l1 * l3 * c23 * A123
    )  # (2-37)
    return np.stack([tau1, tau2, tau3], axis=-1)


@dataclass(frozen=True)
class TorqueCheckRow:
    """One line of the torque check: a joint, one reading of the printed equations.

    Attributes:
        joint: 1, 2 or 3.
        equation: the thesis's equation number.
        reading: "printed" or "erratum applied" (c23 -> s23 in (2-37)).
        state: "moving" (random q, qd, qdd) or "at rest" (qd = qdd = 0).
        max_abs_diff_Nm: max |tau_thesis - tau_RNEA| over the states, N·m.
        max_abs_tau_Nm: max |tau_RNEA| over the states (scale), N·m.
    """

    joint: int
    equation: str
    reading: str
    state: str
    max_abs_diff_Nm: float
    max_abs_tau_Nm: float


def torque_check(arm: PlanarArm | None = None, n_states: int = 2000, seed: int = 0) -> list[TorqueCheckRow]:
    """The thesis's printed torques against the corrected RNEA on random states (ERRATA sec. 1 ranges).

    States: q in [-pi, pi], qd in [-3, 3] rad/s, qdd in [-5, 5] rad/s^2, for the thesis-lift arm
    (0.4, 0.35, 0.25 m; 4, 3, 2 kg; 5 kg payload) unless ``arm`` is given.
    """
    arm = arm or PlanarArm([0.4, 0.35, 0.25], [4.0, 3.0, 2.0], 5.0, 9.81)
    rng = np.random.default_rng(seed)
    q = rng.uniform(-np.pi, np.pi, (n_states, 3))
    qd = rng.uniform(-3, 3, (n_states, 3))
    qdd = rng.uniform(-5, 5, (n_states, 3))
    rows: list[TorqueCheckRow] = []
    eqs = ("(2-37)", "(2-36)", "(2-34)")
    z = np.zeros_like(q)
    for state, (v, a) in (("moving", (qd, qdd)), ("at rest", (z, z))):
        tau = arm.inverse_dynamics(q, v, a)
        for reading, c23 in (("printed", True), ("erratum applied", False)):
            th = thesis_printed_torques(arm, q, v, a, tau1_c23=c23)
            for j in range(3):
                rows.append(
                    TorqueCheckRow(
                        j + 1,
                        eqs[j],
                        reading,
                        state,
                        float(np.max(np.abs(th[:, j] - tau[:, j]))),
                        float(np.max(np.abs(tau[:, j]))),
                    )
                )
    return rows


# --------------------------------------------------------------------------- B-splines


def bspline_three_point_example() -> dict[str, Any]:
    """The sec. 2.3.1 example: 3 control points, order 3, against its printed closed forms.

    Returns:
        dict with the knots, the max deviation of each basis function from the printed
        (1-u)^2, 2u(1-u), u^2 over u in [0, 1], and of the curve from the printed P(u) for
        sample control points.
    """
    from planners.bspline import BSplineCurve

    P = np.array([[0.0, 0.0], [1.0, 2.0], [3.0, 1.0]])
    curve = BSplineCurve(P, 3)
    u = np.linspace(0.0, 1.0, 1001)
    N = curve.basis(u)
    printed = np.stack([(1 - u) ** 2, 2 * u * (1 - u), u**2], axis=1)
    Pu = (1 - u)[:, None] ** 2 * P[0] + (2 * u * (1 - u))[:, None] * P[1] + (u**2)[:, None] * P[2]
    return {
        "control_points": P,
        "knots": curve.knots,
        "basis_max_diff": np.max(np.abs(N - printed), axis=0),
        "curve_max_diff": float(np.max(np.abs(curve(u) - Pu))),
        "partition_of_unity_max_diff": float(np.max(np.abs(N.sum(axis=1) - 1))),
    }


@dataclass(frozen=True)
class BSplineExample:
    """One curve of figures 2.8 / 2.9.

    Attributes:
        figure: "2.8" or "2.9".
        function: "sin" or "cos".
        n_control: number of control points.
        order: k (degree k - 1).
        reading: "control points on the curve" (sec. 2.3.1: the n control points are samples of
            the function, the curve approximates them) or "least-squares fit" (sec. 2.3.2: n control
            points fitted to 50 samples with chord-length parameters).
        max_error: max over the curve of |y(u) - f(x(u))| (the curve is parametric (x(u), y(u))).
        curve: (m, 2) points of the curve, for the figure.
        control_points: (n, 2).
    """

    figure: str
    function: str
    n_control: int
    order: int
    reading: str
    max_error: float
    curve: np.ndarray
    control_points: np.ndarray


FIGURE_EXAMPLES: tuple[tuple[str, str, int], ...] = (("2.8", "sin", 5), ("2.9", "cos", 10))
FIT_SAMPLES = 50


def bspline_examples(samples: int = 2001) -> list[BSplineExample]:
    """Figures 2.8 (y = sin x, 5 control points) and 2.9 (y = cos x, 10), orders 3 and 4, both readings."""
    from planners.bspline import BSplineCurve

    out = []
    for fig, fname, n in FIGURE_EXAMPLES:
        f = getattr(np, fname)
        x = np.linspace(0.0, np.pi, n)
        P = np.column_stack([x, f(x)])
        xs = np.linspace(0.0, np.pi, FIT_SAMPLES)
        for k in (3, 4):
            for reading, curve in (
                ("control points on the curve", BSplineCurve(P, k)),
                ("least-squares fit", BSplineCurve.fit(np.column_stack([xs, f(xs)]), n, k)),
            ):
                pts = curve.sample(samples)
                err = float(np.max(np.abs(pts[:, 1] - f(pts[:, 0]))))
                out.append(BSplineExample(fig, fname, n, k, reading, err, pts, curve.control_points))
    return out


def plot_bspline_figure(examples: Sequence[BSplineExample], figure: str, path: str | Path) -> Path:
    """Figure 2.8 or 2.9: one panel per reading; order 3 green, order 4 blue, true curve red."""
    from benchmarks.report.figures import plt, save

    ex = [e for e in examples if e.figure == figure]
    if not ex:
        raise ValueError(f"no B-spline example for figure {figure}")
    fname, n = ex[0].function, ex[0].n_control
    f = getattr(np, fname)
    readings = list(dict.fromkeys(e.reading for e in ex))
    fig, axes = plt.subplots(1, len(readings), figsize=(5.2 * len(readings), 3.8), sharey=True)
    axes = np.atleast_1d(axes)
    x = np.linspace(0, np.pi, 400)
    for ax, reading in zip(axes, readings, strict=True):
        ax.plot(x, f(x), color="red", lw=2.2, label=f"y = {fname} x")
        for e in (e for e in ex if e.reading == reading):
            color = "green" if e.order == 3 else "blue"
            ax.plot(
                e.curve[:, 0],
                e.curve[:, 1],
                color=color,
                lw=1.6,
                ls="--" if e.order == 4 else "-",
                label=f"order {e.order} (max error {e.max_error:.3g})",
            )
        cp = next(e.control_points for e in ex if e.reading == reading)
        which = "" if "curve" in reading else " of order 3"
        ax.plot(cp[:, 0], cp[:, 1], "o:", color="0.35", ms=4, lw=0.8, label=f"{n} control points{which}")
        ax.set_title(
            reading + (" (sec. 2.3.1)" if "curve" in reading else f" (sec. 2.3.2, {FIT_SAMPLES} samples)"),
            fontsize=10,
        )
        ax.set_xlabel("x (rad)")
        ax.set_xlim(-0.05, np.pi + 0.05)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="lower center" if fname == "sin" else "lower left")
    axes[0].set_ylabel("y")
    fig.suptitle(f"Thesis figure {figure}: B-spline curves with {n} control points, y = {fname} x on [0, π]")
    fig.tight_layout()
    return save(fig, path)


# --------------------------------------------------------------------------- Dijkstra 3x3


def _entry(e: Sequence[Any] | None) -> str:
    """A trace entry [node, parent, cost] in the thesis's notation: ``node_parent cost``."""
    if e is None:
        return ""
    node, parent, cost = e
    return f"({node}, {_num(cost)})" if parent is None else f"({node}_{parent}, {_num(cost)})"


def _num(c: float) -> str:
    return f"{int(c)}" if float(c).is_integer() else f"{c:g}"


def dijkstra_3x3_trace() -> dict[str, Any]:
    """Run the thesis's 3x3 example (figure 2.3) on liftbench's search kernel, with its trace.

    Returns:
        dict in the layout of ``tests/data/dijkstra_3x3.json``: ``steps`` (each with
        ``select``, ``children``, ``open``, ``close`` as lists of [node, parent, cost], the last
        one with ``goal_reached``), ``path`` (node labels) and ``cost``.
    """
    try:
        from planners.grid import grid2d
    except ImportError as exc:  # the grid planners are part of liftbench; this is a broken install
        raise LiftbenchError(f"the 2-D grid examples need planners.grid.grid2d: {exc}") from exc
    res = grid2d.thesis_3x3()
    if res.trace is None:
        raise LiftbenchError("the 3x3 search returned no trace")
    path = [grid2d.THESIS_3X3_ROWS[int(r)][int(c)] for r, c in res.path]
    cost = float(res.cost)
    return {"steps": res.trace, "path": path, "cost": int(cost) if cost.is_integer() else cost}


def trace_rows(trace: dict[str, Any]) -> list[dict[str, str]]:
    """One row per step: step, select, children, OPEN, CLOSE in the thesis's notation."""
    rows = []
    for i, st in enumerate(trace["steps"], start=1):
        sel = _entry(st["select"])
        if st.get("goal_reached"):
            sel += " => goal selected, search ends"
        rows.append(
            {
                "step": str(i),
                "select": sel,
                "children": ", ".join(_entry(e) for e in st.get("children", [])),
                "OPEN": ", ".join(_entry(e) for e in st.get("open", [])),
                "CLOSE": ", ".join(_entry(e) for e in st.get("close", [])),
            }
        )
    return rows


# --------------------------------------------------------------------------- writing


def _markdown_table(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(lines)


def _write_csv(path: Path, header: Sequence[str], rows: Sequence[Sequence[Any]]) -> Path:
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(header)
        w.writerows(rows)
    return path


LATTICE_SCENARIO = "heavy-lift"


def write_thesis(out_dir: str | Path, fmt: str = "png", lattice_resolution_deg: float = 5.0) -> list[Path]:
    """Run every worked example and write its tables and figures into ``out_dir``.

    Besides the thesis's own examples it draws the figures 2.5 / 2.6 picture on the arm's 3-D
    joint lattice (``lattice_search.<fmt>``: slices through the nodes dijkstra, astar and
    modified_dijkstra touched on the heavy-lift scenario at ``lattice_resolution_deg``).

    Returns:
        the files written.
    """
    from benchmarks.report import search_plots as plots

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files: list[Path] = []
    md: list[str] = [
        "# The thesis's worked examples, reproduced by liftbench",
        "",
        "Written by `liftbench thesis`. Thesis: seed section 2 (chapter 2).",
        "",
    ]

    # 3x3 Dijkstra
    trace = dijkstra_3x3_trace()
    rows = trace_rows(trace)
    header = ["step", "select", "children", "OPEN", "CLOSE"]
    files.append(_write_csv(out / "dijkstra_3x3.csv", header, [[r[h] for h in header] for r in rows]))
    table = _markdown_table(header, [[r[h] for h in header] for r in rows])
    path_str = " -> ".join(trace["path"])
    text = (
        "## Dijkstra on the 3x3 grid (sec. 2.2, figure 2.3)\n\n"
        "Grid `S 1 4 / 2 3 6 / 5 7 G`, 8 neighbours, every step cost 1. An entry `(n_p, c)` is node n "
        "reached from parent p at cost-to-come c. Ties in OPEN are taken by (cost, node number).\n\n"
        f"{table}\n\nShortest path: {path_str}, cost {_num(trace['cost'])}.\n"
    )
    (out / "dijkstra_3x3.md").write_text(text, encoding="utf-8")
    files.append(out / "dijkstra_3x3.md")
    md.append(text)

    # figures 2.5 / 2.6
    for fig_no in ("2.5", "2.6"):
        p = plots.plot_grid2d_search(fig_no, out / f"fig{fig_no.replace('.', '_')}.{fmt}")
        files.append(p)
    md.append(
        "## Figures 2.5 and 2.6: the cells Dijkstra searched\n\n"
        "The seed describes the figures (a grid without and with an obstacle, searched cells coloured by "
        "cost-to-come, darker nearer the start) but not their sizes: these are 20 x 20 stand-ins "
        "(planners.grid.grid2d.thesis_figure_grid).\n\n"
        f"![figure 2.5](fig2_5.{fmt}) ![figure 2.6](fig2_6.{fmt})\n"
    )
    from benchmarks.scenarios import load_scenario

    files.append(
        plots.plot_lattice_search(
            load_scenario(LATTICE_SCENARIO),
            out / f"lattice_search.{fmt}",
            resolution_deg=lattice_resolution_deg,
        )
    )
    md.append(
        "## The same picture on the arm's joint lattice\n\n"
        f"{LATTICE_SCENARIO} at {lattice_resolution_deg:g} deg: slices at fixed q1 through the nodes each "
        "lattice planner touched, shaded by cost-to-come ((N·m)^2·rad); black nodes break a torque limit.\n\n"
        f"![lattice search](lattice_search.{fmt})\n"
    )

    # B-spline three-point example
    ex3 = bspline_three_point_example()
    knots = ", ".join(_num(t) for t in ex3["knots"])
    bmd = (
        "## The three-control-point B-spline (sec. 2.3.1)\n\n"
        f"Order 3, open-uniform knots (2-41): {knots} (thesis: 0, 0, 0, 1, 1, 1).\n\n"
        + _markdown_table(
            ["basis function", "printed form", "max deviation on [0, 1]"],
            [
                ["N_{0,3}(u)", "(1-u)^2", f"{ex3['basis_max_diff'][0]:.1e}"],
                ["N_{1,3}(u)", "2u(1-u)", f"{ex3['basis_max_diff'][1]:.1e}"],
                ["N_{2,3}(u)", "u^2", f"{ex3['basis_max_diff'][2]:.1e}"],
            ],
        )
        + f"\n\nP(u) = (1-u)^2 P0 + 2u(1-u) P1 + u^2 P2 for P = {ex3['control_points'].tolist()}: "
        f"max deviation {ex3['curve_max_diff']:.1e}; partition of unity to "
        f"{ex3['partition_of_unity_max_diff']:.1e}.\n"
    )
    (out / "bspline_example.md").write_text(bmd, encoding="utf-8")
    files.append(out / "bspline_example.md")
    md.append(bmd)

    # figures 2.8 / 2.9
    exs = bspline_examples()
    header = ["figure", "function", "control_points", "order", "reading", "max_error"]
    brow = [
        [e.figure, f"y = {e.function} x", e.n_control, e.order, e.reading, f"{e.max_error:.6g}"] for e in exs
    ]
    files.append(_write_csv(out / "bspline_errors.csv", header, brow))
    for fig_no in ("2.8", "2.9"):
        files.append(plot_bspline_figure(exs, fig_no, out / f"fig{fig_no.replace('.', '_')}.{fmt}"))
    md.append(
        "## Figures 2.8 and 2.9: B-spline curves of sin x and cos x\n\n"
        "Green: order 3; blue: order 4; red: the true curve (the thesis's colours). Max error = max over "
        "the curve of |y(u) - f(x(u))|. *Control points on the curve*: the n control points are samples "
        "of the function and the curve approximates them (sec. 2.3.1, where the figures are). "
        f"*Least-squares fit*: n control points fitted to {FIT_SAMPLES} samples (sec. 2.3.2). "
        "More control points fit better, as the thesis says.\n\n"
        + _markdown_table(header, brow)
        + f"\n\n![figure 2.8](fig2_8.{fmt}) ![figure 2.9](fig2_9.{fmt})\n"
    )

    # torque equations
    tc = torque_check()
    header = ["joint", "equation", "reading", "state", "max_abs_diff_Nm", "max_abs_tau_Nm"]
    trow = [
        [r.joint, r.equation, r.reading, r.state, f"{r.max_abs_diff_Nm:.3g}", f"{r.max_abs_tau_Nm:.4g}"]
        for r in tc
    ]
    files.append(_write_csv(out / "torque_check.csv", header, trow))
    tmd = (
        "## The torque equations: printed against corrected (sec. 2.1, ERRATA sec. 3)\n\n"
        "The thesis's printed closed forms (2-34) tau3, (2-36) tau2 and (2-37) tau1 against liftbench's "
        "recursive Newton-Euler (corrected equations, checked against Lagrange and Pinocchio in the tests) "
        "on 2000 random states of the thesis-lift arm (q in [-pi, pi], qd in [-3, 3] rad/s, "
        "qdd in [-5, 5] rad/s^2). *Erratum applied*: the c23 of the -(m3/2+M) l1 l3 c23 W123 term "
        "of (2-37) read as s23. At rest (qd = qdd = 0) the printed equations are right.\n\n"
        + _markdown_table(header, trow)
        + "\n"
    )
    (out / "torque_check.md").write_text(tmd, encoding="utf-8")
    files.append(out / "torque_check.md")
    md.append(tmd)

    (out / "thesis.md").write_text("\n".join(md), encoding="utf-8")
    files.append(out / "thesis.md")
    return files


def cmd_thesis(args: argparse.Namespace) -> int:
    """``liftbench thesis [--out DIR]``."""
    out = Path(getattr(args, "out", None) or "results/thesis")
    files = write_thesis(out)
    trace = dijkstra_3x3_trace()
    print(
        f"3x3 Dijkstra: selected {' '.join(s['select'][0] for s in trace['steps'])}; "
        f"path {' -> '.join(trace['path'])}, cost {_num(trace['cost'])}"
    )
    for e in bspline_examples(samples=801):
        if e.reading == "control points on the curve":
            print(
                f"fig {e.figure}: y = {e.function} x, {e.n_control} control points, order {e.order}: "
                f"max error {e.max_error:.4g}"
            )
    worst = {r.reading: r.max_abs_diff_Nm for r in torque_check() if r.joint == 1 and r.state == "moving"}
    print(
        f"torques: printed (2-37) tau1 off by up to {worst['printed']:.4g} N·m; "
        f"with c23 -> s23 {worst['erratum applied']:.2g} N·m"
    )
    print(f"wrote {len(files)} files to {out}")
    return 0

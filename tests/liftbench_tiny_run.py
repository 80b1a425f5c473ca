"""A tiny run directory made by the real runner, shared by the plot, OMPL-log and arena tests.

``tiny_run(base)`` runs (once per test process) a suite of the ``two-link`` scenario with a
payload sweep (two experiments), ``dijkstra`` at 15 deg (when the lattice planners are installed,
else the test planner ``test_straight``), the test planner ``test_detour`` (stochastic, two
progress samples) and ``test_anytime`` (from the plugin ``liftbench_anytime_plugin``: a seeded
sequence of improving detours over 0.3 s, like an anytime planner's progress), two seeds
each, through ``liftbench run`` in a subprocess.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

TESTS = Path(__file__).resolve().parent
PLUGIN = "liftbench_test_planners"
ANYTIME_PLUGIN = "liftbench_anytime_plugin"
_CACHE: dict[str, Path] = {}


def tiny_suite() -> str:
    """The suite's TOML text."""
    first = (
        '[[planners]]\nlabel = "dijkstra@15deg"\nplanner = "dijkstra"\n'
        "options = { resolution_deg = 15 }\n"
    )
    return (
        f'name = "tiny-plots"\nscenarios = ["two-link"]\nseeds = 2\ntime_limit_s = 20\n'
        f'plugins = ["{PLUGIN}", "{ANYTIME_PLUGIN}"]\n{first}'
        '[[planners]]\nlabel = "detour"\nplanner = "test_detour"\n'
        '[[planners]]\nlabel = "anytime"\nplanner = "test_anytime"\n'
        "[sweep]\npayload_kg = [0, 2]\n"
    )


def liftbench(*args: str, cwd: Path, timeout: float = 300) -> subprocess.CompletedProcess:
    """Run the liftbench CLI in a subprocess with the test planners importable; raise on failure."""
    exe = Path(sys.executable).with_name("liftbench")
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "benchmarks.cli"]
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(TESTS), os.environ.get("PYTHONPATH", "")]))
    env.pop("LIFTBENCH_PLUGINS", None)
    proc = subprocess.run([*cmd, *args], cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    if proc.returncode != 0:
        raise AssertionError(f"liftbench {' '.join(args)} -> {proc.returncode}\n{proc.stdout}\n{proc.stderr}")
    return proc


def tiny_run(base: Path) -> Path:
    """The run directory (made on the first call of this process, under ``base``)."""
    if "dir" not in _CACHE:
        base = Path(base)
        base.mkdir(parents=True, exist_ok=True)
        (base / "tiny.toml").write_text(tiny_suite())
        liftbench("run", "tiny.toml", "--out", "tiny-run", "--jobs", "2", cwd=base)
        _CACHE["dir"] = base / "tiny-run"
    return _CACHE["dir"]

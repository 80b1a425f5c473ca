"""``liftbench arena``: the Planner Arena server child dies with its parent even when the parent is SIGKILLed.

No browser needed: the test starts ``liftbench arena DIR --no-browser``, waits for the port, finds the
server child (its command line names the port), SIGKILLs the parent and checks that the child is gone.
"""

from __future__ import annotations

import importlib.util
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from liftbench_tiny_run import TESTS, tiny_run

from benchmarks.report import arena

pytestmark = pytest.mark.skipif(importlib.util.find_spec("plannerarena") is None,
                                reason="needs plannerarena (pip install plannerarena)")


def _server_pids(port: int) -> list[int]:
    """Pids of processes whose command line is the arena server on ``port``."""
    want = ["-m", "benchmarks.report.arena", "--serve", "--port", str(port)]
    pids = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            argv = (d / "cmdline").read_bytes().decode(errors="replace").split("\0")
        except OSError:
            continue
        if argv[1:1 + len(want)] == want:
            pids.append(int(d.name))
    return pids


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().split(")")[-1].split()[0] != "Z"
    except OSError:
        return False


@pytest.mark.slow  # the default suite must stay under 6 minutes on 2 cores
def test_arena_server_dies_when_its_parent_is_sigkilled(tmp_path_factory):
    run_dir = tiny_run(tmp_path_factory.getbasetemp() / "tiny-shared")
    port = arena.free_port()
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(TESTS), os.environ.get("PYTHONPATH", "")]))
    parent = subprocess.Popen([sys.executable, "-m", "benchmarks.cli", "arena", str(run_dir), "--no-browser",
                               "--port", str(port)], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                              env=env)
    children: list[int] = []
    try:
        assert arena.wait_for_port(port, parent, timeout_s=180), parent.communicate(timeout=30)[0]
        children = _server_pids(port)
        assert len(children) == 1 and _alive(children[0])
        parent.send_signal(signal.SIGKILL)
        assert parent.wait(timeout=30) == -signal.SIGKILL
        deadline = time.monotonic() + 30
        while _alive(children[0]) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not _alive(children[0]), "the Planner Arena server outlived its SIGKILLed parent"
        deadline = time.monotonic() + 20
        while not arena.port_free(port) and time.monotonic() < deadline:
            time.sleep(0.2)
        assert arena.port_free(port)
    finally:
        if parent.poll() is None:
            parent.kill()
            parent.wait(timeout=30)
        for pid in children:  # only the server this test started
            if _alive(pid):
                os.kill(pid, signal.SIGKILL)

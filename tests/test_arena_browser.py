"""``liftbench arena``: a tiny run shown in Planner Arena, driven by headless Chromium.

Skipped (with the reason) when Debian's chromium / chromium-driver, selenium or Planner Arena is
not installed; nothing downloads a browser. ``.ci/run`` installs chromium with apt.
"""

from __future__ import annotations

import contextlib
import importlib.util
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from liftbench_tiny_run import TESTS, tiny_run

from benchmarks.report import arena

pytestmark = pytest.mark.browser

_missing = [
    what
    for what, ok in (
        ("chromium (apt-get install chromium)", Path(arena.CHROMIUM).exists()),
        ("chromedriver (apt-get install chromium-driver)", Path(arena.CHROMEDRIVER).exists()),
        ("selenium (pip install selenium)", importlib.util.find_spec("selenium") is not None),
        ("plannerarena (pip install plannerarena)", importlib.util.find_spec("plannerarena") is not None),
    )
    if not ok
]
if _missing:
    pytest.skip("browser test needs " + ", ".join(_missing), allow_module_level=True)

from selenium.webdriver.common.by import By  # noqa: E402
from selenium.webdriver.support.ui import WebDriverWait  # noqa: E402


@pytest.fixture(scope="module")
def served(tmp_path_factory):
    """`liftbench arena DIR --no-browser --port P` running in the background."""
    run_dir = tiny_run(tmp_path_factory.getbasetemp() / "tiny-shared")
    port = arena.free_port()
    exe = Path(sys.executable).with_name("liftbench")
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "benchmarks.cli"]
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(TESTS), os.environ.get("PYTHONPATH", "")]))
    # output to a file, not a pipe: a pipe nobody reads until the process ends can fill and block the
    # process's next print (its "stopped" line after Ctrl-C), which would look like a hang
    out_path = tmp_path_factory.getbasetemp() / "arena-output.txt"
    out_file = open(out_path, "w", encoding="utf-8")
    # Ctrl-C in a terminal reaches a process whose SIGINT is at its default; a test process started in the
    # background by a non-interactive shell inherits SIGINT *ignored* (and Python then keeps ignoring it),
    # so the server is started through a launcher that restores the default first, then execs it
    argv = [*cmd, "arena", str(run_dir), "--no-browser", "--port", str(port)]
    launch = [sys.executable, "-c", "import os, signal, sys; signal.signal(signal.SIGINT, signal.SIG_DFL); "
              "os.execv(sys.argv[1], sys.argv[1:])", *argv]
    proc = subprocess.Popen(
        launch,
        stdout=out_file,
        stderr=subprocess.STDOUT,
        text=True,
        env=env,
    )
    proc.output_path = out_path
    try:
        ok = arena.wait_for_port(port, proc, timeout_s=180)
        if not ok:
            pytest.fail(f"liftbench arena did not serve port {port}: {out_path.read_text()[-3000:]}")
        yield proc, port, run_dir
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                proc.kill()
        out_file.close()


@pytest.fixture
def browser(tmp_path):
    """Headless Chromium; a screenshot and the page source go to tmp_path when the test fails."""
    driver = arena.headless_chromium(tmp_path / "profile")
    driver.failure_dir = tmp_path
    yield driver
    driver.quit()


@contextlib.contextmanager
def shot_on_failure(driver):
    try:
        yield
    except BaseException:
        shot = driver.failure_dir / "planner_arena_failure.png"
        with contextlib.suppress(Exception):  # the browser itself may be what failed
            driver.save_screenshot(str(shot))
            (driver.failure_dir / "page.html").write_text(driver.page_source)
            print(f"screenshot of the failing page: {shot}")
        raise


def _values(driver, css: str) -> list[str]:
    return [e.get_attribute("value") for e in driver.find_elements(By.CSS_SELECTOR, css)]


def test_planner_arena_shows_the_run(served, browser):
    _, port, run_dir = served
    from benchmarks.tables import read_table

    runs = read_table(run_dir / "runs.csv")
    with shot_on_failure(browser):
        _check_performance_tab(browser, port, runs)


def _check_performance_tab(browser, port, runs):
    browser.get(f"http://127.0.0.1:{port}")
    arena.wait_for_performance_plot(browser, timeout_s=120)
    problems = _values(browser, "#performance-problem option")
    assert problems == ["two-link:payload_kg=0", "two-link:payload_kg=2"]
    planners = _values(browser, "#performance-planners input[type=checkbox]")
    assert sorted(planners) == sorted(set(runs["label"]))
    attributes = _values(browser, "#performance-attribute option")
    for a in ("time", "solved", "status", "static cost", "dynamic cost", "min duration", "path length"):
        assert a in attributes, attributes
    imgs = browser.find_elements(By.CSS_SELECTOR, "#performance-plot img, #performance-plot svg")
    assert imgs and int(imgs[0].get_attribute("naturalWidth") or 0) > 100
    # another attribute redraws the plot
    arena.select_attribute(browser, "static cost")


def test_progress_tab_shows_the_anytime_planner(served, browser):
    _, port, _ = served
    with shot_on_failure(browser):
        _check_progress_tab(browser, port)


def _check_progress_tab(browser, port):
    browser.get(f"http://127.0.0.1:{port}")
    arena.wait_for_performance_plot(browser, timeout_s=120)
    browser.find_element(By.LINK_TEXT, "Progress").click()

    def drawn(d) -> bool:
        imgs = d.find_elements(By.CSS_SELECTOR, "#progress-plot img")
        return any(int(i.get_attribute("naturalWidth") or 0) > 0 for i in imgs)

    WebDriverWait(browser, 120).until(drawn)
    assert "best cost" in _values(browser, "#progress-attribute option")
    planners = _values(browser, "#progress-planners input[type=checkbox]")
    assert "anytime" in planners and "detour" in planners


def test_ctrl_c_stops_planner_arena(served):
    proc, port, _ = served
    status = _signal_state(proc.pid)
    proc.send_signal(signal.SIGINT)
    try:
        code = proc.wait(timeout=60)
    except subprocess.TimeoutExpired:
        pytest.fail(f"liftbench arena still running 60 s after Ctrl-C ({status}, test process: "
                    f"{_signal_state(os.getpid())}); its output:\n"
                    + proc.output_path.read_text(errors="replace")[-3000:])
    out = proc.output_path.read_text(errors="replace")
    assert code == 0, out[-3000:]
    assert f"Planner Arena: http://127.0.0.1:{port}" in out and "Planner Arena stopped" in out
    deadline = time.monotonic() + 20
    while _listening(port) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not _listening(port)  # the server child is gone too
    assert arena.port_free(port)


def _signal_state(pid: int) -> str:
    """The signal masks of a process (/proc/PID/status: blocked, ignored, caught), for failure messages."""
    try:
        lines = Path(f"/proc/{pid}/status").read_text().splitlines()
    except OSError:
        return "no /proc status"
    return ", ".join(x.replace("\t", " ") for x in lines if x.startswith(("SigBlk", "SigIgn", "SigCgt")))


def _listening(port: int) -> bool:
    try:
        with socket.create_connection(("127.0.0.1", port), timeout=1.0):
            return True
    except OSError:
        return False

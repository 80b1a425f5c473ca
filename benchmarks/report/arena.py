"""``liftbench arena DIR [--port P] [--no-browser]``: look at a run in Planner Arena.

Planner Arena (``pip install plannerarena``, a Shiny for Python app by OMPL's maintainers) shows
a benchmark database made by OMPL's own log parser: box plots of any attribute per planner,
progress curves of anytime planners, regressions across versions. This command

1. writes the run directory's OMPL logs and database (``DIR/arena/benchmark.*.log`` and
   ``DIR/arena/benchmark.db``) through :mod:`benchmarks.report.ompl_log` and ``ompl.tools``;
2. starts Planner Arena on it, bound to 127.0.0.1:P, in a child process (the ``plannerarena``
   console script always serves port 8888, so the child calls Planner Arena's own ``run_app``
   path with the port given; the database is passed, as Planner Arena expects, in the
   environment variable ``DATABASE``);
3. prints the address, opens the user's browser (``webbrowser``) unless ``--no-browser``;
4. stops the child cleanly on Ctrl-C (terminate, then kill after a grace period); the child also
   dies with its parent when the parent is killed outright (SIGKILL): it asks Linux for a
   parent-death signal (``PR_SET_PDEATHSIG``, :func:`benchmarks.worker.die_with_parent`, as the
   runner's workers do).

In Planner Arena each scenario x sweep point is a "motion planning problem", each planner
label a planner, and the metrics (static cost, dynamic cost, min duration, path length,
expansions, ...) are the benchmark attributes; anytime planners appear in its Progress tab.
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import signal
import socket
import subprocess
import sys
import time
import webbrowser
from pathlib import Path

from benchmarks.errors import LiftbenchError

INSTALL_HINT = "pip install 'liftbench[arena]'"
HOST = "127.0.0.1"
STARTUP_TIMEOUT_S = 120.0
STOP_GRACE_S = 10.0
PARENT_ENV = "LIFTBENCH_ARENA_PARENT"  # the pid of the `liftbench arena` process, for the server child


def arena_available() -> bool:
    """True when Planner Arena can be imported."""
    return importlib.util.find_spec("plannerarena") is not None


def prepare_database(run_dir: str | Path, out_dir: str | Path | None = None) -> Path:
    """Write ``run_dir``'s OMPL logs and Planner Arena database; returns the database path.

    Raises:
        LiftbenchError: when OMPL's parser reports anything but its routine lines.
    """
    from benchmarks.report.ompl_log import write_ompl_database

    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise LiftbenchError(f"{run_dir}: no such directory")
    out = Path(out_dir) if out_dir is not None else run_dir / "arena"
    out.mkdir(parents=True, exist_ok=True)
    for old in out.glob("benchmark*.log"):
        old.unlink()
    res = write_ompl_database(run_dir, out / "benchmark.db", out / "benchmark.log")
    if res.warnings:
        raise LiftbenchError("OMPL's parser complained about the log: " + "; ".join(res.warnings[:5]))
    return res.database


def port_free(port: int, host: str = HOST) -> bool:
    """True when nothing listens on host:port: a bind succeeds (with SO_REUSEADDR, as the server binds,
    so that connections of an earlier session still in TIME_WAIT do not count)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((host, port))
        except OSError:
            return False
    return True


def wait_for_port(
    port: int, proc: subprocess.Popen, timeout_s: float = STARTUP_TIMEOUT_S, host: str = HOST
) -> bool:
    """Wait until host:port accepts connections; False if ``proc`` exits first or the time runs out."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            return False
        try:
            with socket.create_connection((host, port), timeout=1.0):
                return True
        except OSError:
            time.sleep(0.25)
    return False


def start_server(database: str | Path, port: int, log: str | Path | None = None) -> subprocess.Popen:
    """Start Planner Arena on 127.0.0.1:port serving ``database`` in a child process (not waited for)."""
    env = dict(os.environ, DATABASE=str(Path(database).resolve()), **{PARENT_ENV: str(os.getpid())})
    out = open(log, "w", encoding="utf-8") if log is not None else subprocess.DEVNULL
    try:
        return subprocess.Popen(
            [sys.executable, "-m", "benchmarks.report.arena", "--serve", "--port", str(port)],
            env=env,
            stdout=out,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            start_new_session=True,
        )
    finally:
        if log is not None:
            out.close()


def stop_server(proc: subprocess.Popen, grace_s: float = STOP_GRACE_S) -> int | None:
    """Terminate the child (SIGTERM), kill it after ``grace_s``; returns its exit code."""
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=grace_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=grace_s)
    return proc.returncode


def _serve(port: int) -> None:
    """Run Planner Arena in this process (``DATABASE`` must be set in the environment)."""
    from plannerarena.app import app
    from shiny import run_app

    run_app(app, host=HOST, port=port, launch_browser=False, dev_mode=False, log_level="warning")


def cmd_arena(args: argparse.Namespace) -> int:
    """``liftbench arena DIR [--port P] [--no-browser]``."""
    if not arena_available():
        raise LiftbenchError(f"Planner Arena is not installed; install it with: {INSTALL_HINT}")
    port = int(getattr(args, "port", 8888) or 8888)
    if not 0 < port < 65536:
        raise LiftbenchError(f"--port must be in 1..65535, got {port}")
    if not port_free(port):
        raise LiftbenchError(f"port {port} on {HOST} is in use; choose another with --port")
    db = prepare_database(args.dir)
    print(f"wrote {db} (OMPL benchmark database) and its logs in {db.parent}", flush=True)
    log = db.parent / "plannerarena.log"
    proc = start_server(db, port, log)
    previous = signal.signal(signal.SIGTERM, _raise_interrupt)  # a kill stops the child as Ctrl-C does
    try:
        if not wait_for_port(port, proc):
            code = stop_server(proc)
            tail = log.read_text(encoding="utf-8", errors="replace")[-2000:] if log.exists() else ""
            raise LiftbenchError(f"Planner Arena did not start (exit code {code}); its log {log}:\n{tail}")
        url = f"http://{HOST}:{port}"
        print(f"Planner Arena: {url}  (serving {db}; Ctrl-C to stop)", flush=True)
        if not getattr(args, "no_browser", False):
            webbrowser.open(url)
        proc.wait()
        print(f"Planner Arena stopped (exit code {proc.returncode}); its log: {log}", file=sys.stderr)
        return 0 if proc.returncode in (0, -15) else 1
    except KeyboardInterrupt:
        stop_server(proc)
        print("\nPlanner Arena stopped", flush=True)
        return 0
    finally:
        signal.signal(signal.SIGTERM, previous)
        if proc.poll() is None:
            stop_server(proc)


def _raise_interrupt(signum: int, frame: object) -> None:
    raise KeyboardInterrupt


# --------------------------------------------------------------------------- headless browser

CHROMIUM = "/usr/bin/chromium"
CHROMEDRIVER = "/usr/bin/chromedriver"
#: Chromium flags for a headless, offline look at a page on 127.0.0.1 (Planner Arena's page loads Google
#: Analytics; the resolver rule keeps every other host unresolved, so nothing leaves the machine).
CHROMIUM_FLAGS = (
    "--headless=new",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--disable-dev-shm-usage",
    "--host-resolver-rules=MAP * ~NOTFOUND, EXCLUDE 127.0.0.1",
)


def free_port(host: str = HOST) -> int:
    """A TCP port nothing listens on right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def headless_chromium(user_data_dir: str | Path, width: int = 1400, height: int = 1000) -> object:
    """A selenium driver of Debian's headless Chromium (/usr/bin/chromium + /usr/bin/chromedriver).

    Raises:
        LiftbenchError: when selenium, chromium or chromedriver is missing (nothing is downloaded).
    """
    try:
        from selenium import webdriver
        from selenium.webdriver.chrome.service import Service
    except ImportError as exc:
        raise LiftbenchError(f"selenium is not installed ({exc}); {INSTALL_HINT}") from exc
    for f in (CHROMIUM, CHROMEDRIVER):
        if not Path(f).exists():
            raise LiftbenchError(f"{f} is missing: apt-get install chromium chromium-driver")
    opts = webdriver.ChromeOptions()
    opts.binary_location = CHROMIUM
    for a in (*CHROMIUM_FLAGS, f"--user-data-dir={user_data_dir}", f"--window-size={width},{height}"):
        opts.add_argument(a)
    return webdriver.Chrome(service=Service(CHROMEDRIVER), options=opts)


def wait_for_performance_plot(driver: object, timeout_s: float = 90.0) -> None:
    """Wait until Planner Arena's performance plot image has rendered (non-zero natural width)."""
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import WebDriverWait

    def ready(d: object) -> bool:
        imgs = d.find_elements(By.CSS_SELECTOR, "#performance-plot img")
        return any(int(i.get_attribute("naturalWidth") or 0) > 0 for i in imgs)

    WebDriverWait(driver, timeout_s).until(ready)


def select_attribute(driver: object, attribute: str, timeout_s: float = 60.0) -> None:
    """Pick a benchmark attribute in the performance tab and wait for the plot to be redrawn."""
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import Select, WebDriverWait

    def src(d: object) -> str:
        imgs = d.find_elements(By.CSS_SELECTOR, "#performance-plot img")
        return imgs[0].get_attribute("src") if imgs else ""

    before = src(driver)
    sel = Select(driver.find_element(By.ID, "performance-attribute"))
    if attribute not in [o.get_attribute("value") for o in sel.options]:
        raise LiftbenchError(f"Planner Arena has no attribute {attribute!r}")
    sel.select_by_value(attribute)
    WebDriverWait(driver, timeout_s).until(lambda d: src(d) not in ("", before))


def screenshot(
    run_dir: str | Path,
    out_png: str | Path,
    port: int | None = None,
    settle_s: float = 6.0,
    attribute: str | None = "static cost",
    all_planners: bool = True,
    problem: str | None = None,
    width: int = 1900,
    height: int = 900,
) -> Path:
    """Serve ``run_dir`` in Planner Arena and save a headless-Chromium screenshot of its first page.

    ``python -m benchmarks.report.arena screenshot RUN_DIR OUT.png [--port P] [--problem NAME]`` (the
    README's picture): the performance tab with ``attribute`` selected (None: Planner Arena's
    default, time), every planner ticked (Planner Arena ticks the first four), the citation banner
    dismissed, and ``problem`` (an experiment name, e.g. ``heavy-lift``) selected if given.
    """
    import tempfile

    port = port or free_port()
    db = prepare_database(run_dir)
    proc = start_server(db, port, db.parent / "plannerarena.log")
    try:
        if not wait_for_port(port, proc):
            raise LiftbenchError(f"Planner Arena did not start; see {db.parent / 'plannerarena.log'}")
        with tempfile.TemporaryDirectory() as profile:
            driver = headless_chromium(profile, width, height)
            try:
                driver.get(f"http://{HOST}:{port}")
                wait_for_performance_plot(driver)
                from selenium.webdriver.common.by import By
                from selenium.webdriver.support.ui import Select

                if problem:
                    sel = Select(driver.find_element(By.ID, "performance-problem"))
                    if problem not in [o.get_attribute("value") for o in sel.options]:
                        raise LiftbenchError(
                            f"no problem {problem!r} in Planner Arena; have "
                            + ", ".join(o.get_attribute("value") for o in sel.options)
                        )
                    sel.select_by_value(problem)
                    time.sleep(2.0)
                    wait_for_performance_plot(driver)

                for b in driver.find_elements(By.CSS_SELECTOR, ".alert .btn-close"):
                    b.click()
                if attribute:  # first, so that the redraws after the ticks below show it
                    select_attribute(driver, attribute)
                if all_planners:  # Planner Arena ticks only the first four
                    for box in driver.find_elements(
                        By.CSS_SELECTOR, "#performance-planners input[type=checkbox]"
                    ):
                        if not box.is_selected():
                            box.click()
                            time.sleep(0.3)
                time.sleep(settle_s)
                out_png = Path(out_png)
                out_png.parent.mkdir(parents=True, exist_ok=True)
                driver.save_screenshot(str(out_png))
            finally:
                driver.quit()
    finally:
        stop_server(proc)
    return out_png


def _main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m benchmarks.report.arena",
        description="Planner Arena helpers (the user command is `liftbench arena DIR`)",
    )
    p.add_argument(
        "--serve", action="store_true", help="run Planner Arena here (DATABASE from the environment)"
    )
    p.add_argument("--port", type=int, default=None)
    p.add_argument("--problem", default=None, help="screenshot: the problem (experiment) to show")
    p.add_argument("--attribute", default="static cost", help="screenshot: the benchmark attribute to show")
    p.add_argument("action", nargs="?", choices=["screenshot"], help="screenshot RUN_DIR OUT.png")
    p.add_argument("args", nargs="*")
    a = p.parse_args(argv)
    if a.serve:
        if os.environ.get(PARENT_ENV):
            from benchmarks.worker import die_with_parent

            die_with_parent(int(os.environ[PARENT_ENV]))
        _serve(a.port or 8888)
        return 0
    if a.action == "screenshot" and len(a.args) == 2:
        print(f"wrote {screenshot(a.args[0], a.args[1], a.port, attribute=a.attribute, problem=a.problem)}")
        return 0
    p.error("usage: python -m benchmarks.report.arena screenshot RUN_DIR OUT.png [--port P]")
    return 2


if __name__ == "__main__":
    sys.exit(_main())

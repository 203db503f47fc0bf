"""A killed evaluation leaves nothing behind: pool workers get SIGTERM when the run's process dies
(``train.common.die_with_parent``), and so do the SITL and flightd processes a harness started
(``hil-tests/conftest.py``'s ``spawn``)."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux's")

# The "run": a pool worker (die_with_parent) that spawns a sleeping child the harness way (spawn),
# writes both pids, and sleeps; the run itself then sleeps until killed.
RUN = r"""
import multiprocessing as mp, os, sys, time
sys.path.insert(0, {hil!r})
from train.common import die_with_parent

def work(out):
    from conftest import spawn
    child = spawn([sys.executable, "-c", "import time; time.sleep(120)"])
    with open(out, "w") as f:
        f.write(f"{{os.getpid()}} {{child.pid}}")
    time.sleep(120)

if __name__ == "__main__":
    with mp.get_context("spawn").Pool(1, initializer=die_with_parent) as pool:
        pool.apply_async(work, ({out!r},))
        time.sleep(120)
"""


def alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # a zombie (exited, not yet reaped by init) counts as gone
    try:
        return Path(f"/proc/{pid}/stat").read_text().split(")")[-1].split()[0] != "Z"
    except FileNotFoundError:
        return False


def test_a_killed_run_takes_its_pool_workers_and_their_processes_with_it(tmp_path):
    out = tmp_path / "pids"
    script = tmp_path / "run.py"
    script.write_text(RUN.format(hil=str(REPO / "hil-tests"), out=str(out)))
    env = dict(os.environ, PYTHONPATH=str(REPO / "train") + os.pathsep + os.environ.get("PYTHONPATH", ""))
    run = subprocess.Popen([sys.executable, str(script)], env=env, cwd=tmp_path, start_new_session=True)
    worker = child = None
    try:
        deadline = time.monotonic() + 60
        while not (out.exists() and out.read_text().strip()) and time.monotonic() < deadline:
            assert run.poll() is None, "the run died before its worker started"
            time.sleep(0.2)
        worker, child = map(int, out.read_text().split())
        assert alive(worker) and alive(child)
        run.kill()  # SIGKILL: no clean-up code of the run's own gets to run
        run.wait(timeout=10)
        deadline = time.monotonic() + 10
        while (alive(worker) or alive(child)) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not alive(worker), "the pool worker outlived the killed run"
        assert not alive(child), "the process the worker spawned outlived it"
    finally:
        for pid in (worker, child):
            if pid is not None and alive(pid):
                os.kill(pid, signal.SIGKILL)
        if run.poll() is None:
            run.kill()

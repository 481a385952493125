"""The worker processes `hgjax run` draws the typical trials' pictures in."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from hgjax.host.workers import Workers


def _blas_threads() -> list[int]:
    import numpy as np
    from threadpoolctl import threadpool_info

    np.linalg.svd(np.ones((64, 64)))  # BLAS and LAPACK loaded
    return [pool["num_threads"] for pool in threadpool_info()]


def test_workers_run_one_blas_thread_each():
    """N workers on N cores must not each start N BLAS threads (they thrash)."""
    with Workers(["numpy"], 2) as workers:
        threads = workers.submit(_blas_threads).result()
    assert threads and set(threads) == {1}, threads


SLOW_IMPORT = "import time\ntime.sleep(60)\n"

CALLER = """
import sys, time
sys.path.insert(0, sys.argv[1])
from hgjax.host.workers import Workers
workers = Workers(["slow_import"], 1)
print("started", flush=True)
time.sleep(120)
"""


def test_a_killed_caller_leaves_no_server_importing(tmp_path):
    """The forkserver checks for its caller only after its imports: killed while it
    imports, the caller would leave it for the rest of them (here a minute)."""
    (tmp_path / "slow_import.py").write_text(SLOW_IMPORT)
    (tmp_path / "caller.py").write_text(CALLER)  # a main module, as `hgjax run` has
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parent.parent)}
    caller = subprocess.Popen(
        [sys.executable, str(tmp_path / "caller.py"), str(tmp_path)],
        stdout=subprocess.PIPE,
        text=True,
        env=env,
    )
    assert caller.stdout.readline().strip() == "started"
    deadline = time.time() + 60
    while time.time() < deadline and not _forkservers(caller.pid):
        time.sleep(0.05)
    server = _forkservers(caller.pid)
    assert server, "the forkserver was not started"
    time.sleep(1.0)  # well inside its minute of importing
    caller.kill()
    caller.wait()
    deadline = time.time() + 10
    while time.time() < deadline and _alive(server):
        time.sleep(0.05)
    left = _alive(server)
    for pid in server if left else []:  # not left behind by a failure either
        os.kill(pid, signal.SIGKILL)
    assert not left, "the forkserver outlived its caller"


def _forkservers(pid: int) -> list[int]:
    """The living forkserver processes `pid` started."""
    found = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
            command = (stat.parent / "cmdline").read_bytes()
        except OSError:
            continue
        if int(fields[1]) == pid and fields[0] != "Z" and b"forkserver" in command:
            found.append(int(stat.parent.name))
    return found


def _alive(pids: list[int]) -> bool:
    for pid in pids:
        try:
            state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
        except OSError:
            continue
        if state != "Z":
            return True
    return False

"""The process utility: own session and domain, ended by pid even when SIGTERM is ignored."""

from __future__ import annotations

import os
import signal
import sys
from pathlib import Path

from swarm_sim.processes import NodeProcess

CHILD = ('import faulthandler, os, signal, sys, time\n'
         'signal.signal(signal.SIGTERM, signal.SIG_IGN)\n'
         'faulthandler.register(signal.SIGUSR1, all_threads=True)\n'   # as a node does
         'print(os.environ["ROS_DOMAIN_ID"], os.getsid(0) == os.getpid(), flush=True)\n'
         'time.sleep(60)\n')


def test_domain_session_and_kill_after_bounded_wait(tmp_path: Path, wait_until: object) -> None:
    proc = NodeProcess([sys.executable, '-c', CHILD], domain_id=42, log_dir=tmp_path,
                       name='child')
    try:
        assert wait_until(lambda: proc.stdout().strip() != '', 10.0)
        assert proc.stdout().split() == ['42', 'True']
        assert os.getpgid(proc.pid) == proc.pid != os.getpgid(0)
        assert not proc.hung
        status = proc.stop(timeout=0.5)  # SIGTERM is ignored: SIGKILL follows
    finally:
        proc.stop(timeout=0.5)
    assert status == -signal.SIGKILL
    assert not proc.running() and proc.hung
    # Before the kill it was asked where it hung: its stack is in its stderr log.
    assert 'most recent call first' in proc.stderr() and 'line 5' in proc.stderr()
    assert proc.stop(timeout=0.5) == -signal.SIGKILL  # idempotent


def test_exit_status_and_stderr(tmp_path: Path) -> None:
    with NodeProcess([sys.executable, '-c', 'import sys; sys.exit("bad input")'],
                     domain_id=3, log_dir=tmp_path) as proc:
        assert proc.wait(timeout=30) == 1
    assert proc.stderr().strip() == 'bad input'

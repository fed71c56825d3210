"""Start node processes in their own session and domain; end them by pid, always.

Used by the integration tests and by ``run_scenario``. A process started here

- runs in a new session (``start_new_session``), so its process group id is its pid and a
  signal to that group reaches the node and anything it started, never the caller;
- gets ``ROS_DOMAIN_ID`` set, so concurrent runs (tests, other users) do not see each other;
- writes stdout and stderr to files (no pipe to fill up and block it).

:meth:`NodeProcess.stop` sends SIGTERM to the group, waits a bounded time, then SIGKILL, and
reaps the process. It is safe to call on a process that already ended, and more than once. A
process that outlived the wait is asked for its threads' stacks first (SIGUSR1: a SwarmCarry
node writes them to its stderr log, :mod:`swarm_msgs_py.node_main`), and
:attr:`NodeProcess.hung` says so.
"""

from __future__ import annotations

import os
import signal
import subprocess
import tempfile
import time
from pathlib import Path
from typing import Mapping, Optional, Sequence


#: How long [s] :meth:`NodeProcess.stop` gives a hung process to write its stacks.
STACK_DUMP_S = 0.5


class NodeProcess:
    """A child process in its own session with a given ``ROS_DOMAIN_ID``.

    Parameters
    ----------
    argv : sequence of str
        The command (no shell).
    domain_id : int
        ``ROS_DOMAIN_ID`` of the process (0-232).
    env : mapping, optional
        Extra environment variables (on top of the caller's environment).
    log_dir : str or os.PathLike, optional
        Where ``<name>.out`` and ``<name>.err`` go; a temporary folder by default.
    name : str, optional
        Name of the log files; the program's base name by default.
    cwd : str or os.PathLike, optional
        Working directory.

    Raises
    ------
    OSError
        The program cannot be started.
    """

    def __init__(self, argv: Sequence[str], *, domain_id: int,
                 env: Optional[Mapping[str, str]] = None,
                 log_dir: Optional[os.PathLike] = None, name: Optional[str] = None,
                 cwd: Optional[os.PathLike] = None) -> None:
        if not 0 <= int(domain_id) <= 232:
            raise ValueError(f'ROS_DOMAIN_ID must be in 0..232, got {domain_id}')
        self.argv = [str(a) for a in argv]
        #: Whether :meth:`stop` had to kill the process: it outlived the wait after ``sig``.
        self.hung = False
        self.domain_id = int(domain_id)
        self.name = name or Path(self.argv[0]).name
        self.log_dir = Path(log_dir) if log_dir is not None else Path(
            tempfile.mkdtemp(prefix=f'{self.name}-'))
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self.stdout_path = self.log_dir / f'{self.name}.out'
        self.stderr_path = self.log_dir / f'{self.name}.err'
        full_env = dict(os.environ)
        full_env.update(env or {})
        full_env['ROS_DOMAIN_ID'] = str(self.domain_id)
        full_env.setdefault('PYTHONUNBUFFERED', '1')
        with open(self.stdout_path, 'wb') as out, open(self.stderr_path, 'wb') as err:
            self.popen = subprocess.Popen(
                self.argv, stdin=subprocess.DEVNULL, stdout=out, stderr=err, env=full_env,
                cwd=cwd, start_new_session=True)

    @property
    def pid(self) -> int:
        """The process id (also its process group and session id)."""
        return self.popen.pid

    @property
    def returncode(self) -> Optional[int]:
        """The exit status, or None while it runs (negative: killed by that signal)."""
        return self.popen.poll()

    def running(self) -> bool:
        """Tell whether the process has not ended yet."""
        return self.popen.poll() is None

    def wait(self, timeout: float) -> int:
        """Wait for the process to end by itself.

        Raises
        ------
        subprocess.TimeoutExpired
            It still runs after ``timeout`` seconds (it is left running).
        """
        return self.popen.wait(timeout=timeout)

    def send_signal(self, sig: int) -> None:
        """Send a signal to the process group (nothing if it has ended)."""
        if self.popen.poll() is None:
            try:
                os.killpg(self.pid, sig)
            except ProcessLookupError:
                pass

    def stop(self, timeout: float = 5.0, sig: int = signal.SIGTERM) -> int:
        """End the process: ``sig`` (SIGTERM) to its group, then SIGKILL after ``timeout``.

        A process still running after ``timeout`` gets SIGUSR1 (a node writes its stacks to its
        stderr log) and :data:`STACK_DUMP_S` to do so, then SIGKILL; :attr:`hung` is set.

        Returns
        -------
        int
            The exit status (negative for a signal).
        """
        if self.popen.poll() is None:
            self.send_signal(sig)
            try:
                self.popen.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                self.hung = True
                self.send_signal(signal.SIGUSR1)
                time.sleep(STACK_DUMP_S)
        # The group may still hold children of the node even when the leader ended.
        try:
            os.killpg(self.pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass
        return self.popen.wait(timeout=timeout)

    def stdout(self) -> str:
        """Return what the process wrote to stdout so far."""
        return self.stdout_path.read_text(encoding='utf-8', errors='replace')

    def stderr(self) -> str:
        """Return what the process wrote to stderr so far."""
        return self.stderr_path.read_text(encoding='utf-8', errors='replace')

    def __enter__(self) -> 'NodeProcess':
        """Return the process itself."""
        return self

    def __exit__(self, *exc_info: object) -> None:
        """Stop the process, also when the block raised."""
        self.stop()


def start_node(argv: Sequence[str], *, domain_id: int, **kwargs: object) -> NodeProcess:
    """Start ``argv`` as a :class:`NodeProcess` (see there for the keyword arguments)."""
    return NodeProcess(argv, domain_id=domain_id, **kwargs)  # type: ignore[arg-type]

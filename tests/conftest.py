"""Shared fixtures: the sample bags, one ROS_DOMAIN_ID per test, node processes, bounded waits.

- ``samples_dir``: the real rosbag2 sample bags, looked up in ``$SWARMCARRY_SAMPLES``, then
  ``../shared/data/rosbag2_samples`` next to the repository, then this workplace's
  ``/work/shared/data/rosbag2_samples`` (skipped, saying where it looked, when none exists,
  unless ``SWARMCARRY_REQUIRE_SAMPLES=1``: then it fails).
- ``domain_id``: a ROS_DOMAIN_ID in 1..100 for this test alone. It starts from a value derived
  from the pid and a counter and is reserved with an exclusive lock file, so that concurrent
  pytest runs on the machine (other users, CI) never share a domain.
- ``ros_context`` / ``ros_node``: rclpy in the test process, in its own Context on that
  domain (no global rclpy state), shut down after the test.
- ``node_processes``: starts executables as :class:`swarm_sim.processes.NodeProcess` (own
  session, the test's domain) and always ends them by pid, also when the test fails.
- ``wait_until``: a bounded poll (spinning the test node) instead of a fixed sleep.
- ``host_network``: ``make(n)`` -> :class:`swarm_sim.netns.HostNetwork` of n separate hosts
  (network namespaces), always deleted after the test; skipped with the reason where
  namespaces cannot be created, unless ``SWARMCARRY_REQUIRE_NETNS=1`` (then it fails).
"""

from __future__ import annotations

import fcntl
import itertools
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Callable, Iterator, List, NoReturn, Optional

import pytest

REPO_ROOT = Path(__file__).resolve().parent.parent
SAMPLES_ENV = 'SWARMCARRY_SAMPLES'
SAMPLES_DIR = REPO_ROOT.parent / 'shared' / 'data' / 'rosbag2_samples'
WORKPLACE_SAMPLES_DIR = Path('/work/shared/data/rosbag2_samples')
VENV_BIN = Path(sys.executable).parent

_domain_counter = itertools.count()


@pytest.fixture(scope='session')
def repo_root() -> Path:
    """Return the repository root (the folder holding ``tests/``)."""
    return REPO_ROOT


def _unavailable(reason: str, required: str) -> NoReturn:
    """Skip a test whose machine lacks what it needs, saying why; fail where ``$required`` is 1.

    A machine that must run every test (CI, a robot's own host) sets the variable, so that
    nothing it should have goes missing as a skip.
    """
    if os.environ.get(required) == '1':
        pytest.fail(f'{reason} ({required}=1: required here)')
    pytest.skip(reason)


def samples_candidates() -> List[Path]:
    """Return where the sample bags are looked for, in order (``$SWARMCARRY_SAMPLES`` first)."""
    candidates = [SAMPLES_DIR, WORKPLACE_SAMPLES_DIR]
    if os.environ.get(SAMPLES_ENV):
        candidates.insert(0, Path(os.environ[SAMPLES_ENV]).expanduser())
    return candidates


@pytest.fixture(scope='session')
def samples_dir() -> Path:
    """Return the shared rosbag2 sample bags (absolute path); skip when they are absent."""
    candidates = samples_candidates()
    for candidate in candidates:
        if candidate.is_dir():
            return candidate.resolve()
    _unavailable(f'rosbag2 samples not found (looked in {", ".join(map(str, candidates))}); '
                 f'set {SAMPLES_ENV} to the folder', 'SWARMCARRY_REQUIRE_SAMPLES')


@pytest.fixture(scope='session')
def executable() -> Callable[[str], str]:
    """Return ``find(name)``: the path of a console script of the running interpreter's venv."""
    def find(name: str) -> str:
        path = VENV_BIN / name
        if not path.exists():
            pytest.fail(f'{name} is not installed in {VENV_BIN}: run `make .venv/.swarmcarry'
                        '-installed`')
        return str(path)
    return find


@pytest.fixture
def domain_id() -> Iterator[int]:
    """Reserve a ROS_DOMAIN_ID in 1..100 for this test (exclusive across processes)."""
    lock_dir = Path(tempfile.gettempdir())
    start = (os.getpid() * 7 + next(_domain_counter)) % 100
    for step in range(100):
        candidate = 1 + (start + step) % 100
        handle = open(lock_dir / f'swarmcarry-ros-domain-{candidate}.lock', 'w')
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            handle.close()
            continue
        try:
            yield candidate
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)
            handle.close()
        return
    pytest.fail('no free ROS_DOMAIN_ID in 1..100')


@pytest.fixture
def ros_context(domain_id: int) -> Iterator[object]:
    """Yield an rclpy Context initialized on the test's domain, shut down afterwards."""
    import rclpy
    from rclpy.context import Context
    context = Context()
    rclpy.init(context=context, domain_id=domain_id)
    try:
        yield context
    finally:
        rclpy.try_shutdown(context=context)


@pytest.fixture
def ros_node(ros_context: object, request: pytest.FixtureRequest) -> Iterator[object]:
    """Yield a node of the test (in ``ros_context``) with its own single-threaded executor.

    The executor is available as ``node.test_executor``.
    """
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    name = 'test_' + ''.join(c if c.isalnum() else '_' for c in request.node.name)[:40]
    node = Node(name, context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    node.test_executor = executor
    try:
        yield node
    finally:
        executor.remove_node(node)
        executor.shutdown()
        node.destroy_node()


@pytest.fixture
def wait_until() -> Callable[..., bool]:
    """Return ``wait(predicate, timeout, node=None)``: poll, spinning ``node``, until true.

    It returns True as soon as ``predicate()`` holds and False after ``timeout`` seconds;
    between two checks it spins the node's executor for at most 20 ms (or waits 20 ms when
    no node is given), so it never waits longer than needed.
    """
    def wait(predicate: Callable[[], bool], timeout: float,
             node: Optional[object] = None) -> bool:
        deadline = time.monotonic() + timeout
        while True:
            if predicate():
                return True
            if time.monotonic() >= deadline:
                return False
            if node is not None:
                node.test_executor.spin_once(timeout_sec=0.02)
            else:
                time.sleep(0.02)
    return wait


@pytest.fixture
def node_processes(domain_id: int, tmp_path: Path) -> Iterator[Callable[..., object]]:
    """Return ``start(argv, name=None, env=None)`` -> NodeProcess on the test's domain.

    Every process started through it is stopped by pid (SIGTERM, then SIGKILL after 5 s)
    when the test ends, whatever its outcome.
    """
    from swarm_sim.processes import NodeProcess
    started: List[NodeProcess] = []

    def start(argv: List[str], name: Optional[str] = None,
              env: Optional[dict] = None) -> NodeProcess:
        proc = NodeProcess(argv, domain_id=domain_id, env=env, name=name,
                           log_dir=tmp_path / 'logs')
        started.append(proc)
        return proc

    try:
        yield start
    finally:
        for proc in reversed(started):
            proc.stop(timeout=5.0)


def _no_netns(reason: object) -> NoReturn:
    """Skip: namespaces cannot be created here; fail with ``SWARMCARRY_REQUIRE_NETNS=1``."""
    _unavailable(f'cannot create network namespaces here: {reason}', 'SWARMCARRY_REQUIRE_NETNS')


@pytest.fixture
def no_netns() -> Callable[[object], NoReturn]:
    """Return the call that skips (or, where namespaces are required, fails) saying why."""
    return _no_netns


@pytest.fixture
def host_network() -> Iterator[Callable[[int], object]]:
    """Return ``make(hosts)`` -> :class:`swarm_sim.netns.HostNetwork`, deleted after the test.

    Skips with the reason where namespaces cannot be created here (not root, no ``ip``, no
    kernel support); with ``SWARMCARRY_REQUIRE_NETNS=1`` that is a failure instead
    (:func:`_no_netns`).
    """
    from swarm_sim.netns import HostNetwork, NetnsUnavailable
    made: List[HostNetwork] = []

    def make(hosts: int) -> HostNetwork:
        try:
            network = HostNetwork(hosts)
        except NetnsUnavailable as err:
            _no_netns(err)
        made.append(network)
        return network

    try:
        yield make
    finally:
        for network in reversed(made):
            network.close()

"""The ``main`` of every SwarmCarry node: start rclpy, spin the node, end with a clear exit.

A node's own checks (its parameters, its scenario file) raise at construction, before it
creates anything that moves; :func:`run_node` turns them into one line on stderr and exit
status 2, as the start-up contract of issue 7 asks. Ctrl-C and an external shutdown end the
node quietly (an error raised because the context was shut down under it, by a SIGTERM during
start-up, is that shutdown, not bad input); whatever ends it, its ``finish`` runs (an agent
and the planner write their result file there) and the node is destroyed.

The node spins in waits of at most :data:`SHUTDOWN_POLL_S` and looks at its context after
each, so that a shutdown that wakes no wait ends it all the same. In CI (session 17) a planner
spinning in rclpy's unbounded ``spin`` outlived SIGTERM by more than 5 s and was killed; our
reading, not reproduced in 65 SIGTERMs here, is rclpy's deferred shutdown of the context
landing after the executor's check. SIGUSR1 writes every thread's Python stack to stderr
(:mod:`faulthandler`): what :meth:`swarm_sim.processes.NodeProcess.stop` asks of a node
that did not end on SIGTERM, before it kills it.
"""

from __future__ import annotations

import faulthandler
import signal
import sys
from typing import Callable, Optional, TypeVar

import rclpy
from rclpy.executors import Executor, ExternalShutdownException
from rclpy.node import Node

from .scenario import ScenarioError

N = TypeVar('N', bound=Node)

#: The longest wait [s] of a spinning node before it looks whether its context is shut down.
SHUTDOWN_POLL_S = 0.25


def run_node(name: str, make_node: Callable[[], N], args: Optional[list[str]] = None, *,
             executor: Optional[Callable[[], Executor]] = None,
             errors: tuple[type[BaseException], ...] = (ScenarioError, ValueError),
             finish: Optional[Callable[[N], None]] = None) -> None:
    """Run one node in this process until it ends.

    Parameters
    ----------
    name : str
        The executable's name, the prefix of its error line.
    make_node : callable
        Builds the node (after ``rclpy.init``); the ``errors`` it raises are bad input.
    args : list of str, optional
        Command-line arguments for ``rclpy.init`` (default ``sys.argv``).
    executor : callable, optional
        Builds what spins the node, after ``rclpy.init`` (e.g. the class
        :class:`~swarm_msgs_py.executor.DirectExecutor`; default rclpy's global executor).
    errors : tuple of exception types
        Raised by ``make_node`` or a callback: printed as ``name: message``, exit status 2.
    finish : callable, optional
        Called with the node before it is destroyed, however the run ended.
    """
    faulthandler.register(signal.SIGUSR1, all_threads=True)
    rclpy.init(args=args)
    node = None
    try:
        node = make_node()
        spin(node, rclpy.get_global_executor() if executor is None else executor())
    except errors as err:
        if not rclpy.ok():
            return          # shut down under it (the finally below still runs)
        print(f'{name}: {err}', file=sys.stderr)
        raise SystemExit(2) from None
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            if finish is not None:
                finish(node)
            node.destroy_node()
        rclpy.try_shutdown()


def spin(node: Node, executor: Executor) -> None:
    """Run the node's callbacks until its context is shut down (``rclpy.spin``, bounded waits)."""
    executor.add_node(node)
    try:
        while executor.context.ok():
            executor.spin_once(timeout_sec=SHUTDOWN_POLL_S)
    finally:
        executor.remove_node(node)

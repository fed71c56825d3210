"""An executor for nodes that take many small messages: a reused wait set, direct callbacks.

rclpy's :class:`~rclpy.executors.SingleThreadedExecutor` rebuilds its wait set at every
wake-up: for each entity of each node it filters callback groups, enters the handle's
context through an ``ExitStack``, constructs an ``rcl`` wait set, and it wraps every callback
in a :class:`~rclpy.task.Task` coroutine. In the live system every message of a time-step
wakes most processes (the sim, each agent, the recorder), so that per-wake cost is most of
their CPU: profiled on fig5 (200 steps, one agent process), 48% of an agent's CPU time was in
``_wait_for_ready_callbacks``, and 86% of the recorder's. A known cost of ROS 2's executors
(ros2/ros2#1395; the events-executor design, ros2/design#305); rclpy's
``EventsExecutor`` did not complete a two-process ping-pong in these wheels (RESULTS.md).

:class:`DirectExecutor` waits on the same entities with a cached ``rcl`` wait set (rebuilt only
when the number of entities changes), takes what is ready and calls the callbacks directly.
Measured here (``bench/bench_executor.py``: one process, a node of 11 subscriptions, the
parameter services and a timer, one message at a time): about 40 us of CPU per message
against 108 us with the single-threaded executor.

What it runs, per node: subscriptions (with or without the message info), timers, services
(so the parameter services keep working) and guard conditions, in the order of rclpy's
executor (timers, subscriptions, guard conditions, services), one message per ready entity per
wait. What it does not: clients, coroutine callbacks, callback groups (every callback runs in
this thread, one at a time, as in a single-threaded executor) and waitables. The waitables a
node has are its QoS event handlers; the lockstep nodes create their entities without them
(:data:`swarm_msgs_py.topics.LOCKSTEP_SUBSCRIPTION_EVENTS`), and the two that rclpy makes by
itself (for the time source's ``/clock`` subscription and the parameter-event publisher) only
report an incompatible QoS, which is then not reported. A node with clients is refused.

It relies on the entity handles and the ``rcl`` wait set that rclpy's own executors use
(``_rclpy.WaitSet``), as pinned by the ROS 2 Jazzy wheels of requirements.txt.
"""

from __future__ import annotations

import inspect
from typing import Optional

from rclpy.exceptions import InvalidHandle
from rclpy.executors import Executor, ExternalShutdownException, TimeoutObject
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.subscription import Subscription
from rclpy.utilities import timeout_sec_to_nsec


class DirectExecutor(Executor):
    """A single-threaded executor with a cached wait set and no tasks (see the module).

    Use it as rclpy's: ``rclpy.spin(node, executor=DirectExecutor())``, or ``add_node`` and
    ``spin_once``.

    Parameters
    ----------
    context : rclpy.context.Context, optional
        The context of the nodes (rclpy's default context if None).
    """

    def __init__(self, *, context=None) -> None:
        super().__init__(context=context)
        self._wait_set = None
        self._known: tuple[int, ...] = ()   # the ids of the entities the wait set was made for

    def _entities(self) -> tuple[list, list, list, list]:
        subscriptions, timers, services, guards = [], [], [], []
        for node in self.get_nodes():
            if any(True for _ in node.clients):
                raise TypeError(f'DirectExecutor does not run clients (node {node.get_name()})')
            subscriptions.extend(node.subscriptions)
            timers.extend(node.timers)
            services.extend(node.services)
            guards.extend(node.guards)
        guards += [self._guard, self._sigint_gc]
        known = tuple(map(id, (*subscriptions, *timers, *services, *guards)))
        if known != self._known:
            self._check(subscriptions, timers, services, guards)
            self._wait_set = _rclpy.WaitSet(len(subscriptions), len(guards), len(timers), 0,
                                            len(services), 0, self._context.handle)
            self._known = known
        return subscriptions, timers, services, guards

    def _check(self, *entities: list) -> None:
        """Refuse coroutine callbacks (checked when the entities change)."""
        for group in entities:
            for entity in group:
                if entity.callback is not None and inspect.iscoroutinefunction(entity.callback):
                    raise TypeError('DirectExecutor does not run coroutine callbacks')

    def spin_once(self, timeout_sec: Optional[float] = None) -> None:
        """Wait until something is ready (at most ``timeout_sec``; forever if None) and run it.

        Raises
        ------
        ExternalShutdownException
            The context was shut down (e.g. by SIGTERM) while waiting.
        """
        if self._is_shutdown:
            return
        subscriptions, timers, services, guards = self._entities()
        wait_set = self._wait_set
        wait_set.clear_entities()
        try:
            for sub in subscriptions:
                wait_set.add_subscription(sub.handle)
            for gc in guards:
                wait_set.add_guard_condition(gc.handle)
            for tmr in timers:
                wait_set.add_timer(tmr.handle)
            for srv in services:
                wait_set.add_service(srv.handle)
        except InvalidHandle:
            return   # an entity was destroyed meanwhile: gather them again
        wait_set.wait(timeout_sec_to_nsec(timeout_sec))
        if self._is_shutdown:
            return
        if not self._context.ok():
            raise ExternalShutdownException()

        timers_ready = wait_set.get_ready_entities('timer')
        subs_ready = wait_set.get_ready_entities('subscription')
        guards_ready = wait_set.get_ready_entities('guard_condition')
        services_ready = wait_set.get_ready_entities('service')
        for tmr in timers:
            if tmr.handle.pointer in timers_ready:
                self._run_timer(tmr)
        for sub in subscriptions:
            if sub.handle.pointer in subs_ready:
                self._run_subscription(sub)
        for gc in guards:
            if gc.handle.pointer in guards_ready and gc.callback is not None:
                gc.callback()
        for srv in services:
            if srv.handle.pointer in services_ready:
                self._run_service(srv)

    def spin_once_until_future_complete(self, future, timeout_sec=None) -> None:
        """Run one wait's callbacks (for :meth:`spin_until_future_complete`).

        :meth:`spin_until_future_complete` has already made ``future`` wake this executor,
        and passes the time left as a ``TimeoutObject``.
        """
        if isinstance(timeout_sec, TimeoutObject):
            timeout_sec = timeout_sec.timeout
        self.spin_once(timeout_sec)

    @staticmethod
    def _run_timer(tmr) -> None:
        try:
            with tmr.handle:
                if not tmr.handle.is_timer_ready():   # rcl reports cancelled timers as ready
                    return
                tmr.handle.call_timer()
        except InvalidHandle:
            return
        tmr.callback()

    @staticmethod
    def _run_subscription(sub) -> None:
        try:
            with sub.handle:
                taken = sub.handle.take_message(sub.msg_type, sub.raw)
        except InvalidHandle:
            return
        if taken is None:
            return
        if sub._callback_type is Subscription.CallbackType.MessageOnly:
            sub.callback(taken[0])
        else:
            sub.callback(*taken)

    @staticmethod
    def _run_service(srv) -> None:
        try:
            with srv.handle:
                request, header = srv.handle.service_take_request(srv.srv_type.Request)
        except InvalidHandle:
            return
        if header is None:
            return
        srv.send_response(srv.callback(request, srv.srv_type.Response()), header)

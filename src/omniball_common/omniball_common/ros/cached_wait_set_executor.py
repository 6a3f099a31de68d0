"""A SingleThreadedExecutor that keeps its wait set from one wait to the next.

rclpy's executor rebuilds everything before each wait: it filters every entity of every
node, enters each handle into a fresh ExitStack, sums NumberOfEntities over every
waitable (each publisher and subscription carries two QoS event handlers), allocates a
new rcl wait set and fills it. With three nodes in one process that is ~70 entities,
and the wait returns ~400 times a second (a message, a timer, and the guard condition
each finished callback triggers), so this bookkeeping is the largest single cost of the
suite (doc/benchmarks.md has the profile).

This executor does the same waiting and dispatching, in the same order, but keeps the
wait set and the entity lists while the entities stay the same: each wait compares a key
of entity ids, marks the handles in use (as rclpy's ExitStack does, so an entity destroyed
meanwhile goes only after the wait) and re-adds them to the wait set (rcl_wait clears the
ones not ready). Any change (an entity created or destroyed, a callback group busy with a
coroutine, a node added) makes the key differ and the cache is built anew, from the same
entities rclpy would gather. The cache holds the entities, so no id in its key can be
reused by a new object while it lives. Its callback handlers do not trigger the executor's
guard condition as rclpy's do: that makes the wait after nearly every callback return at
once with nothing to do.

It relies on the executor internals of rclpy 7.1 (Jazzy): ``_make_handler``, ``_take_*``,
``_tasks``, ``_guard``, ``_sigint_gc``, ``_work_tracker``, and rclpy's Task;
:func:`omniball_common.ros.executor.make_executor` runs it only where the installed
rclpy has them as verified, else the plain SingleThreadedExecutor. Waits with a timeout
(``spin_once(t)``) take rclpy's own path.
"""

from __future__ import annotations

import threading
import weakref
from typing import Callable, Generator, Iterable

from rclpy.context import Context
from rclpy.exceptions import InvalidHandle
from rclpy.executors import (ConditionReachedException, ExternalShutdownException,
                             ShutdownException, SingleThreadedExecutor, TimeoutException,
                             TimeoutObject)
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.subscription import Subscription
from rclpy.task import Task
from rclpy.timer import Timer
from rclpy.utilities import timeout_sec_to_nsec
from rclpy.waitable import NumberOfEntities


class _CachedWaitSet:
    """One set of entities and an rcl wait set sized for them.

    Like rclpy, the entities' handles are entered only around each wait (a destroyed
    entity must go at once: cmd_vel_node replaces its subscription with one of another
    type on the same topic, which DDS refuses while the old one lives).
    """

    def __init__(self, key: tuple, subscriptions: list, timers: list, clients: list,
                 services: list, guards: list, waitables: list, context: Context) -> None:
        self.key = key
        self.subscriptions, self.timers, self.clients = subscriptions, timers, clients
        self.services, self.guards, self.waitables = services, guards, waitables
        self.waitable_set = set(waitables)
        self._context = context
        self._handles = ([e.handle for e in subscriptions], [e.handle for e in clients],
                         [e.handle for e in services], [e.handle for e in timers],
                         [e.handle for e in guards])
        self._in_use = [handle for group in self._handles for handle in group]
        self._in_use += [*waitables, context.handle]
        self.wait_set = None

    def enter(self) -> None:
        """Mark every handle in use for the wait (their destruction waits for :meth:`exit`).

        :raises InvalidHandle: an entity was destroyed since it was gathered (none is left
            entered then).
        """
        entered = []
        try:
            for handle in self._in_use:
                handle.__enter__()
                entered.append(handle)
        except InvalidHandle:
            for handle in reversed(entered):
                handle.__exit__(None, None, None)
            raise
        if self.wait_set is None:
            counts = NumberOfEntities(len(self.subscriptions), len(self.guards),
                                      len(self.timers), len(self.clients), len(self.services))
            for waitable in self.waitables:
                counts += waitable.get_num_entities()
            self.wait_set = _rclpy.WaitSet(
                counts.num_subscriptions, counts.num_guard_conditions, counts.num_timers,
                counts.num_clients, counts.num_services, counts.num_events,
                self._context.handle)

    def exit(self) -> None:
        for handle in reversed(self._in_use):
            handle.__exit__(None, None, None)

    def refill(self) -> None:
        """Put every entity back: rcl_wait leaves only the ready ones in the wait set."""
        wait_set = self.wait_set
        wait_set.clear_entities()
        subscriptions, clients, services, timers, guards = self._handles
        for handle in subscriptions:
            wait_set.add_subscription(handle)
        for handle in clients:
            wait_set.add_client(handle)
        for handle in services:
            wait_set.add_service(handle)
        for handle in timers:
            wait_set.add_timer(handle)
        for handle in guards:
            wait_set.add_guard_condition(handle)
        for waitable in self.waitables:
            waitable.add_to_wait_set(wait_set)


def _key(*groups: list) -> tuple:
    return tuple(tuple(map(id, group)) for group in groups)


class CachedWaitSetExecutor(SingleThreadedExecutor):
    """Runs callbacks in the thread that spins it, like SingleThreadedExecutor.

    For :mod:`omniball_common.ros.intra_process` it also says which thread spins it
    (:attr:`spinning_thread`) and leaves out of its waits the subscriptions whose every
    message was already handed over in the process (:meth:`leave_out`).
    """

    def __init__(self, *, context: Context | None = None) -> None:
        super().__init__(context=context)
        self._cache: _CachedWaitSet | None = None
        #: The thread that last waited in this executor (its callbacks run there).
        self.spinning_thread: int | None = None
        #: Subscriptions and their QoS event handlers left out of the waits (leave_out).
        self._left_out: weakref.WeakSet = weakref.WeakSet()

    def leave_out(self, subscription: Subscription, left_out: bool) -> None:
        """Leave a subscription and its QoS event handlers out of the waits, or take them back.

        Left out, its DDS messages stay untaken. Called from the spinning thread.

        The event handlers go too: Fast DDS wakes a wait on a reader's events for as long
        as the reader holds untaken data, which would make every wait return at once.
        """
        handlers = getattr(subscription, 'event_handlers', None)
        if handlers is None:
            return   # not rclpy 7.1's Subscription: its events cannot be found, keep it
        entities = (subscription, *handlers)
        for entity in entities:
            if left_out:
                self._left_out.add(entity)
            else:
                self._left_out.discard(entity)

    def leaves_out(self, subscription: Subscription) -> bool:
        """Whether the waits leave this subscription out now."""
        return subscription in self._left_out

    def _gather(self, nodes: list[Node]) -> tuple[list, ...]:
        """Return the entities that may run now, as rclpy gathers them.

        Including rclpy's re-trigger of a guard condition that fired but was not handled.
        """
        can_execute = self.can_execute
        left_out = self._left_out
        subscriptions, timers, clients, services, guards, waitables = [], [], [], [], [], []
        for node in nodes:
            subscriptions.extend(s for s in node.subscriptions
                                 if s not in left_out and can_execute(s))
            timers.extend(filter(can_execute, node.timers))
            clients.extend(filter(can_execute, node.clients))
            services.extend(filter(can_execute, node.services))
            for guard in filter(can_execute, node.guards):
                if guard._executor_triggered:
                    guard.trigger()
                guards.append(guard)
            waitables.extend(w for w in node.waitables if w not in left_out and can_execute(w))
        guards.append(self._guard)
        guards.append(self._sigint_gc)
        return subscriptions, timers, clients, services, guards, waitables

    def _wait(self, nodes: list[Node], timeout_nsec: int) -> dict | None:
        """Wait on the (cached) wait set.

        What became ready, or None when an entity was destroyed meanwhile (gather again).
        """
        groups = self._gather(nodes)
        key = _key(*groups)
        cache = self._cache
        if cache is None or cache.key != key:
            cache = self._cache = _CachedWaitSet(key, *groups, self._context)
        try:
            cache.enter()
        except InvalidHandle:
            self._cache = None
            return None
        try:
            cache.refill()
            wait_set = cache.wait_set
            wait_set.wait(timeout_nsec)
            if self._is_shutdown:
                raise ShutdownException()
            if not self._context.ok():
                raise ExternalShutdownException()
            ready = {kind: wait_set.get_ready_entities(kind)
                     for kind in ('subscription', 'guard_condition', 'timer', 'client',
                                  'service')}
            for guard in cache.guards:
                if guard.handle.pointer in ready['guard_condition']:
                    guard._executor_triggered = True
            ready['waitables'] = [(waitable, node) for node in nodes
                                  for waitable in node.waitables
                                  if waitable in cache.waitable_set
                                  and waitable.is_ready(wait_set)]
        finally:
            cache.exit()
        return ready

    def _make_handler(self, entity, node: Node, take_from_wait_list: Callable) -> Task:
        """Return rclpy's handler without its two triggers of the executor's guard condition.

        rclpy triggers it when the entity is taken and when its callback ends, so that a
        wait in progress gathers again (the entity, its callback group free again). Here no
        wait is in progress then: the callback runs on the thread that waits, and every wait
        gathers anew. Each trigger only made the next wait return at once with nothing to
        do; one such empty wait followed nearly every callback.
        """
        entity._executor_event = True   # not gathered again until taken

        async def handler(entity, is_shutdown: bool, work_tracker) -> None:
            if is_shutdown or not entity.callback_group.beginning_execution(entity):
                entity._executor_event = False
                return
            with work_tracker:
                call_coroutine = take_from_wait_list(entity)
                entity._executor_event = False
                try:
                    if call_coroutine is not None:
                        await call_coroutine()
                finally:
                    entity.callback_group.ending_execution(entity)
        task = Task(handler, (entity, self._is_shutdown, self._work_tracker), executor=self)
        with self._tasks_lock:
            self._tasks.append((task, entity, node))
        return task

    def _wait_for_ready_callbacks(
            self, timeout_sec: float | TimeoutObject | None = None,
            nodes: list[Node] | None = None, condition: Callable[[], bool] = lambda: False,
    ) -> Generator[tuple, None, None]:
        self.spinning_thread = threading.get_ident()
        timeout_nsec = timeout_sec_to_nsec(
            timeout_sec.timeout if isinstance(timeout_sec, TimeoutObject) else timeout_sec)
        if timeout_nsec > 0:
            # A bounded wait needs rclpy's timeout timer: its own (uncached) path.
            yield from super()._wait_for_ready_callbacks(timeout_sec, nodes, condition)
            return
        yielded_work = False
        while not yielded_work and not self._is_shutdown and not condition():
            nodes_to_use = nodes if nodes is not None else self.get_nodes()
            # Tasks in progress (coroutines that awaited) first, as rclpy does.
            with self._tasks_lock:
                tasks = list(self._tasks)
            if tasks:
                for task, entity, node in reversed(tasks):
                    if (not task.executing() and not task.done()
                            and (node is None or node in nodes_to_use)):
                        yielded_work = True
                        yield task, entity, node
                with self._tasks_lock:
                    self._tasks = [entry for entry in self._tasks
                                   if not entry[0].done() and not entry[0].cancelled()]
            ready = self._wait(nodes_to_use, timeout_nsec)
            if ready is None:
                continue
            for waitable, node in ready['waitables']:
                if waitable.callback_group.can_execute(waitable):
                    yielded_work = True
                    yield self._make_handler(waitable, node, self._take_waitable), waitable, node
            for node in nodes_to_use:
                for work in self._ready_work(node, ready):
                    yielded_work = True
                    yield work
            if timeout_nsec == 0:
                raise TimeoutException()
        if self._is_shutdown:
            self._cache = None
            raise ShutdownException()
        if condition():
            raise ConditionReachedException()

    def _ready_work(self, node: Node, ready: dict) -> Iterable[tuple]:
        """Yield handlers for one node's ready timers, subscriptions, guards, clients, services.

        Each is made only when it is due (the previous one has run by then).
        """
        if ready['timer']:
            for timer in node.timers:
                if timer.handle.pointer in ready['timer'] and self._timer_due(timer) \
                        and timer.callback_group.can_execute(timer):
                    yield self._make_handler(timer, node, self._take_timer), timer, node
        if ready['subscription']:
            for subscription in node.subscriptions:
                if subscription.handle.pointer in ready['subscription'] and \
                        subscription.callback_group.can_execute(subscription):
                    yield (self._make_handler(subscription, node, self._take_subscription),
                           subscription, node)
        # By the mark, not by this wait's ready list (as rclpy does): intra_process marks a
        # guard condition it triggers from another thread, whose trigger rmw can lose.
        for guard in node.guards:
            if guard._executor_triggered and guard.callback_group.can_execute(guard):
                yield self._make_handler(guard, node, self._take_guard_condition), guard, node
        if ready['client']:
            for client in node.clients:
                if client.handle.pointer in ready['client'] and \
                        client.callback_group.can_execute(client):
                    yield self._make_handler(client, node, self._take_client), client, node
        if ready['service']:
            for service in node.services:
                if service.handle.pointer in ready['service'] and \
                        service.callback_group.can_execute(service):
                    yield self._make_handler(service, node, self._take_service), service, node

    @staticmethod
    def _timer_due(timer: Timer) -> bool:
        # rcl reports a cancelled timer as ready; rclpy checks again, so does this.
        try:
            return timer.handle.is_timer_ready()
        except InvalidHandle:
            return False

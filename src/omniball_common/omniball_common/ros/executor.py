"""The executor every omniball process spins: the cached-wait-set one where it is verified.

:class:`~omniball_common.ros.cached_wait_set_executor.CachedWaitSetExecutor` replaces
rclpy's private ``Executor._wait_for_ready_callbacks`` and works with the executor's private
attributes, so a release of rclpy that changed them could make it wait on the wrong
entities without an error. It was verified on rclpy 7.1 (Jazzy; ros-jazzy-rclpy 7.1.6 is
what ``requirements.txt`` pins). :func:`make_executor` therefore runs it only when the
installed rclpy is a 7.1 release and a self-test finds each internal it uses with the
shape it relies on: the methods' names and signatures, the attributes' types. Anywhere else
rclpy's own SingleThreadedExecutor runs, and one INFO line says why.
"""

from __future__ import annotations

import importlib.metadata
import inspect
import threading

from rclpy.callback_groups import CallbackGroup
from rclpy.context import Context
from rclpy.executors import Executor, SingleThreadedExecutor
from rclpy.guard_condition import GuardCondition
from rclpy.impl.implementation_singleton import rclpy_implementation
from rclpy.logging import get_logger
from rclpy.task import Task

#: The rclpy release line (major, minor) the cached executor was verified on.
VERIFIED_RCLPY = (7, 1)
#: Where rclpy's version is recorded: a ROS install has the ``rclpy`` distribution; the PyPI
#: build has ``ros-rclpy`` and the egg-info of the source it was built from (``rclpy``), and
#: both must be of the verified line.
RCLPY_DISTRIBUTIONS = ('rclpy', 'ros-rclpy')
#: The methods of rclpy's Executor it calls or overrides, with their parameters (self left
#: out). It calls them positionally, and rclpy calls the override by these names.
EXECUTOR_METHODS = {
    '_make_handler': ('entity', 'node', 'take_from_wait_list'),
    '_take_timer': ('tmr',),
    '_take_subscription': ('sub',),
    '_take_client': ('client',),
    '_take_service': ('srv',),
    '_take_guard_condition': ('gc',),
    '_take_waitable': ('waitable',),
    '_wait_for_ready_callbacks': ('timeout_sec', 'nodes', 'condition'),
    'can_execute': ('entity',),
}
#: The attributes of an Executor it reads or replaces, with their types.
EXECUTOR_ATTRIBUTES = {
    '_tasks': list,
    '_tasks_lock': type(threading.Lock()),
    '_guard': GuardCondition,
    '_sigint_gc': GuardCondition,
    '_is_shutdown': bool,
    '_context': Context,
}
#: What it uses of the rcl wait set and of the entities' handles (rclpy's C extension).
WAIT_SET_METHODS = ('clear_entities', 'add_subscription', 'add_client', 'add_service',
                    'add_timer', 'add_guard_condition', 'wait', 'get_ready_entities')
HANDLE_CLASSES = ('Subscription', 'Client', 'Service', 'Timer', 'GuardCondition', 'Context')
HANDLE_METHODS = ('pointer', '__enter__', '__exit__')
#: What its callback handler (``_make_handler``) uses: rclpy's Task and callback groups.
TASK_PARAMETERS = ('handler', 'args', 'kwargs', 'executor')
CALLBACK_GROUP_METHODS = ('beginning_execution', 'ending_execution', 'can_execute')
ENTITY_COUNTS = ('num_subscriptions', 'num_guard_conditions', 'num_timers', 'num_clients',
                 'num_services', 'num_events')


def installed_rclpy_versions() -> tuple[str, ...]:
    """Return the versions of the installed distributions of rclpy.

    The distributions are :data:`RCLPY_DISTRIBUTIONS`.
    """
    versions = set()
    for name in RCLPY_DISTRIBUTIONS:
        try:
            versions.add(importlib.metadata.version(name))
        except importlib.metadata.PackageNotFoundError:
            pass
    return tuple(sorted(versions))


def reason_unverified_version(versions: tuple[str, ...]) -> str | None:
    """Why these rclpy versions are not the verified release line, or None when they are."""
    if not versions:
        return 'the rclpy version is unknown (no rclpy or ros-rclpy distribution)'
    verified = '.'.join(map(str, VERIFIED_RCLPY))
    for version in versions:
        if tuple(version.split('.')[:2]) != tuple(map(str, VERIFIED_RCLPY)):
            return f'rclpy {version} is not the verified {verified}.x'
    return None


def reason_internals_differ(executor: Executor) -> str | None:
    """Why rclpy's internals are not what the cached executor relies on, or None.

    :param executor: a cached executor, just made, whose attributes are checked.
    """
    for name, parameters in EXECUTOR_METHODS.items():
        method = getattr(Executor, name, None)
        if not callable(method):
            return f'rclpy\'s Executor has no method {name}'
        found = tuple(inspect.signature(method).parameters)[1:]
        if found != parameters:
            return f'Executor.{name} takes {found}, not {parameters}'
    for name, kind in EXECUTOR_ATTRIBUTES.items():
        value = getattr(executor, name, None)
        if not isinstance(value, kind):
            return f'Executor.{name} is {type(value).__name__}, not {kind.__name__}'
    if not isinstance(getattr(executor._guard, '_executor_triggered', None), bool):
        return 'GuardCondition has no _executor_triggered flag'
    tracker = getattr(executor, '_work_tracker', None)
    if not (hasattr(tracker, '__enter__') and hasattr(tracker, '__exit__')):
        return 'Executor._work_tracker is no context manager'
    found = tuple(inspect.signature(Task).parameters)
    if found != TASK_PARAMETERS:
        return f'Task takes {found}, not {TASK_PARAMETERS}'
    missing = [name for name in CALLBACK_GROUP_METHODS if not hasattr(CallbackGroup, name)]
    if missing:
        return f'CallbackGroup lacks {", ".join(missing)}'
    try:
        from rclpy.waitable import NumberOfEntities
    except ImportError:
        return 'rclpy.waitable has no NumberOfEntities'
    wait_set = getattr(rclpy_implementation, 'WaitSet', None)
    missing = [name for name in WAIT_SET_METHODS if not hasattr(wait_set, name)]
    if missing:
        return f'rclpy\'s WaitSet lacks {", ".join(missing)}'
    for class_name in HANDLE_CLASSES:
        handle = getattr(rclpy_implementation, class_name, None)
        missing = [name for name in HANDLE_METHODS if not hasattr(handle, name)]
        if missing:
            return f'rclpy\'s {class_name} handle lacks {", ".join(missing)}'
    if not hasattr(getattr(rclpy_implementation, 'Timer', None), 'is_timer_ready'):
        return 'rclpy\'s Timer handle lacks is_timer_ready'
    counts = NumberOfEntities(0, 0, 0, 0, 0)
    missing = [name for name in ENTITY_COUNTS if not isinstance(getattr(counts, name, None), int)]
    if missing:
        return f'NumberOfEntities lacks {", ".join(missing)}'
    return None


def make_executor() -> Executor:
    """Return the cached executor where this rclpy is verified for it, else rclpy's own.

    Call it after ``rclpy.init``: it makes the executor on the default context, and the
    INFO line goes to rclpy's log.
    """
    reason = reason_unverified_version(installed_rclpy_versions())
    if reason is None:
        try:
            # Imported only now: it imports rclpy internals another release may not have.
            from omniball_common.ros.cached_wait_set_executor import CachedWaitSetExecutor
        except ImportError as error:
            reason = f'the cached executor does not import ({error})'
    if reason is None:
        executor = CachedWaitSetExecutor()
        reason = reason_internals_differ(executor)
        if reason is None:
            return executor
        executor.shutdown()
    get_logger('omniball.executor').info(
        f'{reason}: running rclpy\'s SingleThreadedExecutor, not the cached-wait-set one '
        f'verified on rclpy {".".join(map(str, VERIFIED_RCLPY))}')
    return SingleThreadedExecutor()

"""Process entry point shared by every omniball executable: spin, then stop safely.

rclpy's own SIGINT handler shuts the context down before ``finally`` runs, which would make
the last "zero command, drives disabled" messages impossible to send. So its handlers are
not installed; SIGINT and SIGTERM (installed explicitly: a process started in the
background by a shell inherits SIGINT ignored) ask the spin loop to end, and each node's
``stop_safely()`` runs while the context is still alive.

Arguments are checked before anything starts (:func:`checked_arguments`): ``--help`` is
answered and a typo costs one line and exit status 2, not an rclpy traceback after the nodes
began to come up.

The handlers only set a flag and wake the executor; they do not raise KeyboardInterrupt.
An exception raised from a signal handler surfaces in whatever Python code runs at that
instant, and when that is the message constructor rclpy calls inside ``take_message``,
pybind11 turns it into a RuntimeError ("Unable to convert call argument") that no
``except KeyboardInterrupt`` catches: the process would die instead of stopping safely.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import threading
from typing import Callable, Sequence

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.impl.implementation_singleton import rclpy_implementation
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rclpy.utilities import remove_ros_args

from omniball_common.ros.executor import make_executor
from omniball_common.thread_names import SWITCH_INTERVAL

#: How long a node's shutdown waits for its readers to acknowledge its final zero [s].
SHUTDOWN_ACK_TIMEOUT = 0.5


#: What every executable's ``--help`` says of the ROS arguments.
ROS_ARGUMENTS_HELP = ('ROS arguments follow --ros-args: -p NAME:=VALUE, --params-file FILE, '
                      '-r __ns:=/robot1, -r cmd_vel:=other/cmd_vel.')


def checked_arguments(args: list[str], description: str, epilog: str = '') -> list[str]:
    """Return ``args`` once ``--help`` is answered and what rclpy would refuse is ruled out.

    ``args`` has ``sys.argv``'s shape; what rclpy would refuse is ruled out by argparse's
    ``error`` (one line, exit status 2).

    rclpy takes any argument before ``--ros-args`` and ignores it, so ``driver_node --help``
    would start the node; those are the ones argparse sees, and there are none but ``-h``.

    :param description: the executable's one line for ``--help``.
    :param epilog: more for ``--help`` (ROS arguments are described in any case).
    """
    parser = argparse.ArgumentParser(
        prog=os.path.basename(args[0]) if args else None, description=description,
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog=f'{ROS_ARGUMENTS_HELP}\n{epilog}'.rstrip())
    try:
        plain = remove_ros_args(args)
    except rclpy_implementation.UnknownROSArgsError as error:
        parser.error(f'unknown ROS arguments {error}')
    except rclpy_implementation.RCLInvalidROSArgsError as error:
        # rcl appends the C source lines it passed through (", at …/arguments.c:415").
        parser.error(str(error).split(', at ')[0])
    parser.parse_args(plain[1:])
    return args


def run_nodes(factories: Sequence[Callable[[], Node]], args: list[str] | None = None) -> None:
    """Create the nodes, spin them until interrupted, then stop each one safely.

    All nodes share one single-threaded executor. Every callback in omniball is short and
    never waits for the bus (CAN work has its own threads), so one executor thread is
    enough, and it is the cheapest of rclpy's executors for this suite (the
    MultiThreadedExecutor's spinning also starves the CAN control thread of the GIL, and the
    experimental EventsExecutor busy-loops; doc/benchmarks.md compares them).
    :mod:`omniball_common.ros.cached_wait_set_executor` keeps the SingleThreadedExecutor's
    wait set between waits instead of rebuilding it; :func:`make_executor` runs it where
    rclpy is the verified release.

    A node with a ``finished`` future (a demo, a scripted run) ends the run when that
    future completes.
    """
    # The first node's module says what the executable is (its docstring's first line).
    module_doc = sys.modules[factories[0].__module__].__doc__ or ''
    args = checked_arguments(sys.argv if args is None else args,
                             module_doc.strip().splitlines()[0] if module_doc.strip() else '')
    sys.setswitchinterval(SWITCH_INTERVAL)
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    nodes: list[Node] = []
    executor = make_executor()
    stop_requested = threading.Event()

    def request_stop(signum: int, frame: object) -> None:
        stop_requested.set()
        executor.wake()
    signal.signal(signal.SIGINT, request_stop)
    signal.signal(signal.SIGTERM, request_stop)
    try:
        for factory in factories:
            if stop_requested.is_set():
                break
            nodes.append(factory())
        for node in nodes:
            executor.add_node(node)
        finished = [node.finished for node in nodes if hasattr(node, 'finished')]
        while (executor.context.ok() and not stop_requested.is_set()
               and not (finished and finished[0].done())):
            executor.spin_once()
    except ExternalShutdownException:
        pass
    finally:
        for node in reversed(nodes):
            stop = getattr(node, 'stop_safely', None)
            if stop is not None and rclpy.ok():
                stop()
        executor.shutdown()
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown()

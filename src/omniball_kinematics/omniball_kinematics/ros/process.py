"""Process entry point shared by every omniball executable: spin, then stop safely.

rclpy's own SIGINT handler shuts the context down before ``finally`` runs, which would make
the last "zero command, drives disabled" messages impossible to send. So the handlers are
not installed: SIGINT and SIGTERM both arrive as KeyboardInterrupt (installed explicitly:
a process started in the background by a shell inherits SIGINT ignored), and each node's
``stop_safely()`` runs while the context is still alive.
"""

from __future__ import annotations

import signal
from typing import Callable, Sequence

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from omniball_kinematics.ros.executor import make_executor


def _interrupt(signum: int, frame: object) -> None:
    raise KeyboardInterrupt


def run_nodes(factories: Sequence[Callable[[], Node]], args: list[str] | None = None) -> None:
    """Create the nodes, spin them until interrupted, then stop each one safely.

    All nodes share one single-threaded executor. Every callback in omniball is short and
    never waits for the bus (CAN work has its own threads), so one executor thread is
    enough, and it is the cheapest choice measured here: the whole suite in one process on
    the simulator takes 53 % of a core on rclpy's SingleThreadedExecutor, 64 % on the
    MultiThreadedExecutor (whose spinning also starved the CAN control thread into missed
    SYNC deadlines), and rclpy's experimental EventsExecutor busy-loops at 100 % even for
    one idle node. :mod:`omniball_kinematics.ros.executor` keeps the SingleThreadedExecutor's
    wait set between waits instead of rebuilding it, which takes another 15 points off.

    A node with a ``finished`` future (a demo, a scripted run) ends the run when that
    future completes.
    """
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    signal.signal(signal.SIGINT, _interrupt)
    signal.signal(signal.SIGTERM, _interrupt)
    nodes: list[Node] = []
    executor = make_executor()
    try:
        for factory in factories:
            nodes.append(factory())
        for node in nodes:
            executor.add_node(node)
        finished = [node.finished for node in nodes if hasattr(node, 'finished')]
        if finished:
            executor.spin_until_future_complete(finished[0])
        else:
            executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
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

"""Process entry point shared by every omniball executable: spin, then stop safely.

rclpy's own SIGINT handler shuts the context down before ``finally`` runs, which would make
the last "zero command, drives disabled" messages impossible to send. So the handlers are
not installed: SIGINT arrives as KeyboardInterrupt, SIGTERM is turned into one, and each
node's ``stop_safely()`` runs while the context is still alive.
"""

from __future__ import annotations

import signal
from typing import Callable, Sequence

import rclpy
from rclpy.executors import (ExternalShutdownException, MultiThreadedExecutor,
                             SingleThreadedExecutor)
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions


def _interrupt(signum: int, frame: object) -> None:
    raise KeyboardInterrupt


def run_nodes(factories: Sequence[Callable[[], Node]], args: list[str] | None = None) -> None:
    """Create the nodes, spin them until interrupted, then stop each one safely.

    One node spins on a single-threaded executor; several share a multi-threaded one (each
    node's callbacks stay mutually exclusive within the node). A node with a ``finished``
    future (a demo, a scripted run) ends the spin when that future completes.
    """
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    signal.signal(signal.SIGTERM, _interrupt)
    nodes: list[Node] = []
    executor = MultiThreadedExecutor() if len(factories) > 1 else SingleThreadedExecutor()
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
        # Callbacks still in flight finish first; the stops below need no executor.
        executor.shutdown()
        for node in reversed(nodes):
            stop = getattr(node, 'stop_safely', None)
            if stop is not None and rclpy.ok():
                stop()
            node.destroy_node()
        rclpy.try_shutdown()

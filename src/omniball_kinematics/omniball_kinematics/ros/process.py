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
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions


def _interrupt(signum: int, frame: object) -> None:
    raise KeyboardInterrupt


def run_nodes(factories: Sequence[Callable[[], Node]], args: list[str] | None = None) -> None:
    """Create the nodes, spin them until interrupted, then stop each one safely.

    One node spins on the default single-threaded executor; several share a
    multi-threaded one (each node's callbacks stay mutually exclusive within the node).
    """
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    signal.signal(signal.SIGTERM, _interrupt)
    nodes: list[Node] = []
    executor = MultiThreadedExecutor() if len(factories) > 1 else None
    try:
        for factory in factories:
            nodes.append(factory())
        if executor is None:
            rclpy.spin(nodes[0])
        else:
            for node in nodes:
                executor.add_node(node)
            executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        for node in reversed(nodes):
            stop = getattr(node, 'stop_safely', None)
            if stop is not None and rclpy.ok():
                stop()
            node.destroy_node()
        if executor is not None:
            executor.shutdown()
        rclpy.try_shutdown()

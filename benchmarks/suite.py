"""Starting the real omniball executables, measuring their CPU and memory, stopping them.

Two layouts, as the suite is deployed: ``bringup`` (cmd_vel_node, driver_node and
dynamics_node on one executor in one process) and one process per node (``cmd_vel_node``,
``driver_node``, ``dynamics_node``, as ``omniball.launch.py`` starts them); and for the
latency, bringup with a Twist publisher in its process (``benchmarks.bringup_with_teleop``).
The driver runs its embedded simulator (``can_interface:=virtual``): python-can's virtual
bus is in-process, so the emulated drives live in the driver's process. With ``--set
can_interface:=omniball_local`` they run in a process of their own instead (``sim_node``,
on a channel of that suite's own), as drives on a real bus do: the suite's figures then
count no emulated drive.
"""

from __future__ import annotations

import argparse
import itertools
import os
import signal
import subprocess
import sys
import time
from contextlib import contextmanager
from dataclasses import dataclass
from enum import Enum
from pathlib import Path
from typing import Iterator

import psutil

from omniball_driver.shared_config import shared_config_path

from benchmarks.ros_probe import REPO, DomainLease, Probe

VENV_BIN = Path(sys.executable).parent
#: The CAN interface between processes (omniball_driver.bus.unix_socket_bus).
LOCAL_BUS = 'omniball_local'
_channels = itertools.count()
#: Parameters every suite of this run gets (``--set name:=value``), under those a scenario
#: sets itself.
RUN_PARAMETERS: dict[str, str] = {}


def add_run_parameter_option(parser: argparse.ArgumentParser) -> None:
    """Give a benchmark's command line ``--set NAME:=VALUE`` (repeatable)."""
    parser.add_argument('--set', action='append', default=[], metavar='NAME:=VALUE',
                        help='a parameter for every node of every suite this run starts (as '
                        '-p does), e.g. control_process:=true; repeatable')


def take_run_parameters(parser: argparse.ArgumentParser, assignments: list[str]) -> None:
    """Put each ``NAME:=VALUE`` into :data:`RUN_PARAMETERS`."""
    for assignment in assignments:
        name, separator, value = assignment.partition(':=')
        if not separator or not name:
            parser.error(f'--set {assignment!r}: expected NAME:=VALUE')
        RUN_PARAMETERS[name] = value


STOP_TIMEOUT = 15.0


class Layout(Enum):
    """How the nodes are spread over processes."""

    ONE_PROCESS = 'one process (bringup)'
    ONE_PROCESS_TELEOP = 'one process (bringup and the Twist publisher)'
    PER_NODE = 'one process per node'


#: The processes of each layout: name → command.
COMMANDS = {
    Layout.ONE_PROCESS: {'bringup': [str(VENV_BIN / 'bringup')]},
    Layout.ONE_PROCESS_TELEOP: {'bringup': [sys.executable, '-m',
                                            'benchmarks.bringup_with_teleop']},
    Layout.PER_NODE: {name: [str(VENV_BIN / name)]
                      for name in ('cmd_vel_node', 'driver_node', 'dynamics_node')},
}


def peak_rss_bytes(pid: int) -> int | None:
    """VmHWM, the process's resident-set high-water mark (Linux), or None."""
    try:
        with open(f'/proc/{pid}/status', encoding='ascii') as status:
            for line in status:
                if line.startswith('VmHWM:'):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return None


#: Threads the suite names for the OS (omniball_common.thread_names), and what they are.
SIMULATOR_THREAD = 'simulator (emulated drives)'
NAMED_THREADS = {
    'control-loop': 'control loop',
    'supervisor': 'supervisor',
    'can-notifier': 'CAN receive (notifier)',
    'emulated-drives': SIMULATOR_THREAD,
}
EXECUTOR_THREAD = 'executor (main thread)'
DDS_THREADS = 'Fast DDS threads'
#: Every other thread, and those that ended within the window (their time is only in the
#: process's total): rclpy's, python-can's periodic sends, the emulated heartbeats.
OTHER_THREADS = 'other'
#: The driver's control process, all of its threads.
CONTROL_PROCESS = 'control process (all its threads)'


def thread_group(pid: int, tid: int) -> str:
    """Which part of a process a thread is, by the name the OS shows for it."""
    if tid == pid:
        return EXECUTOR_THREAD
    try:
        with open(f'/proc/{pid}/task/{tid}/comm', encoding='ascii', errors='replace') as comm:
            name = comm.read().strip()
    except OSError:
        return OTHER_THREADS
    if name.startswith('dds.'):
        return DDS_THREADS
    return NAMED_THREADS.get(name, OTHER_THREADS)


@dataclass(frozen=True)
class ProcessUsage:
    """One process over a measurement window."""

    cpu_percent: float
    peak_rss_bytes: int | None
    #: % of one core per thread group (thread_group), OTHER_THREADS the rest of the total.
    thread_cpu_percent: dict[str, float]


class Suite:
    """The suite's processes, started with ``parameters`` on the probe's domain.

    :param layout: one process or one per node.
    :param env: environment (the probe's domain, loopback only).
    :param parameters: ``-p name:=value`` for every process (a node ignores the names it
        does not declare); ``can_interface`` is virtual always.
    :param workdir: where each process's output goes (``<executable>.out``).
    :param namespace: the nodes' namespace ('' for none), as a launch file's gives it.
    """

    def __init__(self, layout: Layout, env: dict[str, str], parameters: dict[str, object],
                 workdir: Path, namespace: str = '') -> None:
        self.layout = layout
        self.workdir = workdir
        overrides = {'can_interface': 'virtual', **RUN_PARAMETERS, **parameters}
        arguments = ['--ros-args', '--params-file', str(shared_config_path())]
        for name, value in overrides.items():
            arguments += ['-p', f'{name}:={value}']
        if namespace:
            arguments += ['-r', f'__ns:=/{namespace}']
        self._prefix = f'{namespace}-' if namespace else ''
        self.processes: dict[str, subprocess.Popen] = {}
        self._outputs = {}
        #: The emulated drives' process, when they are not the driver's (not counted).
        self.drives: subprocess.Popen | None = None
        if overrides['can_interface'] == LOCAL_BUS:
            if 'can_channel' not in overrides:
                arguments += ['-p', f'can_channel:=bench-{next(_channels)}-{os.getpid()}']
            self.drives = self._start('sim_node', [str(VENV_BIN / 'sim_node'), *arguments], env)
        for name, command in COMMANDS[layout].items():
            self.processes[name] = self._start(name, [*command, *arguments], env)
        self._handles = {name: psutil.Process(p.pid) for name, p in self.processes.items()}
        self._window_start: tuple[float, dict[str, float]] | None = None

    def _start(self, name: str, command: list[str], env: dict[str, str]) -> subprocess.Popen:
        output = open(self.workdir / f'{self._prefix}{name}.out', 'w', encoding='utf-8')
        self._outputs[name] = output
        return subprocess.Popen(command, env=env, cwd=REPO, stdout=output,
                                stderr=subprocess.STDOUT)

    def _everything(self) -> dict[str, subprocess.Popen]:
        return {**self.processes, **({'sim_node': self.drives} if self.drives else {})}

    def alive(self) -> bool:
        return all(process.poll() is None for process in self._everything().values())

    # -- resources ------------------------------------------------------------------------
    def _cpu_seconds(self) -> dict[str, tuple[float, dict[int, float], float]]:
        """Per process: its CPU seconds, each live thread's, and its control process's.

        A control process (``control_process``) is a cost of its node: counted in it, as a
        thread group of its own.
        """
        seconds = {}
        for name, handle in self._handles.items():
            times = handle.cpu_times()
            threads = {thread.id: thread.user_time + thread.system_time
                       for thread in handle.threads()}
            children = 0.0
            for child in handle.children(recursive=True):
                try:
                    child_times = child.cpu_times()
                except psutil.NoSuchProcess:
                    continue
                children += child_times.user + child_times.system
            seconds[name] = (times.user + times.system + children, threads, children)
        return seconds

    def start_window(self) -> None:
        """Start measuring CPU time (every thread of every process)."""
        self._window_start = (time.monotonic(), self._cpu_seconds())

    def end_window(self) -> dict[str, ProcessUsage]:
        """CPU over the window as % of one core, and the peak RSS so far, per process."""
        started, before = self._window_start
        after = self._cpu_seconds()
        elapsed = time.monotonic() - started
        usage = {}
        for name, process in self.processes.items():
            total = after[name][0] - before[name][0]
            groups: dict[str, float] = {}
            for tid, seconds in after[name][1].items():
                group = thread_group(process.pid, tid)
                if group != OTHER_THREADS:
                    spent = seconds - before[name][1].get(tid, 0.0)
                    groups[group] = groups.get(group, 0.0) + spent
            control = after[name][2] - before[name][2]
            if control > 0.0:
                groups[CONTROL_PROCESS] = control
            # The process and its threads are read a moment apart: never below zero.
            groups[OTHER_THREADS] = max(0.0, total - sum(groups.values()))
            usage[name] = ProcessUsage(100.0 * total / elapsed, peak_rss_bytes(process.pid),
                                       {group: 100.0 * spent / elapsed
                                        for group, spent in groups.items()})
        return usage

    # -- stopping -------------------------------------------------------------------------
    def stop(self) -> dict[str, int]:
        """SIGINT to each process (as Ctrl-C and ros2 launch do), then wait.

        Kill a process that hangs. Returns the exit codes.
        """
        # The drives last, as a real bus's stay powered when the suite stops.
        for process in self.processes.values():
            if process.poll() is None:
                process.send_signal(signal.SIGINT)
        codes = {}
        for name, process in self._everything().items():
            if process is self.drives and process.poll() is None:
                process.send_signal(signal.SIGINT)
            try:
                codes[name] = process.wait(timeout=STOP_TIMEOUT)
            except subprocess.TimeoutExpired:
                process.kill()
                codes[name] = process.wait()
        for output in self._outputs.values():
            output.close()
        return codes

    def output_tail(self, lines: int = 20) -> str:
        """Return the last lines each process printed (for a failure report)."""
        text = []
        for name in self._everything():
            path = self.workdir / f'{self._prefix}{name}.out'
            content = path.read_text(encoding='utf-8', errors='replace').splitlines()
            text.append(f'--- {name}\n' + '\n'.join(content[-lines:]))
        return '\n'.join(text)


@contextmanager
def suite_on_own_domain(layout: Layout, parameters: dict[str, object],
                        workdir: Path) -> Iterator[tuple[Suite, Probe]]:
    """Yield a leased ROS_DOMAIN_ID, a probe on it and the suite started there.

    Afterwards all three are stopped and released, and a scenario that failed shows the suite's
    last output first.
    """
    lease = DomainLease()
    probe = Probe(lease.domain_id)
    try:
        suite = Suite(layout, probe.env(), parameters, workdir)
        try:
            yield suite, probe
        except Exception:
            print(suite.output_tail())
            raise
        finally:
            suite.stop()
    finally:
        probe.close()
        lease.release()

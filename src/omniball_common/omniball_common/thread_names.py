"""Python thread names shown to the operating system as well.

Python 3.11 keeps a thread's name to itself, and a new thread inherits the OS name of the
one that started it: every thread of a node shows as the executable in ``top -H``,
``ps -L`` and /proc/<pid>/task/<tid>/comm, so nobody can tell the control loop from the
emulated drives by their CPU. Linux keeps up to 15 bytes of name per thread, and a process
may rename any of its threads through /proc; elsewhere names stay Python's only.

Also the switch interval every omniball process runs its threads with.
"""

from __future__ import annotations

import threading

#: Python's thread switch interval in every omniball process [s] (CPython's default: 5 ms):
#: the longest a thread that wants the GIL waits while another runs Python. The control
#: thread wakes for each cycle and must take the GIL from the executor, the CAN receive
#: thread or the emulated drives, so a shorter interval shortens its wait; below 0.5 ms
#: nothing more is gained (doc/benchmarks.md has the SYNC period's tail for each value).
SWITCH_INTERVAL = 0.0005

#: Bytes Linux keeps of a thread's name (TASK_COMM_LEN 16, with the terminating NUL).
OS_NAME_BYTES = 15


def show_to_os(thread: threading.Thread, name: str | None = None) -> bool:
    """Give a started thread of this process its name (or ``name``) in the OS too.

    :return: whether the OS took it (False off Linux, or for a thread not running).
    """
    # An ended thread's id may already be another thread's, which must keep its own name.
    if getattr(thread, 'native_id', None) is None or not thread.is_alive():
        return False
    text = (name or thread.name).encode('ascii', 'replace')[:OS_NAME_BYTES]
    try:
        with open(f'/proc/self/task/{thread.native_id}/comm', 'wb') as comm:
            comm.write(text)
    except OSError:
        return False
    return True

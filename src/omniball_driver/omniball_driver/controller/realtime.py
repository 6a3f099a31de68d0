"""Real-time scheduling for the control thread, where the system allows it.

On a loaded machine an ordinary thread can wait hundreds of milliseconds for a core, and the
drives, which watch the master's SYNC, RPDOs and heartbeat, then stop for a master that is
alive. A SCHED_FIFO thread runs before every ordinary one. Linux grants it to root, to a
process with CAP_SYS_NICE, or within RLIMIT_RTPRIO (e.g. ``@realtime - rtprio 99`` in
/etc/security/limits.conf); elsewhere the request is refused and the thread runs as before:
the caller says so in diagnostics.

Python threads still take turns for the GIL: the priority shortens the wait for a core,
not the wait for the interpreter.
"""

from __future__ import annotations

import os

#: SCHED_FIFO priorities Linux offers (sched_get_priority_min/max).
PRIORITY_RANGE = (1, 99)


def request_for_this_thread(priority: int) -> str:
    """Ask for SCHED_FIFO at ``priority`` for the calling thread (0: leave it alone).

    :return: what was granted, for diagnostics: 'off', 'SCHED_FIFO <priority>' or
        'refused: <the system's reason>'.
    """
    if priority == 0:
        return 'off'
    if not hasattr(os, 'sched_setscheduler'):
        return 'refused: this system has no sched_setscheduler'
    try:
        # pid 0 is the calling thread: Linux schedules threads, not processes.
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (OSError, ValueError) as error:
        return f'refused: {error}'
    return f'SCHED_FIFO {os.sched_getparam(0).sched_priority}'

"""Real-time scheduling for the control loops: SCHED_FIFO where the OS allows it.

On a loaded machine a normal-priority loop wakes late (docs/deploy.md, Measured: with two other
busy threads on a shared 2-vCPU VM, `dbhl deploy`'s control period p99 was 27-28 ms for
20 ms at normal priority, 21.1 ms under SCHED_FIFO). Call this before the DDS participant is
made: the middleware's threads inherit the policy from the thread that starts them.
"""

from __future__ import annotations

import os
import sys


def request_realtime(priority: int, who: str) -> bool:
    """Switch this thread to SCHED_FIFO at `priority`; a warning (not an error) when denied."""
    if not 1 <= priority <= 99:
        from dbhl.errors import DbhlError

        raise DbhlError(f"--realtime priority {priority} is out of range; allowed: 1..99")
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (AttributeError, PermissionError, OSError) as err:
        print(f"{who}: warning: SCHED_FIFO {priority} not granted ({err}); running at normal "
              f"priority (as root, or with CAP_SYS_NICE / an rtprio limit, it would be)",
              file=sys.stderr)
        return False
    return True

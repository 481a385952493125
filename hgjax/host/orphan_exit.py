"""Imported first by the picture workers' forkserver (`workers.Workers`): the server
exits once the process that started it is gone.

Python's forkserver learns that its caller has ended from a pipe it reads only after it
has imported its preload modules, which takes seconds (tens of seconds on a loaded
machine); a caller killed outright in that window would leave the server running until
those imports end. Importing this module arms a timer that checks, every `PERIOD_S`, that
the server still has its first parent. Interval timers are not inherited across `fork`,
so the workers the server forks carry none (they have `workers._exit_with`); the timer's
signal restarts the system calls it interrupts.
"""

import os
import signal

PERIOD_S = 0.25
"""Seconds between two looks at the parent."""

_PARENT = os.getppid()


def _look(_signum, _frame) -> None:
    if os.getppid() != _PARENT:
        os._exit(1)


signal.signal(signal.SIGALRM, _look)
signal.siginterrupt(signal.SIGALRM, False)
signal.setitimer(signal.ITIMER_REAL, PERIOD_S, PERIOD_S)

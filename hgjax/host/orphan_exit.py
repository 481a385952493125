"""Imported first by the picture workers' forkserver (`workers.Workers`): the server
exits once the process that started it is gone.

Python's forkserver learns that its caller has ended from a pipe it reads only after it
has imported its preload modules, which takes seconds (tens of seconds on a loaded
machine); a caller killed outright in that window would leave the server running until
those imports end. Importing this module arms a timer that checks, every `PERIOD_S`, that
the server's parent is still its caller (`CALLER`). Interval timers are not inherited across `fork`,
so the workers the server forks carry none (they have `workers._exit_with`); the timer's
signal restarts the system calls it interrupts.
"""

import os
import signal

PERIOD_S = 0.25
"""Seconds between two looks at the parent."""

CALLER = "HGJAX_CALLER_PID"
"""The environment variable in which `workers.Workers` gives the server its caller's pid:
a caller killed while the server's interpreter starts, before this import, is then seen
too (the server's parent would already be another process by now)."""

_PARENT = int(os.environ.get(CALLER, os.getppid()))


def _look(_signum, _frame) -> None:
    if os.getppid() != _PARENT:
        os._exit(1)


signal.signal(signal.SIGALRM, _look)
signal.siginterrupt(signal.SIGALRM, False)
signal.setitimer(signal.ITIMER_REAL, PERIOD_S, PERIOD_S)
_look(None, None)  # a caller gone before this import

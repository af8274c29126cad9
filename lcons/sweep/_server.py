"""The first module the local workers' fork server imports (lcons.sweep.engine.start_worker_server).

It ignores SIGINT, as the server does once it has imported the rest: a terminal's Ctrl-C reaches
the whole process group, and the sweep's own process is the one to stop its cluster (the server
starts with SIGINT blocked, for the interpreter's start-up; workers forked from it ignore SIGINT
too, and their nannies stop them with SIGTERM). On Linux the server dies with the sweep's process
(PR_SET_PDEATHSIG): it notices its parent is gone only once its imports are done, and those compile
the kernels when numba's cache is cold (a server orphaned that way ran 75 s).
"""

import os
import signal
import sys

signal.signal(signal.SIGINT, signal.SIG_IGN)
if sys.platform.startswith("linux"):
    import ctypes

    try:
        ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGKILL))  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):  # no prctl: the server ends once it notices (its imports done)
        pass
_parent = os.environ.get("LCONS_SWEEP_PID")
if _parent is not None and os.getppid() != int(_parent):  # gone before the line above
    os._exit(0)

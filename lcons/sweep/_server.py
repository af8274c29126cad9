"""The first module the local workers' fork server imports (lcons.sweep.engine.start_worker_server):
it ignores SIGINT while it imports the rest, as the server does once it has. A terminal's Ctrl-C
reaches the whole process group, and the sweep's own process is the one to stop its cluster; a
server interrupted while importing would print a traceback. Workers forked from it ignore SIGINT too
(their nannies stop them with SIGTERM)."""

import signal

signal.signal(signal.SIGINT, signal.SIG_IGN)

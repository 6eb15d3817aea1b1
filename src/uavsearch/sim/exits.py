"""The exit codes the commands share (docs/missions.md, "Exit codes"): `uavsearch mission` uses them
all, and a sweep or campaign stopped by a signal exits as an interrupted mission does."""

EXIT_OK = 0  # the mission ended (T_end, or every UAV done) and nothing failed
EXIT_FAILED = 1  # it ended abnormally: an agent or the monitor lost, a time-out; metrics.json says why
EXIT_USAGE = 2  # a bad argument or file: nothing was started
EXIT_SIGINT = 130  # Ctrl-C (128 + SIGINT)
EXIT_SIGTERM = 143  # SIGTERM (128 + SIGTERM)

"""Tools around missions, apart from the agent, the launcher and the monitor: figures, the runtime
comparison, the outside watcher."""

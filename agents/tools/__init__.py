"""Tools around missions, apart from the agent, launcher and monitor: figures, the runtime comparison, the outside watcher."""

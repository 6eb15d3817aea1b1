"""uavsearch.agents: the asyncio UAV agent process, the monitor and the launcher."""

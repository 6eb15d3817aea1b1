"""`uavsearch swarm`: seeded campaigns of whole worlds (scene, fault distribution, process faults,
an outsider, a heal) flown in the deterministic simulation with safety checked on every event and
liveness after the heal; failing seeds replay bit for bit and shrink to their smallest schedule."""

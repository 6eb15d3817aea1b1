"""uavsearch: distributed event-driven Bayesian multi-UAV search (Niu, Yi, Hong, Sensors 2026)."""

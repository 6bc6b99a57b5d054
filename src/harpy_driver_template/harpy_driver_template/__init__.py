"""Template of a Harpy hardware driver: topics, QoS, rates, watchdog, and where the bus I/O goes."""

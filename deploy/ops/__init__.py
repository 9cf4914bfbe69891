"""Running dgmem: the supervisor behind ``dgmem up``, the router, certificates, the recorder and
replay, the simulated robot driver, the graph client and the in-process runner ``dgmem train``."""

"""Looking at dgmem: benchmarks (``dgmem bench``), the live view, graph and scene plots."""

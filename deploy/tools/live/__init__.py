"""The live Foxglove view of a running stack (``dgmem up --live``, ``dgmem view``):
:mod:`.scene` turns the graph into Foxglove scene updates (pure), :mod:`.housemap` draws the
house's map from simulation ground truth, :mod:`.view` is the read-only Zenoh client that
serves them over foxglove-sdk's WebSocket server, and :mod:`.client` a minimal Foxglove
WebSocket client (the tests and ``dgmem bench live``)."""

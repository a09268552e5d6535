"""Live capture: sources, the online mapper, sinks (VMC, WebSocket), the recorder."""

"""Live capture: sources, the online mapper, sinks (VMC, WebSocket), the recorder."""

from . import ngimu, phone, slimevr  # noqa: F401 - device protocols add their URL schemes

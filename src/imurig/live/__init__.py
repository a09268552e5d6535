"""Live capture: sources, the online mapper, sinks (VMC, WebSocket), the recorder."""

from . import ngimu, phone, slimevr, ximu3net  # noqa: F401 - device protocols add their URL schemes

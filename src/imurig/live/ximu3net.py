"""x-io x-IMU3 live, through x-io's own ``ximu3`` package (``pip install 'imurig[ximu3]'``).

The package opens the connection and decodes the device's messages; imurig takes its
quaternion messages (``timestamp`` in microseconds of the device's clock, ``w, x, y, z``: the
orientation of the device relative to the Earth, North-West-Up as every x-io AHRS, imurig's
``xsens-nwu``) as samples of one sensor, times counted from the first.

* ``ximu3://IP:PORT[?id=NAME]``: TCP, imurig connecting to the device's TCP server.
* ``ximu3udp://IP:SEND_PORT?receive=PORT[&id=NAME]``: UDP, the device sending to this
  computer's ``PORT`` and listening for commands on ``IP:SEND_PORT``. The package listens on
  every interface, so this form needs ``--host`` whatever the IP.

The sensor is named ``NAME`` (default ``x-IMU3``). One source is one device: give a map of the
others' ids and run a session per device, or log several with the x-IMU3 GUI and read the
folder (:mod:`imurig.io.ximu3`).
"""

from __future__ import annotations

from ..errors import ImuRigError
from .sources import DEVICE_SCHEMES, FirstTime, Source, _id, _quat, _time

FRAME = "xsens-nwu"


def _package():
    try:
        import ximu3
    except ImportError:
        raise ImuRigError("x-IMU3 live input needs x-io's ximu3 package",
                          fix="pip install 'imurig[ximu3]'") from None
    return ximu3


class Ximu3Source(Source):
    """One x-IMU3 device through a ``ximu3.Connection`` (module docstring)."""

    frame = FRAME

    def __init__(self, config, name: str, what: str, **kw):
        super().__init__(**kw)
        ximu3 = _package()
        self.sid = _id(name)
        self.connection = ximu3.Connection(config)
        try:
            self.connection.open()
        except Exception as e:  # noqa: BLE001 - the package's own errors: one message
            raise ImuRigError(f"cannot open the x-IMU3 connection {what}: {e}"[:300],
                              fix="check the device's address and port, and that it is on "
                                  "and on this network") from None
        rebase = FirstTime()

        def quaternion(m) -> None:  # the package's thread: count and queue, never raise
            self._packet(lambda _, now: rebase([(_time(m.timestamp * 1e-6), self.sid,
                                                 _quat((m.w, m.x, m.y, m.z), self.sid),
                                                 now)]), m)

        self._callback = quaternion
        self.connection.add_quaternion_callback(quaternion)
        self.address = what

    def start(self) -> Ximu3Source:
        return self  # the package's own thread delivers the messages

    def stop(self) -> None:
        self._stop.set()
        try:
            self.connection.close()
        except Exception:  # noqa: BLE001, S110 - a connection already gone
            pass


def _options(query: str, spec: str, allowed: tuple[str, ...]) -> dict[str, str]:
    out = {}
    for part in filter(None, query.split("&")):
        k, _, v = part.partition("=")
        if k not in allowed or not v:
            raise ImuRigError(f"cannot read {part!r} in the source {spec!r}",
                              expected=", ".join(f"{a}=..." for a in allowed),
                              fix="write e.g. ximu3udp://192.168.1.50:9000?receive=8000")
        out[k] = v
    return out


def open_tcp(host: str, port, query: str, spec: str) -> Ximu3Source:
    opts = _options(query, spec, ("id",))
    if port is None:
        raise ImuRigError(f"the source {spec!r} needs the device's TCP port",
                          fix="write ximu3://IP:PORT (the port in the device's settings)")
    return Ximu3Source(_package().TcpConnectionConfig(host, port), opts.get("id", "x-IMU3"),
                       f"tcp://{host}:{port}")


def open_udp(host: str, port, query: str, spec: str) -> Ximu3Source:
    opts = _options(query, spec, ("id", "receive"))
    try:
        receive = int(opts.get("receive", ""))
    except ValueError:
        receive = -1
    if port is None or not 0 < receive <= 65535:
        raise ImuRigError(f"the source {spec!r} needs the device's send port and ?receive=",
                          expected="ximu3udp://IP:SEND_PORT?receive=PORT",
                          fix="write e.g. ximu3udp://192.168.1.50:9000?receive=8000")
    return Ximu3Source(_package().UdpConnectionConfig(host, port, receive),
                       opts.get("id", "x-IMU3"), f"udp://{host}:{port} receiving on {receive}")


DEVICE_SCHEMES["ximu3"] = open_tcp
DEVICE_SCHEMES["ximu3udp"] = open_udp

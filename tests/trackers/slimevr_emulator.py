"""A SlimeVR firmware tracker, emulated from the packet layouts of SlimeVR-Tracker-ESP
(``src/network/packets.h``, ``connection.cpp``): the handshake repeated every ``retry``
seconds until the server's ``Hey OVR =D 5`` reply, sensor info, feature flags, rotation
data (type 17, ``x y z w`` float32 big-endian) alone or in bundles (type 100), battery,
signal and temperature packets, and answers to the server's heartbeats (type 1 -> type 0) and
pings (the datagram sent back). Written independently of :mod:`imurig.live.slimevr`."""

from __future__ import annotations

import socket
import struct
import threading
import time

HEY = b"Hey OVR =D 5"


class Tracker:
    """One device (one MAC) with ``sensors`` sensor ids, talking to ``server``."""

    def __init__(self, mac: bytes, server: tuple, sensors=(0, 1), *, bundle: bool = False,
                 drop_replies: int = 0, retry: float = 0.2):
        self.mac, self.server, self.sensors = mac, server, list(sensors)
        self.bundle, self.drop_replies, self.retry = bundle, drop_replies, retry
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.number = 0
        self.connected = threading.Event()
        self.handshakes_sent = self.replies_seen = 0
        self.heartbeats = self.pings = self.acks = self.features = 0
        self.server_features = None
        self.mute = False  # vanished: sends nothing, answers nothing
        self._stop = threading.Event()
        self._rx = threading.Thread(target=self._listen, daemon=True)
        self._rx.start()

    # -- wire ------------------------------------------------------------------------------
    def _header(self, kind: int) -> bytes:
        self.number += 1
        return struct.pack(">IQ", kind, self.number)

    def _send(self, data: bytes) -> None:
        if not self.mute:
            self.sock.sendto(data, self.server)

    def handshake(self, timeout: float = 10.0) -> None:
        """Repeat the discovery handshake until the server replies (or fail)."""
        self.connected.clear()
        self.number = 0
        firmware = b"0.5.0"
        body = struct.pack(">iiiiiii", 3, 5, 2, 0, 0, 0, 19) + bytes([len(firmware)]) + \
            firmware + self.mac
        deadline = time.monotonic() + timeout
        while not self.connected.is_set():
            if time.monotonic() > deadline:
                raise TimeoutError("no handshake reply")
            self.sock.sendto(struct.pack(">IQ", 3, 0) + body, self.server)
            self.handshakes_sent += 1
            self.connected.wait(self.retry)
        for s in self.sensors:  # sensor info: id, state ok, IMU type
            self._send(self._header(15) + bytes([s, 1, 10]))
        self._send(self._header(22) + b"\x00")  # feature flags

    def _listen(self) -> None:
        while not self._stop.is_set():
            try:
                data, _ = self.sock.recvfrom(2048)
            except TimeoutError:
                continue
            except OSError:
                return
            if self.mute:
                continue
            if data[:1] == b"\x03" and data[1:13] == HEY:
                self.replies_seen += 1
                if self.replies_seen > self.drop_replies:
                    self.connected.set()
                continue
            if len(data) < 4:
                continue
            kind = struct.unpack_from(">I", data)[0]
            if kind == 1:
                self.heartbeats += 1
                self._send(self._header(0))
            elif kind == 10:
                self.pings += 1
                self._send(data)  # the firmware returns the ping as it came
            elif kind == 15:
                self.acks += 1
            elif kind == 22:
                self.features += 1
                self.server_features = data[12:]

    # -- data ------------------------------------------------------------------------------
    @staticmethod
    def _rotation(sensor: int, q_wxyz) -> bytes:
        w, x, y, z = (float(v) for v in q_wxyz)
        return bytes([sensor, 1]) + struct.pack(">ffff", x, y, z, w) + b"\x00"

    def send_rotations(self, quats: dict) -> None:
        """``{sensor id: (w, x, y, z)}``: one datagram per sensor, or one bundle."""
        if self.bundle:
            items = b"".join(struct.pack(">H", 4 + 19) + struct.pack(">I", 17)
                             + self._rotation(s, q) for s, q in quats.items())
            self._send(self._header(100) + items)
        else:
            for s, q in quats.items():
                self._send(self._header(17) + self._rotation(s, q))

    def send_status(self, battery: float, volts: float, dbm: int, celsius: float) -> None:
        self._send(self._header(12) + struct.pack(">ff", volts, battery))
        self._send(self._header(19) + struct.pack(">Bb", 255, dbm))
        for s in self.sensors:
            self._send(self._header(20) + struct.pack(">Bf", s, celsius))

    def close(self) -> None:
        self._stop.set()
        self._rx.join(1)
        self.sock.close()

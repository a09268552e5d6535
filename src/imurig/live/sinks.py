"""Live sinks: VMC (OSC over UDP) to Unity/VSeeFace, WebSocket frames to the browser viewer.

VMC receivers apply rotations to a *normalised* humanoid whose T-pose has identity rotation in
every bone (Unity's Humanoid muscle space, UniVRM's normalised bones). So the VMC sink is fed
by a mapper onto :func:`normalised_humanoid`: imurig's built-in rig ``a`` (every joint frame
world-aligned at rest) written in Unity's left-handed frame, whose local rotations are exactly
"world rotation relative to the T-pose, made local down the HumanBodyBones hierarchy".
"""

from __future__ import annotations

import asyncio
import json
import socket
import struct
import threading

import numpy as np

from .. import quat as Q
from ..errors import ImuRigError
from ..loopback import check_port, host_ok, listen_error, origin_ok
from ..rigs import builtin_rig
from ..skeleton import Skeleton

VMC_PORT = 39539
F32_MAX = float(np.finfo(np.float32).max)


def normalised_humanoid() -> Skeleton:
    """The humanoid VMC receivers drive: identity T-pose rotations, Unity frame, meters."""
    return builtin_rig("a").in_frame("unity")


def unity_bone_name(canonical: str) -> str:
    """``leftUpperArm`` -> ``LeftUpperArm`` (Unity HumanBodyBones)."""
    return canonical[0].upper() + canonical[1:]


def parse_hostport(spec: str, default_port: int) -> tuple[str, int]:
    host, _, port = spec.rpartition(":") if ":" in spec else (spec, "", "")
    try:
        return (host or "127.0.0.1"), int(port) if port else default_port
    except ValueError:
        raise ImuRigError(f"cannot read {spec!r} as HOST:PORT",
                          fix="write e.g. 127.0.0.1:39539") from None


def _pad(b: bytes) -> bytes:
    """OSC strings: NUL-terminated, padded to a multiple of 4 bytes."""
    return b + b"\0" * (4 - len(b) % 4)


def _msg(address: str, tags: str, *strings: str, floats: int = 0) -> bytes:
    """An OSC message head: address, type tags (the given ones plus ``floats`` × ``f``) and
    the string arguments; the caller appends the packed numbers."""
    out = _pad(address.encode()) + _pad(("," + tags + "f" * floats).encode())
    return out + b"".join(_pad(x.encode()) for x in strings)


class VmcSink:
    """Sends one OSC bundle per frame: ``/VMC/Ext/Root/Pos``, ``/VMC/Ext/Bone/Pos`` per bone
    (name, local position, local rotation x y z w in Unity's frame), ``/VMC/Ext/OK``,
    ``/VMC/Ext/T``. Every numeric argument of the pose messages is a float (``f``).

    Root motion travels in ``/VMC/Ext/Root/Pos`` (docs/live.md, "Root motion over VMC"): the root
    object moves by the hips' displacement from their rest position, and the hips'
    ``/VMC/Ext/Bone/Pos`` keeps their rest offset. Receivers apply the root by default
    (room-scale movement) and many turn bone positions off (they stretch a different
    avatar), so the character walks either way, and where both are applied the hips end
    up where the sender's are: ``p_hips = p_root + offset_hips``."""

    def __init__(self, host: str = "127.0.0.1", port: int = VMC_PORT,
                 skeleton: Skeleton | None = None):
        self.skeleton = skeleton or normalised_humanoid()
        if self.skeleton.frame != "unity":
            raise ValueError("VMC needs the skeleton in the unity frame")
        bone_of = self.skeleton.bone_of_joint()
        self.joints = [j for j in range(self.skeleton.n_joints) if j in bone_of]
        self.names = [unity_bone_name(bone_of[j]) for j in self.joints]
        self.positions = self.skeleton.offsets[self.joints].astype(float)
        self._bone_heads = [_msg("/VMC/Ext/Bone/Pos", "s", n, floats=7) for n in self.names]
        self.address = (host, port)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sent = 0
        self.failed = 0
        self.last_error: str | None = None

    def root_position(self, root_translation=None) -> np.ndarray:
        """Where ``/VMC/Ext/Root/Pos`` puts the root object (3,), Unity frame: the root
        parent's position, moved by the root joint's displacement ``root_translation -
        offsets[root]`` (both in the root parent's coordinates; None: no displacement)."""
        sk = self.skeleton
        if root_translation is None:
            return sk.root_parent_position.astype(float)
        r = int(np.argmax(sk.parents < 0))
        d = np.asarray(root_translation, float) - sk.offsets[r]
        return sk.root_parent_position + Q.rotate(sk.root_parent, d)

    def bundle(self, t: float, local: np.ndarray, root_translation=None) -> bytes:
        """The datagram for local rotations ``q_PJ`` (J, 4) w-first of :attr:`skeleton` and
        the root joint's translation (3,) in its parent's coordinates (None: at rest)."""
        root = np.clip(self.root_position(root_translation), -F32_MAX, F32_MAX)
        if not np.all(np.isfinite(root)):  # a NaN root is sent as no displacement
            root = self.root_position(None)
        parts = [_msg("/VMC/Ext/Root/Pos", "s", "root", floats=7)
                 + struct.pack(">7f", root[0], root[1], root[2], 0.0, 0.0, 0.0, 1.0)]
        q = local[self.joints]
        vals = np.concatenate((self.positions, Q.to_xyzw(q)), axis=1).astype(">f4")
        parts += [p + v.tobytes() for p, v in zip(self._bone_heads, vals, strict=True)]
        parts.append(_msg("/VMC/Ext/OK", "i") + struct.pack(">i", 1))  # "loaded" is an int
        # float32 like every VMC number: a time beyond its range is sent as its largest value
        parts.append(_msg("/VMC/Ext/T", "f") + struct.pack(">f", max(-F32_MAX, min(t, F32_MAX))))
        return b"#bundle\0" + struct.pack(">Q", 1) + b"".join(
            struct.pack(">i", len(m)) + m for m in parts)

    def send(self, t: float, local: np.ndarray, root_translation=None) -> None:
        """One frame; a failed send (receiver's host unreachable, no route) is counted in
        :attr:`failed`: the session goes on and the next frame tries again."""
        try:
            self.sock.sendto(self.bundle(t, local, root_translation), self.address)
        except OSError as e:
            self.failed += 1
            self.last_error = e.strerror or str(e)
            return
        self.sent += 1

    def close(self) -> None:
        self.sock.close()


class WebSocketSink:
    """Broadcasts ``{"t": s, "bones": {joint name: [x, y, z, w]}}`` (local rotations of the
    session's rig, glTF order) to every connected browser; a slow client is skipped. With
    root motion the frame also has ``"root": [x, y, z]``, the root joint's position in its
    parent node's units (the translation a glTF node takes: :attr:`root_scale` divided out),
    and ``"contact": [left, right]``, whether each foot is planted.

    Only loopback may connect: the opening handshake needs ``Host`` = a loopback name with this
    port and no ``Origin`` (a non-browser client) or one of :attr:`origins` (the live viewer
    page's, added once it is served); a foreign or ``null`` Origin is answered 403, so no web
    page elsewhere can read the motion stream."""

    open_timeout = 10.0  # seconds for a client's opening handshake; then it is dropped

    def __init__(self, names: list[str], host: str = "127.0.0.1", port: int = 0,
                 flag: str = "--ws-port", root_scale: float = 1.0):
        import websockets.asyncio.server as ws_server

        check_port(port, flag)
        self.names = names
        self.root_scale = float(root_scale) or 1.0
        self.clients: set = set()
        self.origins: set[str] = set()
        self.last: str | None = None  # sent to a viewer as soon as it connects
        self.loop = asyncio.new_event_loop()
        ready = threading.Event()
        failed: list[OSError] = []

        def guard(conn, request):
            if host_ok(request.headers.get_all("Host"), self.port) and \
                    origin_ok(request.headers.get_all("Origin"), self.origins):
                return None
            return conn.respond(403, "forbidden: only 127.0.0.1 and the live viewer page\n")

        async def handler(conn):
            if self.last is not None:
                await conn.send(self.last)
            self.clients.add(conn)
            try:
                await conn.wait_closed()
            finally:
                self.clients.discard(conn)

        async def main():
            try:
                self.server = await ws_server.serve(handler, host, port, process_request=guard,
                                                    max_size=4096,
                                                    open_timeout=self.open_timeout)
            except OSError as e:
                failed.append(e)
                ready.set()
                return
            self.port = self.server.sockets[0].getsockname()[1]
            ready.set()
            await self.server.wait_closed()

        self.thread = threading.Thread(target=self.loop.run_until_complete, args=(main(),),
                                       daemon=True)
        self.thread.start()
        ready.wait(30)
        if failed:
            self.thread.join(timeout=5)
            raise listen_error(port, flag, failed[0])
        self.url = f"ws://{host}:{self.port}"

    def send(self, t: float, local: np.ndarray, root=None, contact=None) -> None:
        """One frame: local rotations (J, 4) w-first; ``root`` (3,) the root joint's
        translation in world units (None: at rest); ``contact`` planted flags per foot."""
        xyzw = np.round(Q.to_xyzw(local), 6).tolist()
        msg = {"t": t, "bones": dict(zip(self.names, xyzw, strict=True))}
        if root is not None:
            msg["root"] = np.round(np.asarray(root, float) / self.root_scale, 6).tolist()
        if contact is not None:
            msg["contact"] = [bool(c) for c in contact]
        text = json.dumps(msg)
        self.last = text
        if not self.clients:
            return

        async def push():
            for c in list(self.clients):
                try:
                    await asyncio.wait_for(c.send(text), 0.05)
                except Exception:  # a closed or slow viewer must not stop the session
                    self.clients.discard(c)

        asyncio.run_coroutine_threadsafe(push(), self.loop)

    def close(self) -> None:
        if hasattr(self, "server"):
            self.loop.call_soon_threadsafe(self.server.close)
        self.thread.join(timeout=2)

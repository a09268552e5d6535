"""``imurig live``: sensors stream in, the character moves (VMC, browser), samples recorded."""

from __future__ import annotations

import argparse
import sys
import threading

from .raw_args import add_mag_flags, add_unit_flags, units_of

EXAMPLE = """example:
  imurig live --source udp://127.0.0.1:9000 --map suit.toml --vmc 127.0.0.1:39539
  imurig live --source replay:walk.csv --rig character.glb --record session.csv
  imurig live --source replay:walk.csv --view 8080 --ws-port 8081   # page on :8080
  imurig live --source osc://127.0.0.1:9001 --sensors hips,rightUpperArm --tpose still:2
  imurig live --source udp://127.0.0.1:9000 --sensors hips,rightUpperArm --frame enu \\
      --rate 100 --acc-unit g --gyr-unit deg/s --mag --vmc --record take1.csv
  imurig live --source udp://127.0.0.1:9000 --map suit.toml --frame enu --rate 100 \\
      --no-mag --squat --vmc             # 6-axis: T-pose, then squat + s Enter
  imurig live --source slimevr://0.0.0.0:6969 --host --map trackers.toml --vmc
                                         # SlimeVR trackers (ids MAC/sensor, --squat on)

Packets: JSON {"t": s, "sensors": {"<id>": [w,x,y,z]}} over UDP, or OSC
/imurig/sensor s f f f f [f] (id, w, x, y, z, time); /imurig/tpose captures the T-pose.
Raw input: a sensor may send {"acc": [ax,ay,az], "gyr": [gx,gy,gz], "mag": [mx,my,mz]}
(mag optional) instead of [w,x,y,z], OSC /imurig/raw s f f f f f f [f f f] [f] (id, acc,
gyr, optional mag, time) or serial lines id,ax,ay,az,gx,gy,gz[,mx,my,mz][,t]. Raw sensors
are fused live with the causal VQF filter into the --frame earth frame; --rate is then
required (it is not estimated; a sensor whose time stamps contradict it by more than
10 % is no longer fused, and the terminal says so), units as --acc-unit/--gyr-unit/
--mag-unit (default m/s2, rad/s, uT), --mag/--no-mag as in imurig fuse. --record keeps
the fused orientations.
Type t + Enter in the terminal, or POST /tpose to the control URL printed at start with the
session's token (curl -X POST -H 'X-Imurig-Token: TOKEN' URL/tpose), to capture the T-pose
(docs/live.md; its "Security" section says who may use the local ports).
6-axis sensors (--no-mag, or sensors without a magnetometer) each have their own heading
zero; --squat adds the two-pose heading procedure: after the T-pose, squat (knees forward,
hips back, arms out in the T, heels up) and hold, then s + Enter, POST /squat, OSC
/imurig/squat or JSON {"squat": true} (or --squat still:N: taken after N s of holding it
still). The heading offsets are printed and applied from then on. Later, standing in the
T-pose again facing forward: r + Enter, POST /reset, /imurig/reset or {"reset": true}
re-aligns them (yaw reset)."""


def register(sub) -> None:
    p = sub.add_parser("live", help="stream sensors to VMC (Unity, VSeeFace) and the browser",
                       epilog=EXAMPLE, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--source", required=True,
                   help="udp://HOST:PORT | osc://HOST:PORT | serial:///dev/ttyUSB0 | "
                        "replay:FILE[?speed=N] | slimevr://HOST:PORT (SlimeVR trackers) | "
                        "ngimu://HOST:PORT[,PORT] | ximu3://IP:PORT | "
                        "sensorlogger://HOST:PORT (phones; devices: docs/devices.md)")
    p.add_argument("--rig", help="character for the viewer and the recorded frames")
    p.add_argument("--map", help="sensor map (TOML): ids -> bones, earth frame")
    p.add_argument("--sensors", help="comma-separated bone names used as sensor ids (no map)")
    p.add_argument("--frame", help="earth frame of the incoming quaternions, and the one raw "
                                   "sensors are fused into (default xsens-nwu)")
    p.add_argument("--heading", default=None,
                   help="as in imurig retarget (default pelvis:+x; with --squat and no "
                        "hips sensor, 0 until the squat fixes every heading)")
    p.add_argument("--tpose", default="still:2",
                   help="first (the first complete sample), still:N (after N s standing "
                        "still, default still:2) or manual (/imurig/tpose, or t + Enter)")
    p.add_argument("--squat", nargs="?", const="manual", metavar="manual|still:N|off",
                   help="6-axis heading procedure: after the T-pose, capture a held squat "
                        "(s + Enter, POST /squat, /imurig/squat; still:N also after N s "
                        "holding it still) and correct each sensor's heading from it "
                        "(the default for slimevr://; off turns it off)")
    p.add_argument("--vmc", nargs="?", const="127.0.0.1:39539", metavar="HOST:PORT",
                   help="send VMC (default 127.0.0.1:39539)")
    p.add_argument("--view", nargs="?", const=0, type=int, metavar="PORT",
                   help="serve the live viewer page on 127.0.0.1:PORT (default: a free port) "
                        "and stream the frames to it, e.g. --view 8080")
    p.add_argument("--ws-port", type=int, default=0, metavar="PORT",
                   help="with --view: the port of the frames' WebSocket (default: a free "
                        "one), e.g. --ws-port 8081")
    p.add_argument("--record", metavar="OUT", help="append every sample (and mapped frame)")
    p.add_argument("--root", default="auto", choices=("auto", "legs", "fixed"),
                   help="root motion as imurig retarget, to VMC, the viewer and the "
                        "recorded frames: legs (from the thigh and shank sensors the character "
                        "walks, and the legs' IK keeps each planted foot put), auto (the same "
                        "root motion with the sensors' rotations untouched when those sensors "
                        "are mapped, else in place; default), fixed (in place)")
    p.add_argument("--free-limbs", default="relaxed", choices=("relaxed", "rest", "tpose"),
                   help="bones no sensor drives, as imurig retarget: relaxed (arms hang; "
                        "default), rest (the rig's rest pose) or tpose (held in the T-pose)")
    p.add_argument("--pose", default="t", type=str.lower, choices=("t", "n", "a"),
                   help="the pose stood at the T-pose capture: t (arms out; default), n (arms "
                        "at the sides, palms in) or a (arms 45° down)")
    p.add_argument("--duration", type=float, help="stop after this many seconds")
    p.add_argument("--control-port", type=int, default=0, metavar="PORT",
                   help="HTTP control on 127.0.0.1 (POST /tpose, /squat, /reset with the "
                        "printed token, GET /status; default: a free port), e.g. 8770")
    p.add_argument("--host", action="store_true",
                   help="allow listening on a non-loopback address given in --source")
    raw = p.add_argument_group("raw input (accelerometer/gyroscope[/magnetometer] packets, "
                               "or a replayed raw file)")
    raw.add_argument("--rate", type=float, metavar="HZ",
                     help="the raw sensors' sample rate (required for raw packets; for a "
                          "replayed raw file only when it states none)")
    add_mag_flags(raw, "9-axis: use the magnetometer (raw samples without one are dropped)",
                  "6-axis: ignore the magnetometer (each sensor has its own heading zero)")
    add_unit_flags(raw, "of raw packets, default SI")
    p.set_defaults(func=run)


def _bones(args, source):
    from ..errors import ImuRigError
    from ..humanoid import BONES
    from ..recording import read_sensor_map, resolve_bones

    rec = getattr(source, "recording", None)
    frame = args.frame
    if args.map:
        m, map_frame = read_sensor_map(args.map)
        bones = resolve_bones(list(m), m, args.map)
        frame = frame or map_frame
    elif args.sensors:
        ids = [s.strip() for s in args.sensors.split(",") if s.strip()]
        bones = resolve_bones(ids)
        bad = [s for s in ids if s not in bones]
        if bad:
            raise ImuRigError("not bone names: " + ", ".join(bad),
                              expected=", ".join(BONES), fix="use --map for other sensor ids")
    elif rec is not None:
        bones = dict(rec.bones)
        if not bones:  # retarget would find them; a live session has seen no motion yet
            replayed = args.source.partition("?")[0].removeprefix("replay:")
            raise ImuRigError(
                f"the sensor ids of {replayed} name no segment, and a live session cannot "
                "find which sensor is where: it has not seen the motion yet",
                expected="a map from sensor ids to segments",
                fix=f"write one from the recording with `imurig assign {replayed} -o map.toml` "
                    "(about 10 s of walking), then pass --map map.toml")
    else:
        raise ImuRigError("a network source needs to know its sensors",
                          fix="pass --map suit.toml or --sensors hips,rightUpperArm,...")
    if rec is not None:
        frame = frame or rec.frame
    frame = frame or getattr(source, "frame", None)  # a device protocol's own earth frame
    return bones, frame or "xsens-nwu"


def start_viewer(session, rig_spec: str | None, tmp: str, port: int = 0):
    """Serve the viewer page for the session's rig on ``port``, driven by its WebSocket
    stream, which then accepts the page's origin."""
    from pathlib import Path

    import numpy as np

    from ..animation import Animation
    from ..loopback import loopback_origins
    from ..viewer.scene import SceneOptions, build_scene
    from ..viewer.server import Site, ViewerServer, find_three

    site = Site(find_three())
    rig = session.rig_mapper.rig
    if rig_spec and Path(rig_spec).suffix.lower() in (".glb", ".gltf", ".vrm", ".bvh"):
        path = Path(rig_spec)
    else:  # a built-in rig: its body as a GLB with a still clip
        still = Animation(rig, np.array([0.0, 1.0]), np.stack([rig.rest_local] * 2))
        path = still.save(Path(tmp) / f"{rig.name}.glb")
    config = build_scene(site, [str(path)], SceneOptions())
    config["live"] = {"ws": session.ws.url}
    site.connect.append(session.ws.url)
    site.set_config(config)
    viewer = ViewerServer(site, port=port, flag="--view").start()
    session.ws.origins |= loopback_origins(viewer.port)
    return viewer


def _seconds(mode: str, flag: str) -> float | None:
    """N of ``still:N`` (seconds), None for the other modes; a bad N is an error."""
    from ..errors import ImuRigError

    if not mode.startswith("still:"):
        return None
    try:
        n = float(mode.split(":", 1)[1])
    except ValueError:
        n = float("nan")
    if not n > 0:
        raise ImuRigError(f"{flag} {mode!r}: N is not a positive number of seconds",
                          fix=f"write e.g. {flag} still:2")
    return n


def _check_duration(duration: float | None) -> None:
    """``--duration`` is a finite positive number of seconds (NaN would never stop)."""
    import math

    from ..errors import ImuRigError

    if duration is not None and not (math.isfinite(duration) and duration > 0):
        raise ImuRigError(f"--duration {duration!r} is not a positive number of seconds",
                          fix="write e.g. --duration 60, or leave it out to run until Ctrl-C")


def run(args) -> int:
    import tempfile

    from ..live.control import ControlServer
    from ..live.session import Session
    from ..live.sinks import VMC_PORT, parse_hostport
    from ..live.sources import open_source
    from ..loopback import check_port, loopback_origins
    from ..mapping import DEFAULT_HEADING
    from ..rigs import load_rig

    for flag, port in (("--control-port", args.control_port), ("--view", args.view or 0),
                       ("--ws-port", args.ws_port)):
        check_port(port, flag)  # before anything opens: a bad value costs nothing
    if args.record:  # the take is appended to: never to the replayed file, the map or the rig
        from .outputs import check_output

        replayed = args.source.partition("?")[0][len("replay:"):] \
            if args.source.startswith("replay:") else None
        check_output(args.record, [replayed, args.map, args.rig], None, option="--record")
    units = units_of(args)
    _check_duration(args.duration)
    source = open_source(args.source, host_allowed=args.host, sensor_map=args.map,
                         mag=args.mag, units=units, rate=args.rate)
    bones, frame = _bones(args, source)
    if args.squat is None and getattr(source, "squat_default", False):
        args.squat = "manual"  # 6-axis trackers (SlimeVR): T-pose, then the squat
    elif args.squat == "off":
        args.squat = None
    mode = args.tpose
    still = _seconds(mode, "--tpose")
    squat_still = _seconds(args.squat, "--squat") if args.squat else None
    if args.squat and squat_still is None and args.squat != "manual":
        from ..errors import ImuRigError

        raise ImuRigError(f"--squat {args.squat!r} is not a squat capture mode",
                          expected="manual (s + Enter, POST /squat) or still:N",
                          fix="write --squat, --squat manual or --squat still:1.5")
    rig_spec = args.rig or ("a" if args.view is not None else None)  # the viewer needs one
    rig = load_rig(rig_spec) if rig_spec else None
    heading = args.heading
    if heading is None:  # with --squat the facing before the squat is provisional
        heading = 0.0 if args.squat and "hips" not in bones.values() else DEFAULT_HEADING
    session = Session(source, bones, frame, rig=rig,
                      heading=heading,
                      vmc=parse_hostport(args.vmc, VMC_PORT) if args.vmc else None,
                      view_port=None if args.view is None else args.ws_port,
                      record=args.record, still_seconds=still,
                      tpose_first=mode == "first", rate=args.rate, units=units, mag=args.mag,
                      squat=bool(args.squat), squat_still=squat_still, root=args.root,
                      free_limbs=args.free_limbs, pose=args.pose)
    viewer = control = None
    tmp = tempfile.TemporaryDirectory(prefix="imurig-live-")
    try:  # a port in use (--view, --control-port) closes what was opened before it
        if session.ws is not None:
            viewer = start_viewer(session, args.rig, tmp.name, args.view)
        control = ControlServer(session, args.control_port,
                                origins=loopback_origins(viewer.port) if viewer else ())
        where = getattr(source, "address", None)
        print(f"imurig live: {args.source}"
              + (f" listening on {where[0]}:{where[1]}" if where else "")
              + (f"; VMC to {session.vmc.address[0]}:{session.vmc.address[1]}"
                 if session.vmc else "")
              + (f"; viewer {viewer.url}" if viewer else "")
              + (f"; recording to {args.record}" if args.record else "")
              + f"; control {control.url} (POST /tpose"
              + (", /squat, /reset" if session.heading6 else "")
              + f"; token {control.token})", file=sys.stderr)
        if sys.stdin is not None and sys.stdin.isatty():
            actions = {"t": session.request_tpose, "s": session.request_squat,
                       "r": session.request_reset}

            def keys():
                for line in sys.stdin:
                    act = actions.get(line.strip().lower())
                    if act is not None:
                        act()  # a refused squat or reset says why on the terminal
            threading.Thread(target=keys, daemon=True).start()
        session.run(duration=args.duration)
    finally:
        if control is not None:
            control.close()
        if viewer is not None:
            viewer.close()
        if session.ws is not None:
            session.ws.close()  # when run() was never reached; closing twice is harmless
        tmp.cleanup()
    return 0

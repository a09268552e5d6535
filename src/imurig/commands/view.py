"""``imurig view``: the animated character in a browser, with its sensors and errors."""

from __future__ import annotations

import argparse
import sys
import threading

EXAMPLE = """example:
  imurig view arm.glb --recording imurig-demo/arm_circles.csv --heading 63
  imurig view truth.glb result.glb --errors eval.json --layout overlay
  imurig view anim.csv --rig character.glb
  imurig view walk.bvh --no-browser
  imurig view walk.vrma --rig model.vrm     (a VRM Animation played on a VRM by three-vrm)
  imurig view walk.glb --duration 60        (serves for a minute, then exits)

FILE is a .glb/.vrm/.gltf character (mesh, skin and animation), a .bvh (drawn as a skeleton),
an animation .csv from `imurig retarget` (needs --rig) or a .vrma VRM Animation (on the VRM
given with --rig, else on its own skeleton). With --recording the sensors are
drawn as boxes in their measured orientation (--heading/--map/--tpose as for retarget:
without them the map and the heading are found from the recording as retarget finds them). The
page's three.js ships with imurig: no network and no Node are needed."""


def add_scene_arguments(p: argparse.ArgumentParser) -> None:
    """The options ``view`` and ``render`` share: what goes into the scene."""
    p.add_argument("files", nargs="+", metavar="FILE",
                   help="one or two characters (.glb .vrm .gltf .bvh, .vrma, or .csv with "
                        "--rig)")
    p.add_argument("--rig", help="rig of a CSV animation (.glb .vrm .bvh or built-in a/b); "
                                 "the VRM character a .vrma plays on")
    p.add_argument("--recording", metavar="REC",
                   help="draw this recording's sensors on their bones (native CSV)")
    p.add_argument("--map", help="sensor map for the recording (TOML or myIMUMappings.xml), or "
                                 "auto; default: the ids' names, else found from the motion "
                                 "as by retarget")
    p.add_argument("--frame", help="earth frame of the recording if the file does not say")
    p.add_argument("--heading",
                   help="as for retarget: auto (default: from the motion), pelvis:+x "
                        "style sensor axis or degrees")
    p.add_argument("--tpose", help="as for retarget: T-pose time or window T0:T1")
    p.add_argument("--errors", metavar="EVAL.json",
                   help="per-bone errors from `imurig evaluate --json` "
                        "({bone: {rms, p95, max}} in degrees)")
    p.add_argument("--layout", choices=("side", "overlay"), default="side",
                   help="two files side by side (default) or overlaid")
    p.add_argument("--animation", help="glTF animation index or name (default: the last)")
    p.add_argument("--skeleton", action="store_true", help="start with the skeleton overlay")
    p.add_argument("--axes", action="store_true", help="start with the per-bone axes")
    p.add_argument("--no-grid", action="store_true", help="start without the ground grid")
    p.add_argument("--no-sensors", action="store_true", help="start with the sensors hidden")


def register(sub) -> None:
    v = sub.add_parser("view", help="see the animation on the character in a browser",
                       epilog=EXAMPLE, formatter_class=argparse.RawTextHelpFormatter)
    add_scene_arguments(v)
    v.add_argument("--port", type=int, default=0,
                   help="port on 127.0.0.1 (default: a free one), e.g. --port 8080")
    v.add_argument("--no-browser", action="store_true", help="print the URL, open no browser")
    v.add_argument("--duration", type=float, metavar="SECONDS",
                   help="stop serving after this many seconds (default: until Ctrl+C)")
    v.set_defaults(func=run)


def scene_options(args):
    from ..mapping import DEFAULT_HEADING
    from ..viewer.scene import SceneOptions

    heading = DEFAULT_HEADING if args.heading is None else args.heading
    return SceneOptions(rig=args.rig, recording=args.recording, sensor_map=args.map,
                        frame=args.frame, heading=heading, tpose=args.tpose,
                        errors=args.errors, layout=args.layout, animation=args.animation,
                        show={"grid": not args.no_grid, "skeleton": args.skeleton,
                              "axes": args.axes, "sensors": not args.no_sensors})


def run(args) -> int:
    from ..loopback import check_port
    from ..viewer.scene import build_scene
    from ..viewer.server import Site, ViewerServer, find_three
    from .live import _check_duration

    check_port(args.port, "--port")  # before the scene is built
    _check_duration(args.duration)
    site = Site(find_three())
    build_scene(site, args.files, scene_options(args))
    server = ViewerServer(site, port=args.port, flag="--port")
    print(f"imurig viewer: {server.url}  (Ctrl+C to stop)", flush=True)
    if not args.no_browser:
        import webbrowser

        if not webbrowser.open(server.url):
            print("no browser found: open the URL above", file=sys.stderr)
    try:
        if args.duration is None:
            server.serve_forever()
        else:
            server.start()
            threading.Event().wait(args.duration)
    except KeyboardInterrupt:
        pass
    finally:
        server.close()
    return 0

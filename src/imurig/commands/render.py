"""``imurig render``: the viewer's scene drawn offline to PNG, GIF or MP4 (headless Chromium)."""

from __future__ import annotations

import argparse

EXAMPLE = """example:
  imurig render arm.glb --recording imurig-demo/arm_circles.csv --heading 63 \\
      --frames 130 --camera orbit -o hero.png
  imurig render arm.glb --frames 0:600 --size 480x360 -o arm.gif
  imurig render truth.glb result.glb --layout overlay --camera side -o compare.mp4
  imurig render walk.glb --sheet 6 --camera side --elevation 25 -o walk-sheet.png

The scene is the one `imurig view` shows (same FILE and options), drawn without its controls.
--frames A:B are frame indices, inclusive (a PNG takes frame A; default: frame 0 for a PNG, the
whole clip otherwise); GIF and MP4 are sampled at --fps; --sheet N draws N frames spread over
them side by side in one PNG. --camera orbit turns the camera once around the character over a
GIF/MP4 and gives a three-quarter view in a PNG. A character whose root moves is followed by
the camera, its path drawn on the floor and each planted foot marked. Needs Chromium
(apt-get install chromium), and Pillow or ffmpeg for GIF, Pillow for --sheet, ffmpeg for MP4."""


def register(sub) -> None:
    from .view import add_scene_arguments

    r = sub.add_parser("render", help="draw the viewer's scene to PNG, GIF or MP4",
                       epilog=EXAMPLE, formatter_class=argparse.RawTextHelpFormatter)
    add_scene_arguments(r)
    r.add_argument("-o", "--output", required=True, help="output .png, .gif or .mp4")
    r.add_argument("--frames", help="A:B frames to draw, inclusive (a PNG draws frame A)")
    r.add_argument("--size", default="960x720", help="picture size WxH (default 960x720)")
    r.add_argument("--camera", default="front", choices=("front", "side", "orbit"),
                   help="front, side (the character's right) or orbit (default front)")
    r.add_argument("--azimuth", type=float,
                   help="camera azimuth in degrees from the character's front towards its "
                        "right (overrides the preset's)")
    r.add_argument("--elevation", type=float, help="camera elevation in degrees")
    r.add_argument("--fps", type=float, help="frame rate of a GIF (default 20) or MP4 (30)")
    r.add_argument("--ui", action="store_true",
                   help="keep the viewer's control panels in the picture")
    r.add_argument("--sheet", type=int, metavar="N",
                   help="a contact sheet: N frames spread over --frames (default the whole "
                        "clip) side by side in one .png, each with its time (needs Pillow)")
    r.add_argument("--timeout", type=float, default=120.0,
                   help="seconds to wait for Chromium and the page (default 120)")
    r.set_defaults(func=run)


def run(args) -> int:
    from pathlib import Path

    from ..errors import ImuRigError
    from ..viewer.render import RenderSpec, parse_frames, parse_size, render
    from ..viewer.scene import build_scene
    from ..viewer.server import Site, ViewerServer, find_three
    from .outputs import check_output
    from .view import scene_options

    out = Path(args.output)
    check_output(out, [*args.files, args.rig, args.recording, args.errors, args.map],
                 (".png", ".gif", ".mp4"))
    spec = RenderSpec(output=out, size=parse_size(args.size), frames=parse_frames(args.frames),
                      camera=args.camera, fps=args.fps, azimuth=args.azimuth,
                      elevation=args.elevation, ui=args.ui, sheet=args.sheet)
    if spec.fps is not None and not 0 < spec.fps <= 120:
        raise ImuRigError(f"--fps {spec.fps:g} is out of range", expected="0 < fps <= 120",
                          fix="write e.g. --fps 20")
    site = Site(find_three())
    build_scene(site, args.files, scene_options(args))
    with ViewerServer(site) as server:
        res = render(server.url, spec, timeout=args.timeout)
    for e in res["console_errors"]:
        print(f"warning: the page reported: {e}")
    n = len(res["frames"])
    print(f"{out}: {res['size'][0]}x{res['size'][1]}, {n} frame{'s' if n > 1 else ''} "
          f"({res['frames'][0]}..{res['frames'][-1]})" +
          (f", assembled with {res['writer']}" if n > 1 else ""))
    return 0

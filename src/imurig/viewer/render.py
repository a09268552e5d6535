"""``imurig render``: the viewer's scene drawn by headless Chromium, saved as PNG, GIF or MP4.

Chromium is driven over the DevTools protocol on a pipe (``--remote-debugging-pipe``: JSON
messages separated by NUL bytes on file descriptors 3 and 4), so no WebSocket library, no Node
and no network port are needed beyond the viewer's own server on 127.0.0.1. Each picture is a
``Page.captureScreenshot`` of the page with its controls hidden (``?ui=0``).

GIF frames are assembled with Pillow when it is installed, else with ffmpeg; MP4 needs ffmpeg
(H.264, yuv420p).
"""

from __future__ import annotations

import base64
import io
import json
import os
import queue
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import progress
from ..errors import ImuRigError
from ..io.atomic import atomic_path

CHROMIUM_ENV = "IMURIG_CHROMIUM"
CHROMIUM_NAMES = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable")
CHROMIUM_FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
                  "--no-first-run", "--disable-background-networking",
                  "--disable-component-update", "--disable-sync", "--hide-scrollbars",
                  "--mute-audio", "--enable-unsafe-swiftshader")
FORMATS = (".png", ".gif", ".mp4")
CAMERAS = ("front", "side", "orbit")


def find_chromium() -> str:
    """Path of a Chromium (``$IMURIG_CHROMIUM`` first), or :class:`ImuRigError` with the fix."""
    given = os.environ.get(CHROMIUM_ENV)
    if given:
        if shutil.which(given):
            return shutil.which(given)
        raise ImuRigError(f"${CHROMIUM_ENV} = {given} is not an executable",
                          fix=f"point {CHROMIUM_ENV} at a Chromium or Chrome binary")
    for name in CHROMIUM_NAMES:
        found = shutil.which(name)
        if found:
            return found
    raise ImuRigError("imurig render needs Chromium and none was found",
                      expected="one of " + ", ".join(CHROMIUM_NAMES) + " on PATH",
                      fix="install it (Debian/Ubuntu: apt-get install chromium) or set "
                          f"{CHROMIUM_ENV} to its path")


class BrowserError(ImuRigError):
    """Chromium failed, or the page reported an error."""


class Chromium:
    """A headless Chromium with one page, driven over ``--remote-debugging-pipe``."""

    def __init__(self, executable: str, width: int, height: int, timeout: float = 120.0):
        self.timeout = timeout
        self.profile = tempfile.mkdtemp(prefix="imurig-chromium-")
        self.log = open(os.path.join(self.profile, "stderr.log"), "w+b")  # noqa: SIM115
        to_chrome_r, self._to_chrome = os.pipe()
        self._from_chrome, from_chrome_w = os.pipe()
        args = [executable, *CHROMIUM_FLAGS, f"--user-data-dir={self.profile}",
                "--remote-debugging-pipe", f"--window-size={width},{height}", "about:blank"]
        # the protocol lives on the child's fds 3 (commands in) and 4 (answers out); bash,
        # not sh: dash refuses redirections of descriptors above 9 ("Bad fd number")
        script = (f'exec "$0" "$@" 3<&{to_chrome_r} 4>&{from_chrome_w} '
                  f"{to_chrome_r}<&- {from_chrome_w}>&-")
        try:
            self.proc = subprocess.Popen(["/bin/bash", "-c", script, *args],
                                         pass_fds=(to_chrome_r, from_chrome_w),
                                         stdin=subprocess.DEVNULL, stdout=self.log,
                                         stderr=self.log)
        finally:
            os.close(to_chrome_r)
            os.close(from_chrome_w)
        self._next_id = 0
        self._answers: queue.Queue = queue.Queue()
        self.events: list[dict] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()
        self.session = None
        target = self.call("Target.createTarget", url="about:blank")["targetId"]
        self.session = self.call("Target.attachToTarget", targetId=target,
                                 flatten=True)["sessionId"]
        self.call("Emulation.setDeviceMetricsOverride", width=width, height=height,
                  deviceScaleFactor=1, mobile=False)
        self.call("Runtime.enable")
        self.call("Log.enable")
        self.call("Page.enable")

    def _read(self) -> None:
        buf = b""
        with os.fdopen(self._from_chrome, "rb", buffering=0) as f:
            while True:
                chunk = f.read(1 << 16)
                if not chunk:
                    self._answers.put(None)
                    return
                buf += chunk
                *msgs, buf = buf.split(b"\0")
                for m in msgs:
                    msg = json.loads(m)
                    if "id" in msg:
                        self._answers.put(msg)
                    else:
                        self.events.append(msg)

    def call(self, method: str, **params):
        """Send one DevTools command (to the page's session once attached); its result."""
        self._next_id += 1
        msg = {"id": self._next_id, "method": method, "params": params}
        if self.session:
            msg["sessionId"] = self.session
        os.write(self._to_chrome, json.dumps(msg).encode() + b"\0")
        deadline = time.monotonic() + self.timeout
        while True:
            try:
                ans = self._answers.get(timeout=max(deadline - time.monotonic(), 0.01))
            except queue.Empty:
                raise BrowserError(f"Chromium did not answer {method} within "
                                   f"{self.timeout:.0f} s", fix="try a smaller --size, or "
                                   "check that Chromium starts (see its log)") from None
            if ans is None:
                raise BrowserError("Chromium exited unexpectedly: " + self.stderr_tail(),
                                   fix="check that Chromium runs headless here")
            if ans.get("id") == self._next_id:
                break
        if "error" in ans:
            raise BrowserError(f"Chromium refused {method}: {ans['error'].get('message')}")
        return ans.get("result", {})

    def evaluate(self, expression: str, await_promise: bool = True):
        """Value of a JavaScript expression in the page (promises awaited)."""
        res = self.call("Runtime.evaluate", expression=expression, returnByValue=True,
                        awaitPromise=await_promise)
        if "exceptionDetails" in res:
            d = res["exceptionDetails"]
            text = (d.get("exception") or {}).get("description") or d.get("text")
            raise BrowserError(f"the page failed: {text}")
        return res.get("result", {}).get("value")

    def screenshot(self) -> bytes:
        return base64.b64decode(self.call("Page.captureScreenshot", format="png")["data"])

    def console_errors(self) -> list[str]:
        out = []
        for e in self.events:
            p = e.get("params", {})
            if e.get("method") == "Runtime.consoleAPICalled" and p.get("type") == "error":
                out.append(" ".join(str(a.get("value", a.get("description", "")))
                                    for a in p.get("args", [])))
            elif e.get("method") == "Runtime.exceptionThrown":
                d = p.get("exceptionDetails", {})
                out.append((d.get("exception") or {}).get("description") or d.get("text", ""))
            elif e.get("method") == "Log.entryAdded" and \
                    p.get("entry", {}).get("level") == "error":
                out.append(p["entry"].get("text", ""))
        return out

    def stderr_tail(self, n: int = 800) -> str:
        self.log.flush()
        self.log.seek(0)
        return self.log.read().decode(errors="replace")[-n:].strip() or "(no output)"

    def close(self) -> None:
        try:
            os.close(self._to_chrome)
        except OSError:
            pass
        try:
            self.proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self.log.close()
        shutil.rmtree(self.profile, ignore_errors=True)

    def __enter__(self) -> Chromium:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


@dataclass
class RenderSpec:
    """What to draw: frames ``first..last`` (inclusive; None = ends), the output size, the
    camera preset, (GIF/MP4) the output frame rate and whether the controls show."""

    output: Path
    size: tuple[int, int] = (960, 720)
    frames: tuple[int | None, int | None] = (None, None)
    camera: str = "front"
    fps: float | None = None
    azimuth: float | None = None
    elevation: float | None = None
    ui: bool = False          # keep the page's control panels in the picture
    sheet: int | None = None  # a PNG of this many frames side by side (a contact sheet)


def parse_size(text: str) -> tuple[int, int]:
    w, sep, h = text.lower().partition("x")
    try:
        size = (int(w), int(h)) if sep else None
    except ValueError:
        size = None
    if not size or not (16 <= size[0] <= 4096 and 16 <= size[1] <= 4096):
        raise ImuRigError(f"cannot read the size {text!r}", expected="WxH, e.g. 1280x720 "
                          "(16..4096 pixels each)", fix="write e.g. --size 960x720")
    return size


def parse_frames(text: str | None) -> tuple[int | None, int | None]:
    if text is None:
        return None, None
    a, sep, b = text.partition(":")
    try:
        first = int(a) if a.strip() else None
        last = (int(b) if b.strip() else None) if sep else first
    except ValueError:
        raise ImuRigError(f"cannot read the frames {text!r}",
                          expected="A:B (frames A to B, inclusive), A: or :B, or one frame A",
                          fix="write e.g. --frames 0:300 or --frames 150") from None
    if (first is not None and first < 0) or (last is not None and last < 0) or \
            (first is not None and last is not None and last < first):
        raise ImuRigError(f"frames {text!r}: need 0 <= A <= B", fix="write e.g. --frames 0:300")
    return first, last


def _frame_range(times: list[float], spec: RenderSpec) -> tuple[int, int]:
    """``spec.frames`` with its ends filled in (the whole clip), checked against the clip."""
    n = len(times)
    first = 0 if spec.frames[0] is None else spec.frames[0]
    last = n - 1 if spec.frames[1] is None else spec.frames[1]
    if first >= n or last >= n:
        raise ImuRigError(f"frame {max(first, last)} does not exist",
                          expected=f"frames 0..{n - 1}", fix="choose frames inside the clip")
    return first, last


def _pick_frames(times: list[float], spec: RenderSpec, still: bool) -> list[int]:
    first, last = _frame_range(times, spec)
    if still:
        return [first]
    fps = spec.fps or (20.0 if spec.output.suffix.lower() == ".gif" else 30.0)
    t0, t1 = times[first], times[last]
    k = max(int(round((t1 - t0) * fps)) + 1, 1)
    out, j = [], first
    for i in range(k):
        t = t0 + i / fps
        while j < last and abs(times[j + 1] - t) <= abs(times[j] - t):
            j += 1
        out.append(j)
    return out


def _sheet_frames(times: list[float], spec: RenderSpec) -> list[int]:
    """``spec.sheet`` frames spread evenly over ``spec.frames`` (both ends included)."""
    first, last = _frame_range(times, spec)
    return sorted({int(round(f)) for f in np.linspace(first, last, spec.sheet)})


def _check_writer(out: Path, sheet: int | None = None) -> str:
    """Which tool will assemble the frames: "png", "pillow" or "ffmpeg" (or raise)."""
    ext = out.suffix.lower()
    if sheet is not None:
        if ext != ".png":
            raise ImuRigError(f"a contact sheet is a .png, not {out.suffix!r}",
                              fix="end -o with .png, or drop --sheet")
        if not 2 <= sheet <= 64:
            raise ImuRigError(f"--sheet {sheet}: a sheet has 2 to 64 frames",
                              fix="write e.g. --sheet 6")
        try:
            import PIL  # noqa: F401
        except ImportError:
            raise ImuRigError("a contact sheet needs Pillow, which is not installed",
                              fix="pip install pillow (or 'imurig[render]')") from None
        return "sheet"
    if ext == ".png":
        return "png"
    if ext == ".gif":
        try:
            import PIL  # noqa: F401

            return "pillow"
        except ImportError:
            pass
    if shutil.which("ffmpeg"):
        return "ffmpeg"
    need = "Pillow or ffmpeg" if ext == ".gif" else "ffmpeg"
    raise ImuRigError(f"writing {ext} needs {need}, and it is not installed",
                      fix=("pip install pillow, or " if ext == ".gif" else "") +
                      "apt-get install ffmpeg; or render a .png")


def render(site_url: str, spec: RenderSpec, *, chromium: str | None = None,
           timeout: float = 120.0) -> dict:
    """Draw the scene served at ``site_url`` into ``spec.output``; returns a summary. A
    progress bar counts the frames of a GIF/MP4 (:mod:`imurig.progress`)."""
    out = Path(spec.output)
    ext = out.suffix.lower()
    if ext not in FORMATS:
        raise ImuRigError(f"cannot render {out.name}: unknown format {out.suffix!r}",
                          expected=" or ".join(FORMATS), fix="end -o with .png, .gif or .mp4")
    if spec.camera not in CAMERAS:
        raise ImuRigError(f"unknown camera {spec.camera!r}", expected=" or ".join(CAMERAS),
                          fix="use --camera front, side or orbit")
    writer = _check_writer(out, spec.sheet)
    exe = chromium or find_chromium()
    w, h = spec.size
    still = ext == ".png" and spec.sheet is None
    with Chromium(exe, w, h, timeout=timeout) as browser:
        browser.call("Page.navigate", url=site_url + ("?ui=1" if spec.ui else "?ui=0"))
        deadline = time.monotonic() + timeout
        while True:
            state = browser.evaluate("window.imurigViewer ? [imurigViewer.ready, "
                                     "imurigViewer.error] : [false, null]", await_promise=False)
            if state and state[0]:
                break
            if state and state[1]:
                raise BrowserError(f"the viewer page failed: {state[1]}")
            if time.monotonic() > deadline:
                raise BrowserError(f"the viewer page did not load within {timeout:.0f} s",
                                   fix="check the files with `imurig view`; errors: "
                                   + "; ".join(browser.console_errors()[:3]))
            time.sleep(0.1)
        times = browser.evaluate("imurigViewer.times")
        frames = _sheet_frames(times, spec) if spec.sheet else _pick_frames(times, spec, still)
        cam = {"frames": [min(frames), max(frames)], "still": still or bool(spec.sheet)}
        if spec.sheet:  # small pictures: more room around the character, for its path
            cam["margin"] = 1.5
        if spec.azimuth is not None:
            cam["azimuth"] = spec.azimuth
        if spec.elevation is not None:
            cam["elevation"] = spec.elevation
        shots = []
        for k, f in enumerate(progress.bar(frames, desc=out.name, unit="frame")
                              if len(frames) > 1 else frames):
            opts = dict(cam, phase=k / len(frames), keepBox=k > 0)
            browser.evaluate(f"imurigViewer.setFrame({int(f)}), "
                             f"imurigViewer.setCamera({json.dumps(spec.camera)}, "
                             f"{json.dumps(opts)}), imurigViewer.nextFrame()")
            shots.append(browser.screenshot())
        errors = browser.console_errors()
    fps = spec.fps or (20.0 if ext == ".gif" else 30.0)
    with atomic_path(out) as part:  # a temporary name ending in out's own: same format
        if writer == "png":
            part.write_bytes(shots[0])
        elif writer == "sheet":
            _sheet(shots, [times[f] - times[0] for f in frames], part)
        elif writer == "pillow":
            _gif_pillow(shots, part, fps)
        else:
            _ffmpeg(shots, part, fps, out)
    return {"output": str(out), "frames": frames, "size": [w, h], "writer": writer,
            "console_errors": errors}


def _gif_pillow(shots: list[bytes], out: Path, fps: float) -> None:
    from PIL import Image

    frames = [Image.open(io.BytesIO(s)).convert("RGB") for s in shots]
    # one palette for the whole clip (from a few frames), so colours do not flicker
    probe = Image.new("RGB", (frames[0].width, frames[0].height * min(len(frames), 4)))
    for i, f in enumerate(frames[:: max(len(frames) // 4, 1)][:4]):
        probe.paste(f, (0, i * f.height))
    palette = probe.quantize(colors=255, method=Image.Quantize.MEDIANCUT)
    pal = [f.quantize(palette=palette, dither=Image.Dither.NONE) for f in frames]
    pal[0].save(out, save_all=True, append_images=pal[1:], duration=int(round(1000 / fps)),
                loop=0, optimize=False, disposal=1)


def _sheet(shots: list[bytes], times: list[float], out: Path) -> None:
    """The pictures in a grid of about 4:3 (left to right, then down), each labelled with its
    time, on the viewer's background colour."""
    import math

    from PIL import Image, ImageDraw, ImageFont

    tiles = [Image.open(io.BytesIO(s)).convert("RGB") for s in shots]
    tw, th = tiles[0].size
    cols = max(1, min(len(tiles), math.ceil(math.sqrt(len(tiles) * 4 / 3 * th / tw))))
    rows = math.ceil(len(tiles) / cols)
    gap = max(2, tw // 160)
    sheet = Image.new("RGB", (cols * tw + (cols - 1) * gap, rows * th + (rows - 1) * gap),
                      (255, 255, 255))
    draw = ImageDraw.Draw(sheet)
    try:
        font = ImageFont.load_default(size=max(12, th // 18))
    except TypeError:  # Pillow < 10.1: one bitmap size
        font = ImageFont.load_default()
    for k, (tile, t) in enumerate(zip(tiles, times, strict=True)):
        x, y = (k % cols) * (tw + gap), (k // cols) * (th + gap)
        sheet.paste(tile, (x, y))
        draw.text((x + th // 30, y + th // 40), f"t = {t:.1f} s", fill=(40, 46, 54), font=font)
    sheet.save(out, format="PNG", optimize=True)


def _ffmpeg(shots: list[bytes], out: Path, fps: float, shown: Path) -> None:
    with tempfile.TemporaryDirectory(prefix="imurig-render-") as tmp:
        for i, s in enumerate(shots):
            Path(tmp, f"f{i:05d}.png").write_bytes(s)
        src = ["-framerate", f"{fps:g}", "-i", os.path.join(tmp, "f%05d.png")]
        if out.suffix.lower() == ".gif":
            args = src + ["-filter_complex",
                          "[0:v]split[a][b];[a]palettegen=stats_mode=diff[p];"
                          "[b][p]paletteuse=dither=none", "-loop", "0"]
        else:
            args = src + ["-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2", "-c:v", "libx264",
                          "-pix_fmt", "yuv420p", "-crf", "20", "-movflags", "+faststart"]
        r = subprocess.run(["ffmpeg", "-y", "-loglevel", "error", *args, str(out)],
                           capture_output=True, text=True)
        if r.returncode != 0:
            raise ImuRigError(f"ffmpeg failed: {r.stderr.strip()[-400:]}", file=shown,
                              fix="check the ffmpeg installation (it needs libx264 for .mp4)")


def warn(msg: str) -> None:
    print(msg, file=sys.stderr)

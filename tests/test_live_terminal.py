"""What `imurig live` shows on the terminal: the start line (control URL and token) and the
status line before any sample arrives."""

import re
import socket
import subprocess
import sys

from imurig.live.session import latency_text


def test_no_data_yet_shows_latency_dash_and_no_numpy_warning():
    # a UDP source nobody sends to: the status line is printed with nothing measured
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:  # a free UDP port
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    r = subprocess.run([sys.executable, "-W", "default", "-m", "imurig", "live", "--source",
                        f"udp://127.0.0.1:{port}", "--sensors", "hips", "--duration", "1.5"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "Warning" not in r.stderr and "All-NaN" not in r.stderr, r.stderr
    assert "latency –" in r.stderr and "nan" not in r.stderr.lower()
    start = r.stderr.splitlines()[0]
    assert re.search(r"control http://127\.0\.0\.1:\d+ \(POST /tpose; token [\w-]{20,}\)", start)


def test_latency_text():
    assert latency_text([]) == "–"
    assert latency_text([0.002] * 50) == "p50 2.00 ms p99 2.00 ms"
    # 99 fast frames and one slow: the median is the fast one, the 99th percentile in between
    text = latency_text([0.001] * 99 + [0.101])
    p50, p99 = (float(x) for x in re.findall(r"([\d.]+) ms", text))
    assert p50 == 1.0 and 1.0 < p99 < 101.0


def test_help_names_the_page_and_stream_ports():
    r = subprocess.run([sys.executable, "-m", "imurig", "live", "--help"], capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0
    flat = " ".join(r.stdout.split())
    assert "--view [PORT] serve the live viewer page on 127.0.0.1:PORT" in flat
    assert "--ws-port PORT with --view: the port of the frames' WebSocket" in flat
    assert "--view 8080 --ws-port 8081" in flat  # the example
    assert "X-Imurig-Token" in flat  # how to send a control with the token

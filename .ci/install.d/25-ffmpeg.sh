# ffmpeg: imurig render writes MP4 (and GIF without Pillow) through it
set -euo pipefail
command -v ffmpeg >/dev/null || { apt-get update -qq && apt-get install -y -qq ffmpeg >/dev/null; }

#!/usr/bin/env bash
# LeRobot imports torchcodec, which prints a long traceback when FFmpeg's shared libraries are missing. Nothing
# here decodes video (the LASA datasets store PNG frames), so this is best effort: install FFmpeg where the
# machine lets us (Debian/Ubuntu as root), otherwise explain the message and go on.
set -u
if ldconfig -p 2>/dev/null | grep -q 'libavutil\.so\.'; then
    exit 0
fi
if command -v apt-get >/dev/null 2>&1 && [ "$(id -u)" = "0" ]; then
    echo "Installing FFmpeg's shared libraries (for torchcodec's import; video decoding is not used)..."
    if (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends ffmpeg) >/dev/null 2>&1; then
        exit 0
    fi
fi
echo "Note: FFmpeg's shared libraries are not installed, so LeRobot prints a 'Could not load libtorchcodec'" \
     "traceback at import. It is harmless here: the LASA datasets hold PNG frames, no video is decoded." >&2
exit 0

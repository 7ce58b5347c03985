#!/usr/bin/env bash
# Peer implementations for bench/train.py, each in its own venv under bench/ (not needed by mgtorch or its tests).
#   bash bench/setup_peers.sh [robomimic] [lerobot]
# The venvs reuse this project's torch 2.14.1 + torchvision 0.29.1 through a .pth file pointing at .venv's
# site-packages (so no second 5 GB torch install), and install the peer itself with --no-deps plus the
# dependencies it needs to train (measured: shared/INSTALL-NOTES.md). Same torch build on both sides, so the
# comparison measures the implementations, not the libraries under them.
set -euo pipefail
cd "$(dirname "$0")/.."
site=$(.venv/bin/python -c "import sysconfig; print(sysconfig.get_paths()['purelib'])")
peers=("$@")
[ ${#peers[@]} -eq 0 ] && peers=(robomimic lerobot)
for peer in "${peers[@]}"; do
  venv="bench/.venv-$peer"
  python3 -m venv "$venv"
  vsite=$("$venv/bin/python" -c "import sysconfig; print(sysconfig.get_paths()['purelib'])")
  echo "$site" > "$vsite/mgtorch-shared-torch.pth"  # appended after the venv's own site-packages
  case "$peer" in
    robomimic)
      "$venv/bin/pip" install -q --disable-pip-version-check --no-deps robomimic==0.3.0
      "$venv/bin/pip" install -q --disable-pip-version-check six "tensorboardX>=2.6,<3" "termcolor>=2.4,<4" \
        "psutil>=5,<8" "imageio>=2.34,<3" ;;
    lerobot)
      "$venv/bin/pip" install -q --disable-pip-version-check --no-deps lerobot==0.4.4
      "$venv/bin/pip" install -q --disable-pip-version-check "datasets>=4,<5" "huggingface-hub>=0.34.2,<0.36" \
        "accelerate>=1.10,<2" "einops>=0.8,<0.9" "jsonlines>=4,<5" "draccus==0.10.0" "gymnasium>=1.1.1,<2" \
        "deepdiff>=7.0.1,<9" "termcolor>=2.4,<4" "av>=15,<16" "opencv-python-headless>=4.9,<4.13" \
        "imageio[ffmpeg]>=2.34,<3" "pyserial>=3.5,<4" -c <(printf 'torch==2.14.1\ntorchvision==0.29.1\n') ;;
    *) echo "unknown peer $peer (robomimic, lerobot)" >&2; exit 2 ;;
  esac
  "$venv/bin/python" -c "import torch; print('$peer venv: torch', torch.__version__, 'from', torch.__file__)"
done

#!/usr/bin/env bash
# Installs, from Debian's packages, everything vq3d-colmap needs to run and to be tested:
# COLMAP (CPU build) and ffmpeg to run; numpy (for the tests that load our .npy files with
# numpy) and Slurm + munge (for the cluster test). Idempotent: packages already present are
# not fetched again. Used by both docker/Dockerfile and .ci/run.
#
# The test set also installs pycolmap (COLMAP 4.x's official Python package, pinned below) from
# PyPI into a virtual environment this script owns, because Debian 12's system Python refuses
# `pip install` (PEP 668). Tests and tools find its interpreter through VQ3D_PYCOLMAP_PYTHON,
# default /opt/vq3d-colmap/pycolmap-venv/bin/python (see docs/colmap-versions.md).
#
#   docker/install-deps.sh            runtime + test packages (+ the pycolmap venv)
#   docker/install-deps.sh --runtime  only what `vq3d-colmap` needs at run time
set -euo pipefail

runtime=(colmap ffmpeg ca-certificates)
testing=(python3 python3-numpy python3-venv slurmctld slurmd slurm-client munge)
pycolmap_version=4.2.1
pycolmap_venv=/opt/vq3d-colmap/pycolmap-venv

want=("${runtime[@]}")
if [[ "${1:-}" != "--runtime" ]]; then
  want+=("${testing[@]}")
fi

missing=()
for p in "${want[@]}"; do
  status=$(dpkg-query -W -f='${Status}' "$p" 2>/dev/null || true)
  if [[ "$status" != *"install ok installed"* ]]; then
    missing+=("$p")
  fi
done

if ((${#missing[@]})); then
  echo "install-deps: installing ${missing[*]}"
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -qq
  apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
else
  echo "install-deps: all packages present"
fi
if [[ "${1:-}" != "--runtime" ]]; then
  # Debian's own interpreter (not whatever `python3` is first on PATH), so the venv works in the
  # image and on the host alike; recreated only when the pinned version is not what it holds.
  py="$pycolmap_venv/bin/python"
  have=$("$py" -c 'import pycolmap; print(pycolmap.__version__)' 2>/dev/null || true)
  if [[ "$have" != "$pycolmap_version" ]]; then
    echo "install-deps: installing pycolmap==$pycolmap_version into $pycolmap_venv"
    rm -rf "$pycolmap_venv"
    /usr/bin/python3 -m venv "$pycolmap_venv"
    "$py" -m pip install -q --no-cache-dir "pycolmap==$pycolmap_version"
  fi
  echo "pycolmap $("$py" -c 'import pycolmap; print(pycolmap.__version__)') ($py)"
fi
# First lines only, taken from captured output: piping into `head` lets the writer die of
# SIGPIPE, which `pipefail` turns into a failed install (it did, once, in a CI run).
banner=$(colmap -h 2>&1)
echo "${banner%%$'\n'*}"
banner=$(ffmpeg -hide_banner -version 2>&1)
echo "${banner%%$'\n'*}"

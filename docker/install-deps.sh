#!/usr/bin/env bash
# Installs, from Debian's packages, everything vq3d-colmap needs to run and to be tested:
# COLMAP (CPU build) and ffmpeg to run; numpy (for the tests that load our .npy files with
# numpy) and Slurm + munge (for the cluster test). Idempotent: packages already present are
# not fetched again. Used by both docker/Dockerfile and .ci/run.
#
# Both also install pycolmap (COLMAP 4.x's official Python package, pinned below: the second
# engine, `reconstruct --engine pycolmap`) into a virtual environment this script owns, because
# Debian 12's system Python refuses `pip install` (PEP 668). From PyPI, or with VQ3D_WHEELS=DIR
# from the wheels in DIR only (docker/build.sh fills it on the host, because a container here
# cannot verify PyPI's certificate). vq3d-colmap and the tests find its interpreter through
# VQ3D_PYCOLMAP_PYTHON, default /opt/vq3d-colmap/pycolmap-venv/bin/python (docs/engines.md).
#
#   docker/install-deps.sh            runtime + test packages + the pycolmap venv
#   docker/install-deps.sh --runtime  only what `vq3d-colmap` needs at run time (+ the venv)
set -euo pipefail

runtime=(colmap ffmpeg ca-certificates python3 python3-venv)
testing=(python3-numpy slurmctld slurmd slurm-client munge)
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
# Debian's own interpreter (not whatever `python3` is first on PATH), so the venv works in the
# image and on the host alike; recreated only when the pinned version is not what it holds.
py="$pycolmap_venv/bin/python"
have=$("$py" -c 'import pycolmap; print(pycolmap.__version__)' 2>/dev/null || true)
if [[ "$have" != "$pycolmap_version" ]]; then
  from=(PyPI)
  pip_args=()
  if [[ -n "${VQ3D_WHEELS:-}" ]] && compgen -G "$VQ3D_WHEELS/pycolmap-*.whl" >/dev/null; then
    from=("$VQ3D_WHEELS")
    pip_args=(--no-index --find-links "$VQ3D_WHEELS")
  fi
  echo "install-deps: installing pycolmap==$pycolmap_version into $pycolmap_venv from ${from[*]}"
  rm -rf "$pycolmap_venv"
  /usr/bin/python3 -m venv "$pycolmap_venv"
  "$py" -m pip install -q --no-cache-dir "${pip_args[@]}" "pycolmap==$pycolmap_version"
fi
echo "pycolmap $("$py" -c 'import pycolmap; print(pycolmap.__version__)') ($py)"
# First lines only, taken from captured output: piping into `head` lets the writer die of
# SIGPIPE, which `pipefail` turns into a failed install (it did, once, in a CI run).
banner=$(colmap -h 2>&1)
echo "${banner%%$'\n'*}"
banner=$(ffmpeg -hide_banner -version 2>&1)
echo "${banner%%$'\n'*}"

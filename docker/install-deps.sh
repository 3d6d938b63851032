#!/usr/bin/env bash
# Installs, from Debian's packages, everything vq3d-colmap needs to run and to be tested:
# COLMAP (CPU build) and ffmpeg to run; numpy (for the tests that load our .npy files with
# numpy) and Slurm + munge (for the cluster test). Idempotent: packages already present are
# not fetched again. Used by both docker/Dockerfile and .ci/run.
#
#   docker/install-deps.sh            runtime + test packages
#   docker/install-deps.sh --runtime  only what `vq3d-colmap` needs at run time
set -euo pipefail

runtime=(colmap ffmpeg ca-certificates)
testing=(python3 python3-numpy slurmctld slurmd slurm-client munge)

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
# First lines only, taken from captured output: piping into `head` lets the writer die of
# SIGPIPE, which `pipefail` turns into a failed install (it did, once, in a CI run).
banner=$(colmap -h 2>&1)
echo "${banner%%$'\n'*}"
banner=$(ffmpeg -hide_banner -version 2>&1)
echo "${banner%%$'\n'*}"

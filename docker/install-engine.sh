#!/usr/bin/env bash
# Installs, on the CI host only, what tests/docker.rs needs to build and run the image: the
# Docker engine (Debian's docker.io) and debootstrap (for the local Debian 12 base image when
# Docker Hub cannot be reached). Idempotent. Never run inside the image: install-deps.sh is
# what the image runs, and the image holds no Docker.
set -euo pipefail
missing=()
for p in docker.io debootstrap; do
  status=$(dpkg-query -W -f='${Status}' "$p" 2>/dev/null || true)
  [[ "$status" == *"install ok installed"* ]] || missing+=("$p")
done
if ((${#missing[@]})); then
  echo "install-engine: installing ${missing[*]}"
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -qq
  apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
else
  echo "install-engine: docker.io and debootstrap present"
fi
v=$(dockerd --version)
echo "$v"

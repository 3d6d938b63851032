#!/usr/bin/env bash
# Builds the vq3d-colmap image, also on a machine that cannot reach Docker Hub, then runs a
# check inside it and prints its size.
#
#   docker/build.sh [--binary PATH] [--tag NAME] [--local-base] [--no-check]
#
# Runtime base: debian:bookworm-slim when it is present or can be pulled; otherwise a Debian 12
# base made here from Debian's own packages (`debootstrap --variant=minbase bookworm`, then
# `docker import`; needs root and debootstrap), kept as vq3d-colmap-base:bookworm and reused by
# later runs. --local-base skips the pull and uses that base directly.
# Binary: --binary PATH takes one built outside the image (on a Debian 12 host: same glibc);
# without it, the published two-stage build (cargo in rust:1-bookworm) when that image can be
# pulled, else a release build on this host (`cargo build --release --locked`).
#
# The build context is a temporary folder holding only what the build reads (with --binary: the
# install script, the COLMAP profiles and the binary), so the classic builder, which ignores
# docker/Dockerfile.dockerignore, never uploads target/. Environment: DOCKER (the client,
# default docker), DEBIAN_MIRROR, DEBIAN_SECURITY_MIRROR.
set -euo pipefail
repo=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
docker=${DOCKER:-docker}
base=vq3d-colmap-base:bookworm
tag=vq3d-colmap binary='' local_base=0 check=1

die() {
  echo "build.sh: $*" >&2
  exit 1
}
usage() {
  sed -n '2,/^set -euo/p' "${BASH_SOURCE[0]}" | sed '$d; s/^# \{0,1\}//'
}
while (($#)); do
  case "$1" in
    --binary) binary=${2:?--binary needs a path}; shift 2 ;;
    --tag) tag=${2:?--tag needs a name}; shift 2 ;;
    --local-base) local_base=1; shift ;;
    --no-check) check=0; shift ;;
    -h | --help) usage; exit 0 ;;
    *) usage >&2; die "unknown argument '$1'" ;;
  esac
done
if [[ -n "$binary" ]]; then
  [[ -f "$binary" && -x "$binary" ]] || die "--binary $binary is not an executable file"
  binary=$(realpath "$binary")
fi
"$docker" info >/dev/null 2>&1 || die "no Docker engine answers ('$docker info' failed): start dockerd"

tmp=()
cleanup() { if ((${#tmp[@]})); then rm -rf "${tmp[@]}"; fi; }
trap cleanup EXIT

have_image() { "$docker" image inspect "$1" >/dev/null 2>&1; }
# A pull that cannot reach the registry fails in seconds here, but may hang elsewhere: bounded.
pull() { have_image "$1" || timeout 180 "$docker" pull -q "$1" >/dev/null 2>&1; }
mb() { echo "$(($("$docker" image inspect -f '{{.Size}}' "$1") / 1000000)) MB"; }

# The Debian 12 base from Debian's packages, made once (under a lock, in case two builds race).
local_base_image() {
  exec 9>"/var/tmp/vq3d-colmap-base.lock"
  flock 9
  if have_image "$base"; then
    echo "build.sh: reusing the local base image $base ($(mb "$base"))"
  else
    command -v debootstrap >/dev/null || die "debootstrap not found (apt-get install debootstrap)"
    (($(id -u) == 0)) || die "debootstrap needs root to make the base image"
    local mirror=${DEBIAN_MIRROR:-http://deb.debian.org/debian}
    local security=${DEBIAN_SECURITY_MIRROR:-http://deb.debian.org/debian-security}
    local rootfs t0=$SECONDS
    rootfs=$(mktemp -d /var/tmp/vq3d-rootfs.XXXXXX)
    tmp+=("$rootfs")
    echo "build.sh: making $base with debootstrap from $mirror"
    debootstrap --variant=minbase bookworm "$rootfs" "$mirror" >"$rootfs.log" 2>&1 \
      || { tail -n 20 "$rootfs.log" >&2; rm -f "$rootfs.log"; die "debootstrap failed"; }
    rm -f "$rootfs.log"
    # Point releases and security updates too, as debian:bookworm-slim has them.
    printf 'deb %s bookworm main\ndeb %s bookworm-updates main\ndeb %s bookworm-security main\n' \
      "$mirror" "$mirror" "$security" >"$rootfs/etc/apt/sources.list"
    rm -rf "$rootfs"/var/cache/apt/archives/*.deb "$rootfs"/var/lib/apt/lists/*
    tar --numeric-owner -C "$rootfs" -c . | "$docker" import --change 'CMD ["bash"]' - "$base" >/dev/null
    echo "build.sh: made $base in $((SECONDS - t0)) s ($(mb "$base"))"
  fi
  exec 9>&-
}

runtime=debian:bookworm-slim
if ((local_base)) || ! pull "$runtime"; then
  ((local_base)) || echo "build.sh: cannot pull $runtime: using a base made from Debian's packages"
  local_base_image
  runtime=$base
fi

ctx=$(mktemp -d "${TMPDIR:-/tmp}/vq3d-docker-ctx.XXXXXX")
tmp+=("$ctx")
# --force-rm: the classic builder would keep the container of a failed step.
args=(-f "$repo/docker/Dockerfile" -t "$tag" --force-rm --build-arg "RUNTIME_IMAGE=$runtime")
if [[ -z "$binary" ]] && pull rust:1-bookworm; then
  echo "build.sh: two-stage build (cargo in rust:1-bookworm)"
  # The sources: the files git knows (tracked or new, not ignored, still present), else the
  # checkout without what docker/Dockerfile.dockerignore leaves out.
  if git -C "$repo" rev-parse --is-inside-work-tree >/dev/null 2>&1; then
    (cd "$repo" && git ls-files -z --cached --others --exclude-standard --deduplicate \
      | while IFS= read -r -d '' f; do if [[ -e "$f" ]]; then printf '%s\0' "$f"; fi; done \
      | tar --null -T - -c) | tar -C "$ctx" -x
  else
    tar -C "$repo" --exclude=./target --exclude=./.git --exclude='*.db' -c . | tar -C "$ctx" -x
  fi
else
  if [[ -z "$binary" ]]; then
    echo "build.sh: cannot pull rust:1-bookworm: building the release binary on this host"
    (cd "$repo" && cargo build --release --locked --bin vq3d-colmap)
    binary=$repo/target/release/vq3d-colmap
  fi
  glibc=$(getconf GNU_LIBC_VERSION 2>/dev/null || echo unknown)
  echo "build.sh: runtime stage from $binary (built against $glibc; Debian 12 has glibc 2.36)"
  mkdir -p "$ctx/docker/wheels"
  cp "$repo/docker/install-deps.sh" "$ctx/docker/"
  cp -r "$repo/colmap-profiles" "$ctx/"
  cp "$binary" "$ctx/vq3d-colmap"
  args+=(--build-arg "BUILDER_IMAGE=$runtime" --build-arg PREBUILT=vq3d-colmap)
fi
# pycolmap for the image, downloaded here: a container cannot verify PyPI's certificate on
# these machines. Wheels for Debian 12's CPython 3.11 on x86-64, whatever this host runs.
pycolmap_version=$(sed -n 's/^pycolmap_version=//p' "$repo/docker/install-deps.sh")
mkdir -p "$ctx/docker/wheels"
if python3 -m pip download -q --no-cache-dir --only-binary=:all: --python-version 3.11 \
  --implementation cp --platform manylinux_2_28_x86_64 --platform manylinux_2_17_x86_64 \
  --platform manylinux2014_x86_64 -d "$ctx/docker/wheels" "pycolmap==$pycolmap_version" >"$ctx.pip.log" 2>&1; then
  echo "build.sh: pycolmap $pycolmap_version wheels downloaded on this host ($(ls "$ctx/docker/wheels" | grep -c '\.whl$') files)"
else
  echo "build.sh: cannot download pycolmap's wheels here ($(tail -n 1 "$ctx.pip.log")); the image installs it from PyPI"
  rm -f "$ctx"/docker/wheels/*.whl
fi
rm -f "$ctx.pip.log"
t0=$SECONDS
"$docker" build "${args[@]}" "$ctx" >"$ctx.log" 2>&1 \
  || { tail -n 40 "$ctx.log" >&2; rm -f "$ctx.log"; die "docker build failed (last lines above)"; }
rm -f "$ctx.log"
echo "build.sh: built $tag in $((SECONDS - t0)) s"

if ((check)); then
  # The binary runs, as a non-root user, headless, and COLMAP and ffmpeg start.
  version=$("$docker" run --rm "$tag" --version)
  report=$("$docker" run --rm --entrypoint sh "$tag" -c \
    'echo "uid $(id -u) QT_QPA_PLATFORM=$QT_QPA_PLATFORM"; colmap -h 2>&1 | head -n 1; ffmpeg -hide_banner -version | head -n 1
     /opt/vq3d-colmap/pycolmap-venv/bin/python -c "import pycolmap; print(\"pycolmap\", pycolmap.__version__)"')
  uid=$(sed -n 's/^uid \([0-9]*\).*/\1/p' <<<"$report")
  [[ -n "$uid" && "$uid" != 0 ]] || die "check: the image runs as root or did not start: $report"
  grep -q 'QT_QPA_PLATFORM=offscreen' <<<"$report" || die "check: Qt is not headless: $report"
  grep -qi colmap <<<"$report" || die "check: colmap does not start in the image: $report"
  grep -q '^ffmpeg version' <<<"$report" || die "check: ffmpeg does not start in the image: $report"
  grep -q "^pycolmap $pycolmap_version\$" <<<"$report" || die "check: pycolmap $pycolmap_version does not import in the image: $report"
  echo "build.sh: check ok: $version; $(tr '\n' ';' <<<"$report" | sed 's/;$//; s/;/; /g')"
fi
echo "build.sh: image $tag: $(mb "$tag")"

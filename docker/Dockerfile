# vq3d-colmap in a container: the release binary, COLMAP (CPU build) and ffmpeg on Debian 12.
#
#   docker build -f docker/Dockerfile -t vq3d-colmap .
#   docker run --rm -v "$PWD/data:/work" vq3d-colmap batch /work/clips.toml --out /work/runs --jobs 2
#
# Every package is installed by docker/install-deps.sh, the same script CI runs, so what the
# image holds is what the tests ran against. See docs/batch.md.
#
# The base images are build arguments. Where Docker Hub cannot be reached, docker/build.sh makes
# a Debian 12 base from Debian's own packages and builds the runtime from a binary built outside
# the image (a Debian 12 host has the same glibc):
#
#   docker build -f docker/Dockerfile --build-arg BUILDER_IMAGE=B --build-arg RUNTIME_IMAGE=B \
#     --build-arg PREBUILT=vq3d-colmap -t vq3d-colmap CONTEXT     (CONTEXT holds the binary)
#
# PREBUILT works the same with BuildKit and with the classic builder (Debian 12's docker.io
# default), which builds every stage: a separate stage for the prebuilt binary would make the
# classic builder pull the Rust image anyway.

ARG BUILDER_IMAGE=rust:1-bookworm
ARG RUNTIME_IMAGE=debian:bookworm-slim

# ---- build ---------------------------------------------------------------------------------
FROM ${BUILDER_IMAGE} AS builder
# Empty: build the release binary here. Otherwise the path, in the build context, of a binary
# built outside the image, which is taken as it is (no cargo needed in BUILDER_IMAGE then).
ARG PREBUILT=
WORKDIR /src
COPY . .
RUN if [ -n "$PREBUILT" ]; then \
      [ -f "$PREBUILT" ] || { echo "PREBUILT=$PREBUILT is not a file in the build context" >&2; exit 1; }; \
      install -D -m 0755 "$PREBUILT" /out/vq3d-colmap; \
    else \
      cargo build --release --locked --bin vq3d-colmap \
      && install -D -m 0755 target/release/vq3d-colmap /out/vq3d-colmap; \
    fi

# ---- runtime -------------------------------------------------------------------------------
FROM ${RUNTIME_IMAGE} AS runtime
COPY docker/install-deps.sh /usr/local/lib/vq3d-colmap/install-deps.sh
# pycolmap's wheels when docker/build.sh downloaded them (see docker/wheels/README.md).
COPY docker/wheels/ /tmp/vq3d-wheels/
RUN VQ3D_WHEELS=/tmp/vq3d-wheels bash /usr/local/lib/vq3d-colmap/install-deps.sh --runtime \
 && rm -rf /var/lib/apt/lists/* /tmp/vq3d-wheels
COPY colmap-profiles/ /usr/local/share/vq3d-colmap/colmap-profiles/
# Headless: COLMAP never needs a display with use_gpu 0; Qt must not look for one either.
ENV QT_QPA_PLATFORM=offscreen \
    HOME=/home/vq3d
RUN useradd --create-home --uid 1000 --user-group vq3d \
 && mkdir -p /work && chown vq3d:vq3d /work
# The binary last: a rebuild with a new binary reuses every layer above.
COPY --from=builder /out/vq3d-colmap /usr/local/bin/vq3d-colmap
USER vq3d
WORKDIR /work
VOLUME ["/work"]
ENTRYPOINT ["vq3d-colmap"]
CMD ["--help"]

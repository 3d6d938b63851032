# vq3d-colmap in a container: the release binary, COLMAP (CPU build) and ffmpeg on Debian 12.
#
#   docker build -f docker/Dockerfile -t vq3d-colmap .
#   docker run --rm -v "$PWD/data:/work" vq3d-colmap batch /work/clips.toml --out /work/runs --jobs 2
#
# Every package is installed by docker/install-deps.sh, the same script CI runs, so what the
# image holds is what the tests ran against. See docs/batch.md.

# ---- build ---------------------------------------------------------------------------------
FROM rust:1-bookworm AS builder
WORKDIR /src
COPY . .
RUN cargo build --release --locked --bin vq3d-colmap \
 && install -D -m 0755 target/release/vq3d-colmap /out/vq3d-colmap

# ---- runtime -------------------------------------------------------------------------------
FROM debian:bookworm-slim AS runtime
COPY docker/install-deps.sh /usr/local/lib/vq3d-colmap/install-deps.sh
RUN bash /usr/local/lib/vq3d-colmap/install-deps.sh --runtime \
 && rm -rf /var/lib/apt/lists/*
COPY --from=builder /out/vq3d-colmap /usr/local/bin/vq3d-colmap
COPY colmap-profiles/ /usr/local/share/vq3d-colmap/colmap-profiles/
# Headless: COLMAP never needs a display with use_gpu 0; Qt must not look for one either.
ENV QT_QPA_PLATFORM=offscreen \
    HOME=/home/vq3d
RUN useradd --create-home --uid 1000 --user-group vq3d \
 && mkdir -p /work && chown vq3d:vq3d /work
USER vq3d
WORKDIR /work
VOLUME ["/work"]
ENTRYPOINT ["vq3d-colmap"]
CMD ["--help"]

# Multi-stage: build the release binary, then run it on a slim Debian.
#   docker build -t tracksight .
#   docker run --rm -p 8080:8080 -v tracksight-data:/data tracksight [serve --record recordings ...]
# The container listens on 0.0.0.0 (TRACKSIGHT_BIND, so arguments do not drop it), so
# browsers reach it from outside the loopback: taking control then needs the token the
# server prints at start-up (docker logs). Recordings (the Record button's ./recordings)
# go to the /data volume, which the server's user owns.
FROM rust:1-bookworm AS build
RUN apt-get update \
 && apt-get install -y --no-install-recommends libudev-dev pkg-config \
 && rm -rf /var/lib/apt/lists/*
WORKDIR /src
COPY Cargo.toml Cargo.lock ./
COPY server server
COPY web web
COPY assets assets
COPY terrains terrains
COPY benches benches
COPY examples examples
COPY tests tests
RUN cargo build --release --locked --bin tracksight \
 && strip target/release/tracksight

FROM debian:bookworm-slim
RUN apt-get update \
 && apt-get install -y --no-install-recommends libudev1 ca-certificates \
 && rm -rf /var/lib/apt/lists/* \
 && useradd --system --no-create-home tracksight
COPY --from=build /src/target/release/tracksight /usr/local/bin/tracksight
RUN mkdir -p /data && chown tracksight /data
WORKDIR /data
VOLUME /data
USER tracksight
ENV TRACKSIGHT_BIND=0.0.0.0:8080
EXPOSE 8080
# Healthy while the server answers /api/health with 200 (its robot link up); asked on the
# loopback port TRACKSIGHT_BIND names.
HEALTHCHECK --interval=10s --timeout=5s --start-period=15s --retries=3 CMD ["tracksight", "health", "--timeout", "4"]
ENTRYPOINT ["tracksight"]
CMD ["serve"]

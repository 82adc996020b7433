# usv-gcs: multi-stage build. Build context: the repository root
#   docker build -f docker/Dockerfile -t usv-gcs .
# Run the server with five built-in boats:
#   docker run -p 8080:8080 -p 14550:14550/udp -v usv-gcs-data:/data usv-gcs serve --sim 5
FROM rust:1-bookworm AS build
WORKDIR /src
# dependencies first, so source edits do not rebuild them
COPY Cargo.toml Cargo.lock ./
COPY benches benches
RUN mkdir src && echo 'fn main() {}' > src/main.rs && echo '' > src/lib.rs \
    && cargo build --release --locked --bin usv-gcs || true
COPY src src
COPY migrations migrations
COPY web-ui web-ui
RUN touch src/main.rs src/lib.rs && cargo build --release --locked --bin usv-gcs

FROM debian:bookworm-slim AS runtime
RUN apt-get update && apt-get install -y --no-install-recommends ca-certificates tini \
    && rm -rf /var/lib/apt/lists/* \
    && useradd --system --uid 10001 --home-dir /data --shell /usr/sbin/nologin usv \
    && mkdir -p /data && chown usv /data
COPY --from=build /src/target/release/usv-gcs /usr/local/bin/usv-gcs
USER usv
WORKDIR /data
VOLUME ["/data"]
# HTTP (API and dashboard) and MAVLink
EXPOSE 8080/tcp 14550/udp
ENTRYPOINT ["/usr/bin/tini", "--", "/usr/local/bin/usv-gcs"]
# inside a container the API must listen beyond loopback to be published
CMD ["serve", "--http", "0.0.0.0:8080", "--mavlink", "udpin:0.0.0.0:14550", "--db", "/data/usv-gcs.db", "--tlog-dir", "/data/tlogs"]

# rinknavd for an arena server, headless. Build from the repository root:
#   docker build -f docker/Dockerfile -t rinknav .
# Multi-stage: the build stage has the -dev packages, the runtime stage only the shared
# libraries, the binaries, the dashboard and the example config; it runs as a non-root user.
FROM debian:bookworm AS build
RUN apt-get update -q && DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends \
      g++ cmake ninja-build pkg-config libboost1.74-dev libeigen3-dev nlohmann-json3-dev libspdlog-dev catch2 libmosquitto-dev \
    && rm -rf /var/lib/apt/lists/*
WORKDIR /src
COPY CMakeLists.txt ./
COPY protocol protocol
COPY config config
COPY server server
COPY clients clients
COPY tests tests
RUN cmake -S . -B build -G Ninja -DCMAKE_BUILD_TYPE=Release -DRINKNAV_TESTS=OFF \
    && cmake --build build --target rinknavd rinknav-bridge rinknav-watch rinknav-sim rinknav-decode rinknav-analyze rinknav-calibrate

FROM debian:bookworm-slim
# spdlog/fmt and libmosquitto are the only shared libraries beyond libstdc++; curl is for the health check.
RUN apt-get update -q && DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends \
      libspdlog1.10 libfmt9 libmosquitto1 curl ca-certificates \
    && rm -rf /var/lib/apt/lists/* \
    && useradd --system --uid 10001 --home /var/lib/rinknav --create-home rinknav
COPY --from=build /src/build/bin/ /usr/local/bin/
COPY clients/dashboard /usr/share/rinknav/dashboard
COPY config/sormarka.json /etc/rinknav/config.json
USER rinknav
WORKDIR /var/lib/rinknav
# The config (read-only) and the recordings (record_dir "sessions" under the work dir).
VOLUME ["/etc/rinknav", "/var/lib/rinknav/sessions"]
# http + WebSocket, phones (UDP), bridges (TCP)
EXPOSE 8080/tcp 56204/udp 5404/tcp
HEALTHCHECK --interval=10s --timeout=3s --start-period=5s --retries=3 CMD curl -fsS http://127.0.0.1:8080/healthz || exit 1
ENTRYPOINT ["/usr/local/bin/rinknavd", "--www", "/usr/share/rinknav/dashboard"]
CMD ["--config", "/etc/rinknav/config.json"]

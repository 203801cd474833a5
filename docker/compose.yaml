# rinknavd on the arena server: `docker compose -f docker/compose.yaml up -d` from the repo root.
# Host networking: the phones' UDP and the decoders (which rinknavd dials on the timing
# network) need the host's addresses; the published ports below are what it listens on.
services:
  rinknavd:
    build:
      context: ..
      dockerfile: docker/Dockerfile
    image: rinknav:latest
    restart: unless-stopped
    network_mode: host          # 8080/tcp dashboards, 56204/udp phones, 5404/tcp bridges
    volumes:
      - ../config/sormarka.json:/etc/rinknav/config.json:ro   # your arena's config
      # recordings, for rinknav-analyze: the folder must be writable by the image's user
      # (uid 10001): `install -d -o 10001 docker/sessions` once, before the first `up`
      - ./sessions:/var/lib/rinknav/sessions
    # The daemon logs to stderr; Docker keeps at most 5 × 10 MB of it (the default keeps all).
    logging:
      driver: json-file
      options:
        max-size: "10m"
        max-file: "5"
    # Without host networking, publish the ports instead:
    # ports: ["8080:8080/tcp", "56204:56204/udp", "5404:5404/tcp"]

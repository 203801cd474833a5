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
      - ./sessions:/var/lib/rinknav/sessions                  # recordings, for rinknav-analyze
    # Without host networking, publish the ports instead:
    # ports: ["8080:8080/tcp", "56204:56204/udp", "5404:5404/tcp"]

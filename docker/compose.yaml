# The server and a separate simulated fleet, as two containers.
#   docker compose -f docker/compose.yaml up --build
# Dashboard: http://127.0.0.1:8080
services:
  server:
    build:
      context: ..
      dockerfile: docker/Dockerfile
    image: usv-gcs
    command: ["serve", "--http", "0.0.0.0:8080", "--mavlink", "udpin:0.0.0.0:14550",
              "--db", "/data/usv-gcs.db", "--tlog-dir", "/data/tlogs"]
    ports:
      - "127.0.0.1:8080:8080/tcp"
      - "14550:14550/udp"
    volumes:
      - usv-gcs-data:/data
    restart: unless-stopped

  fleet:
    image: usv-gcs
    depends_on:
      - server
    # five SITL-style boats sending to the server's MAVLink port; the
    # address must be numeric, so the fleet resolves the service name first
    entrypoint: ["/bin/sh", "-c"]
    command:
      - exec /usr/local/bin/usv-gcs sim --boats 5 --gcs "$(getent hosts server | cut -d' ' -f1):14550" --speedup 1
    restart: unless-stopped

volumes:
  usv-gcs-data:

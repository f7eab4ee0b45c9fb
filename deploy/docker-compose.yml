# eha-health on one Docker host: a zenoh router, the plant simulator, the monitor and the prognostics node, each in
# its own container of the locally built image (deploy/build-image.sh), on a private network.
#
#   deploy/build-image.sh && docker-compose -f deploy/docker-compose.yml up -d
#   docker-compose -f deploy/docker-compose.yml run --rm cli watch
#   docker-compose -f deploy/docker-compose.yml run --rm cli inject --unit u1 --fault spool_friction=0.6
#   docker-compose -f deploy/docker-compose.yml run --rm cli history --unit u1
#
# The router (`eha router`: a router-mode zenoh session of the same binary, so of the same zenoh version) is the
# bus: every node and every tool is its client (`EHA_ZENOH_CONFIG` below: client mode, connect to tcp/router:7447,
# no scouting). Any node, the plant included, can restart without cutting the others off from each other. The
# router's port is published on the host's loopback, so `eha watch -e tcp/127.0.0.1:7447 --no-multicast-scouting`
# works from the host too. This file is the open bus of a closed network (a lab bench, one host); for a shared
# network use docker-compose.secure.yml (TLS with client certificates, access control by role; deploy/README.md).
#
# The health history (SQLite) lives in a named volume: it survives `docker-compose down` (not `down -v`) and a
# restart resumes every unit's trend. The estimator ships in the image (embedded in the binary), so the prognostics
# node answers its first preflight within seconds of starting. EHA_ESTIMATOR_ARGS (training options, e.g.
# "--training 12000") asks for another one: the node then trains it at start, logging its progress every few
# seconds, into /cache inside the container (add a volume there to keep it across `down`).

x-eha: &eha
  image: ${EHA_IMAGE:-eha-health:latest}
  environment:
    RUST_LOG: ${RUST_LOG:-info}
    EHA_ZENOH_CONFIG: /etc/eha/zenoh.json5
  volumes:
    - ./fleet.toml:/etc/eha/fleet.toml:ro
    - ./zenoh-client.json5:/etc/eha/zenoh.json5:ro
  restart: unless-stopped

services:
  router:
    <<: *eha
    environment:
      RUST_LOG: ${RUST_LOG:-info}
    volumes: []
    command: router -l tcp/0.0.0.0:7447 --no-multicast-scouting
    ports:
      - "127.0.0.1:${EHA_PORT:-7447}:7447"

  plant:
    <<: *eha
    command: plant --config /etc/eha/fleet.toml
    depends_on: [router]

  monitor:
    <<: *eha
    command: monitor --config /etc/eha/fleet.toml
    depends_on: [router]

  prognostics:
    <<: *eha
    command: prognostics --config /etc/eha/fleet.toml --data-dir /data --quiet ${EHA_ESTIMATOR_ARGS:-}
    volumes:
      - ./fleet.toml:/etc/eha/fleet.toml:ro
      - ./zenoh-client.json5:/etc/eha/zenoh.json5:ro
      - eha-data:/data
    depends_on: [router]

  # Operator tools (`eha watch`, `inject`, `history`, `preflight`, `maintenance`, `status`) on the same network:
  # `docker-compose run --rm cli ...`.
  cli:
    <<: *eha
    profiles: ["tools"]
    restart: "no"
    command: --help

volumes:
  eha-data:

# eha-health on one Docker host: the plant simulator, the monitor and the prognostics node, each in its own
# container of the locally built image (deploy/build-image.sh), on a private network.
#
#   deploy/build-image.sh && docker-compose -f deploy/docker-compose.yml up -d
#   docker-compose -f deploy/docker-compose.yml run --rm cli watch -e tcp/plant:7447 --no-multicast-scouting
#   docker-compose -f deploy/docker-compose.yml run --rm cli inject --unit u1 --fault spool_friction=0.6 \
#       -e tcp/plant:7447 --no-multicast-scouting
#   docker-compose -f deploy/docker-compose.yml run --rm cli history --unit u1 -e tcp/plant:7447 --no-multicast-scouting
#
# Multicast scouting is off everywhere (it does not cross Docker networks): the plant listens on tcp/7447 and every
# other session connects to it by name; the peers then find each other through it (gossip). The plant's port is
# published on the host's loopback, so `eha watch -e tcp/127.0.0.1:7447 --no-multicast-scouting` works from the
# host too. The health history (SQLite) and the trained estimator live in named volumes: they survive
# `docker-compose down` (not `down -v`) and a restart resumes every unit's trend. The first start of the prognostics
# node trains the estimator (8–15 min on 2 cores); set EHA_ESTIMATOR_ARGS (e.g. "--training 600
# --surrogate-degree 3") for a smaller, faster, less accurate one.

x-eha: &eha
  image: ${EHA_IMAGE:-eha-health:latest}
  environment:
    RUST_LOG: ${RUST_LOG:-info}
  volumes:
    - ./fleet.toml:/etc/eha/fleet.toml:ro
  restart: unless-stopped

services:
  plant:
    <<: *eha
    command: plant --config /etc/eha/fleet.toml -l tcp/0.0.0.0:7447 --no-multicast-scouting
    ports:
      - "127.0.0.1:${EHA_PORT:-7447}:7447"

  monitor:
    <<: *eha
    command: monitor --config /etc/eha/fleet.toml -e tcp/plant:7447 --no-multicast-scouting
    depends_on: [plant]

  prognostics:
    <<: *eha
    command: >-
      prognostics --config /etc/eha/fleet.toml -e tcp/plant:7447 --no-multicast-scouting
      --data-dir /data --quiet ${EHA_ESTIMATOR_ARGS:-}
    volumes:
      - ./fleet.toml:/etc/eha/fleet.toml:ro
      - eha-data:/data
      - eha-cache:/cache
    depends_on: [plant, monitor]

  # Operator tools (`eha watch`, `inject`, `history`, `preflight`, `maintenance`) on the same network: `docker-compose run --rm cli ...`.
  cli:
    <<: *eha
    profiles: ["tools"]
    restart: "no"
    command: --help

volumes:
  eha-data:
  eha-cache:

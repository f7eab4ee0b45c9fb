# eha-health on a shared network: the deployment of docker-compose.yml with zenoh's security. The router listens
# on TLS only and requires a client certificate signed by the deployment's authority (mutual TLS); its access
# control (secure/router.json5) allows each role, named by its certificate's common name, only what it needs, and
# denies everything else. Each container holds only its own certificate and key.
#
#   deploy/secure/make-certs.sh deploy/secure/certs        # once: the authority and a certificate per role
#   deploy/build-image.sh
#   EHA_CERTS=secure/certs docker-compose -f deploy/docker-compose.secure.yml up -d
#   EHA_CERTS=secure/certs docker-compose -f deploy/docker-compose.secure.yml run --rm operator watch
#   EHA_CERTS=secure/certs docker-compose -f deploy/docker-compose.secure.yml run --rm operator inject --unit u1 --fault spool_friction=0.6
#   EHA_CERTS=secure/certs docker-compose -f deploy/docker-compose.secure.yml run --rm viewer history --unit u1
#
# EHA_CERTS is the folder make-certs.sh wrote (relative to this file, or absolute); the keys in it are never
# committed (.gitignore). The router's TLS port is published on the host's loopback ($EHA_PORT, default 7447); a
# host tool connects with a copy of secure/operator.json5 whose paths name the host's files. See deploy/README.md,
# "Security", for the roles, adding an operator and rotating a certificate.

x-eha: &eha
  image: ${EHA_IMAGE:-eha-health:latest}
  restart: unless-stopped

x-env: &env
  RUST_LOG: ${RUST_LOG:-info}
  EHA_ZENOH_CONFIG: /etc/eha/zenoh.json5

services:
  router:
    <<: *eha
    environment:
      RUST_LOG: ${RUST_LOG:-info}
    command: router -c /etc/eha/zenoh.json5
    volumes:
      - ./secure/router.json5:/etc/eha/zenoh.json5:ro
      - ${EHA_CERTS:?set EHA_CERTS to the folder of deploy/secure/make-certs.sh}/ca.pem:/certs/ca.pem:ro
      - ${EHA_CERTS}/router.pem:/certs/router.pem:ro
      - ${EHA_CERTS}/router.key:/certs/router.key:ro
    ports:
      - "127.0.0.1:${EHA_PORT:-7447}:7447"

  plant:
    <<: *eha
    environment: *env
    command: plant --config /etc/eha/fleet.toml
    volumes:
      - ./fleet.toml:/etc/eha/fleet.toml:ro
      - ./secure/plant.json5:/etc/eha/zenoh.json5:ro
      - ${EHA_CERTS}/ca.pem:/certs/ca.pem:ro
      - ${EHA_CERTS}/plant.pem:/certs/plant.pem:ro
      - ${EHA_CERTS}/plant.key:/certs/plant.key:ro
    depends_on: [router]

  monitor:
    <<: *eha
    environment: *env
    command: monitor --config /etc/eha/fleet.toml
    volumes:
      - ./fleet.toml:/etc/eha/fleet.toml:ro
      - ./secure/monitor.json5:/etc/eha/zenoh.json5:ro
      - ${EHA_CERTS}/ca.pem:/certs/ca.pem:ro
      - ${EHA_CERTS}/monitor.pem:/certs/monitor.pem:ro
      - ${EHA_CERTS}/monitor.key:/certs/monitor.key:ro
    depends_on: [router]

  prognostics:
    <<: *eha
    environment: *env
    command: prognostics --config /etc/eha/fleet.toml --data-dir /data --quiet ${EHA_ESTIMATOR_ARGS:-}
    volumes:
      - ./fleet.toml:/etc/eha/fleet.toml:ro
      - ./secure/prognostics.json5:/etc/eha/zenoh.json5:ro
      - ${EHA_CERTS}/ca.pem:/certs/ca.pem:ro
      - ${EHA_CERTS}/prognostics.pem:/certs/prognostics.pem:ro
      - ${EHA_CERTS}/prognostics.key:/certs/prognostics.key:ro
      - eha-data:/data
    depends_on: [router]

  # A maintenance engineer's tools (watch, history, preflight, maintenance, status, fault injection on the
  # simulator): `docker-compose -f docker-compose.secure.yml run --rm operator ...`.
  operator:
    <<: *eha
    environment: *env
    profiles: ["tools"]
    restart: "no"
    command: --help
    volumes:
      - ./secure/operator.json5:/etc/eha/zenoh.json5:ro
      - ${EHA_CERTS}/ca.pem:/certs/ca.pem:ro
      - ${EHA_CERTS}/operator.pem:/certs/operator.pem:ro
      - ${EHA_CERTS}/operator.key:/certs/operator.key:ro

  # Read-only tools (watch, history, status): `docker-compose -f docker-compose.secure.yml run --rm viewer ...`.
  viewer:
    <<: *eha
    environment: *env
    profiles: ["tools"]
    restart: "no"
    command: --help
    volumes:
      - ./secure/viewer.json5:/etc/eha/zenoh.json5:ro
      - ${EHA_CERTS}/ca.pem:/certs/ca.pem:ro
      - ${EHA_CERTS}/viewer.pem:/certs/viewer.pem:ro
      - ${EHA_CERTS}/viewer.key:/certs/viewer.key:ro

volumes:
  eha-data:

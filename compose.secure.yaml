# The secure bus for compose.yaml: TLS only, a password per service identity, the router's access control
# (deploy/zenoh/router.json5). One step to set up, then the usual command with this file on top:
#   edgetrace secure init .edgetrace/secure          # CA, router certificate, passwords, configs (local)
#   docker compose -f compose.yaml -f compose.secure.yaml --profile sim up
# EDGETRACE_SECURE_DIR names another folder. Each service mounts only its own identity's folder
# (services/launcher/secure.py: SERVICE_IDENTITY); the router mounts DIR/router and runs in it, so the
# relative paths of router.json5 resolve. The images run as uid 10001 and the files are 0700/0600 for
# their owner only: on Linux make them with 'sudo edgetrace secure init --owner 10001 DIR' (or chown -R).
# The same setup without Docker: edgetrace up --profile sim --secure .edgetrace/secure

services:
  router:
    command: ["-c", "/etc/edgetrace/zenoh/router.json5", "--rest-http-port", "127.0.0.1:8000"]
    working_dir: /etc/edgetrace/zenoh
    volumes:
      - ${EDGETRACE_SECURE_DIR:-./.edgetrace/secure}/router:/etc/edgetrace/zenoh:ro

  model:
    environment:
      EDGETRACE_ZENOH_CONNECT: tls/router:7447
      EDGETRACE_ZENOH_CONFIG: /etc/edgetrace/zenoh/zenoh.json5
    volumes:
      - ${EDGETRACE_SECURE_DIR:-./.edgetrace/secure}/model:/etc/edgetrace/zenoh:ro

  pins:
    environment:
      EDGETRACE_ZENOH_CONNECT: tls/router:7447
      EDGETRACE_ZENOH_CONFIG: /etc/edgetrace/zenoh/zenoh.json5
    volumes:
      - ${EDGETRACE_SECURE_DIR:-./.edgetrace/secure}/pins:/etc/edgetrace/zenoh:ro

  coordinator:
    environment:
      EDGETRACE_ZENOH_CONNECT: tls/router:7447
      EDGETRACE_ZENOH_CONFIG: /etc/edgetrace/zenoh/zenoh.json5
    volumes:
      - ${EDGETRACE_SECURE_DIR:-./.edgetrace/secure}/coordinator:/etc/edgetrace/zenoh:ro

  sim:
    environment:
      EDGETRACE_ZENOH_CONNECT: tls/router:7447
      EDGETRACE_ZENOH_CONFIG: /etc/edgetrace/zenoh/zenoh.json5
    volumes:
      - ${EDGETRACE_SECURE_DIR:-./.edgetrace/secure}/rig:/etc/edgetrace/zenoh:ro

  arm:
    environment:
      EDGETRACE_ZENOH_CONNECT: tls/router:7447
      EDGETRACE_ZENOH_CONFIG: /etc/edgetrace/zenoh/zenoh.json5
    volumes:
      - ${EDGETRACE_SECURE_DIR:-./.edgetrace/secure}/rig:/etc/edgetrace/zenoh:ro

  rig-check:
    environment:
      EDGETRACE_ZENOH_CONNECT: tls/router:7447
      EDGETRACE_ZENOH_CONFIG: /etc/edgetrace/zenoh/zenoh.json5
    volumes:
      - ${EDGETRACE_SECURE_DIR:-./.edgetrace/secure}/tool:/etc/edgetrace/zenoh:ro
  view:
    environment:
      EDGETRACE_ZENOH_CONNECT: tls/router:7447
      EDGETRACE_ZENOH_CONFIG: /etc/edgetrace/zenoh/zenoh.json5
    volumes:
      - ${EDGETRACE_SECURE_DIR:-./.edgetrace/secure}/view:/etc/edgetrace/zenoh:ro

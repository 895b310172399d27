# The edgetrace stack: a zenoh router and every service, one image for all Python services.
# docs/compose.md has every command: bring it up, start a run, read the results, switch to the rig.
#   docker compose --profile sim up     simulated rig (CI, laptops)
#   docker compose --profile rig up     ABB IRB120 + USB camera (set EDGETRACE_ARM_HOST, EDGETRACE_PINS_SOURCE=usb)
#   docker compose up                   NO rig: the model, pins and coordinator only; rig-check says so
#   edgetrace up --profile sim          the same services as local processes, no Docker needed
#   add --profile view                  the live view (Foxglove: ws://localhost:8765) and a recording per run
# The containers run as uid 10001 on a read-only root filesystem: they write only to the volumes
# (/data/models, /data/results) and to a private /tmp (matplotlib's cache, MPLCONFIGDIR).
# The router listens on every interface of the compose network only; the host sees it on loopback.
# Plain tcp without authentication, for one machine. The secure bus (TLS, a password per service, access
# control) is compose.secure.yaml on top: edgetrace secure init .edgetrace/secure, then
#   docker compose -f compose.yaml -f compose.secure.yaml --profile sim up

name: edgetrace

x-python-service: &python-service
  image: edgetrace:0.1.0
  build: .
  init: true
  restart: unless-stopped
  read_only: true
  tmpfs:
    - /tmp
  depends_on:
    router:
      condition: service_healthy

x-common-env: &common-env
  EDGETRACE_ZENOH_CONNECT: tcp/router:7447
  EDGETRACE_RIG: ${EDGETRACE_RIG:-sim}
  EDGETRACE_LOG_LEVEL: ${EDGETRACE_LOG_LEVEL:-INFO}
  OMP_NUM_THREADS: "1"
  OPENBLAS_NUM_THREADS: "1"
  MKL_NUM_THREADS: "1"
  MPLCONFIGDIR: /tmp/matplotlib

services:
  router:
    image: eclipse/zenoh:1.10.2
    init: true
    restart: unless-stopped
    command: ["--listen", "tcp/0.0.0.0:7447", "--no-multicast-scouting", "--rest-http-port", "127.0.0.1:8000"]
    ports:
      - "127.0.0.1:7447:7447"
    healthcheck:
      test: ["CMD", "wget", "-q", "-O", "/dev/null", "http://127.0.0.1:8000/@/*/router"]
      interval: 10s
      timeout: 5s
      retries: 3
      start_period: 5s

  model:
    <<: *python-service
    command: ["python", "-m", "edgetrace.services.model"]
    environment:
      <<: *common-env
      EDGETRACE_MODEL_STORE_DIR: /data/models
    volumes:
      - models:/data/models
    # healthchecks look for the service's token on this stack's rig (EDGETRACE_RIG); the model's is rig-less
    healthcheck:
      test: ["CMD", "python", "-m", "edgetrace.services.launcher.health", "model"]
      interval: 15s
      timeout: 10s
      retries: 3
      start_period: 30s

  pins:
    <<: *python-service
    command: ["python", "-m", "edgetrace.services.pins"]
    environment:
      <<: *common-env
      EDGETRACE_PINS_SOURCE: ${EDGETRACE_PINS_SOURCE:-zenoh}
    healthcheck:
      test: ["CMD", "python", "-m", "edgetrace.services.launcher.health", "pins"]
      interval: 15s
      timeout: 10s
      retries: 3
      start_period: 30s

  coordinator:
    <<: *python-service
    command: ["python", "-m", "edgetrace.services.coordinator"]
    depends_on:
      router:
        condition: service_healthy
      model:
        condition: service_healthy
      pins:
        condition: service_healthy
      sim:
        condition: service_healthy
        required: false
      arm:
        condition: service_healthy
        required: false
    working_dir: /data/results
    environment:
      <<: *common-env
      EDGETRACE_RESULTS_DIR: /data/results
    volumes:
      - results:/data/results
    healthcheck:
      test: ["CMD", "python", "-m", "edgetrace.services.launcher.health", "coordinator"]
      interval: 15s
      timeout: 10s
      retries: 3
      start_period: 30s

  sim:
    <<: *python-service
    profiles: ["sim"]
    command: ["python", "-m", "edgetrace.sim"]
    environment:
      <<: *common-env
    healthcheck:
      test: ["CMD", "python", "-m", "edgetrace.services.launcher.health", "sim"]
      interval: 15s
      timeout: 10s
      retries: 3
      start_period: 60s

  arm:
    <<: *python-service
    profiles: ["rig"]
    command: ["python", "-m", "edgetrace.services.arm"]
    environment:
      <<: *common-env
      EDGETRACE_ARM_HOST: ${EDGETRACE_ARM_HOST:-127.0.0.1}
      EDGETRACE_ARM_PORT: ${EDGETRACE_ARM_PORT:-5000}
    healthcheck:
      test: ["CMD", "python", "-m", "edgetrace.services.launcher.health", "arm"]
      interval: 15s
      timeout: 10s
      retries: 3
      start_period: 30s

  # one-shot: exits 0 once a sim or arm joins the bus, else (plain 'docker compose up') says no rig runs
  rig-check:
    <<: *python-service
    restart: "no"
    command: ["python", "-m", "edgetrace.services.launcher.rigcheck", "--wait-s", "120"]
    environment:
      <<: *common-env

  view:
    <<: *python-service
    profiles: ["view"]
    command: ["python", "-m", "edgetrace.services.observe"]
    environment:
      <<: *common-env
      EDGETRACE_VIEW_HOST: 0.0.0.0
      EDGETRACE_VIEW_PORT: "8765"
      EDGETRACE_VIEW_RECORD_DIR: /data/results/recordings
    ports:
      - "127.0.0.1:8765:8765"
    volumes:
      - results:/data/results
    healthcheck:
      test: ["CMD", "python", "-m", "edgetrace.services.launcher.health", "view"]
      interval: 15s
      timeout: 10s
      retries: 3
      start_period: 30s

volumes:
  models:
  results:

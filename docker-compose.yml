# The multi-container form of `dess run`: the same commands, one service per process.
#   docker compose up --build --exit-code-from plant
#       runs the scenario to the end: when the plant exits, compose stops the other services
#       (the recorder has finished its log by then: it stops on the plant's done status, or
#       closes it cleanly on SIGTERM) and returns the plant's exit code. Results: ./logs/compose/
#       (run.mcap, summary.json, trajectory.npz, fig4.png); then `dess report logs/compose/run.mcap`.
#   The scenario is in one place: scenarios/compose.toml (mounted read-only, no rebuild), named
#   once below (x-scenario). The plant and the agents read it; the recorder takes the plant's
#   resolved scenario over Zenoh (plant/config) into the log's metadata.
# Every service's command is a `dess` subcommand (the image's entrypoint is `dess`);
# tests/test_compose.py checks them against the CLI. Scouting is off: every process
# connects explicitly to the router service.
# Security: the one-shot `access` service writes fresh credentials for every `up` into ./access/
# (mode 0600: `dess access init`): one Zenoh identity per process (plant, recorder, agent-<i>,
# links) and the router's configuration (user dictionary + access control, deny by default).
# The router admits only those identities, each to its own keys; every other service opens its
# session with its own file (--access access/<role>.json5, which names tcp/router:7447).
# `dess links set ... --access access/links.json5` changes links from outside (publish the
# router's port, or `docker compose exec`).
name: dess

x-scenario: &scenario scenarios/compose.toml

x-dess: &dess
  image: dess:latest
  build: .
  volumes:
    - ./logs:/app/logs
    - ./scenarios:/app/scenarios:ro
    - ./access:/app/access
  restart: "no"

x-after-access: &after-access
  access: {condition: service_completed_successfully}
  router: {condition: service_started}

services:
  access:
    <<: *dess
    command: ["access", "init", "--run", "compose", "--agents", "10", "--out", "access",
              "--connect", "tcp/router:7447", "--listen", "tcp/0.0.0.0:7447",
              "--hub-dir", "/app/access", "--force"]

  router:
    <<: *dess
    depends_on: {access: {condition: service_completed_successfully}}
    command: ["router", "--access", "access/hub.json5"]

  recorder:
    <<: *dess
    depends_on: *after-access
    command: ["record", "--run", "compose", "--access", "access/recorder.json5",
              "--connect-timeout", "30", "--out", "logs/compose/run.mcap"]

  plant:
    <<: *dess
    depends_on:
      <<: *after-access
      recorder: {condition: service_started}
    command: ["plant", *scenario, "--run", "compose", "--access", "access/plant.json5",
              "--connect-timeout", "30", "--wait-recorder", "--wait-agents", "120",
              "--out", "logs/compose"]

  agent1:
    <<: *dess
    depends_on: *after-access
    command: ["agent", "--id", "1", *scenario, "--run", "compose", "--access", "access/agent-1.json5",
              "--connect-timeout", "30", "--wait-plant", "300"]

  agent2:
    <<: *dess
    depends_on: *after-access
    command: ["agent", "--id", "2", *scenario, "--run", "compose", "--access", "access/agent-2.json5",
              "--connect-timeout", "30", "--wait-plant", "300"]

  agent3:
    <<: *dess
    depends_on: *after-access
    command: ["agent", "--id", "3", *scenario, "--run", "compose", "--access", "access/agent-3.json5",
              "--connect-timeout", "30", "--wait-plant", "300"]

  agent4:
    <<: *dess
    depends_on: *after-access
    command: ["agent", "--id", "4", *scenario, "--run", "compose", "--access", "access/agent-4.json5",
              "--connect-timeout", "30", "--wait-plant", "300"]

  agent5:
    <<: *dess
    depends_on: *after-access
    command: ["agent", "--id", "5", *scenario, "--run", "compose", "--access", "access/agent-5.json5",
              "--connect-timeout", "30", "--wait-plant", "300"]

  agent6:
    <<: *dess
    depends_on: *after-access
    command: ["agent", "--id", "6", *scenario, "--run", "compose", "--access", "access/agent-6.json5",
              "--connect-timeout", "30", "--wait-plant", "300"]

  agent7:
    <<: *dess
    depends_on: *after-access
    command: ["agent", "--id", "7", *scenario, "--run", "compose", "--access", "access/agent-7.json5",
              "--connect-timeout", "30", "--wait-plant", "300"]

  agent8:
    <<: *dess
    depends_on: *after-access
    command: ["agent", "--id", "8", *scenario, "--run", "compose", "--access", "access/agent-8.json5",
              "--connect-timeout", "30", "--wait-plant", "300"]

  agent9:
    <<: *dess
    depends_on: *after-access
    command: ["agent", "--id", "9", *scenario, "--run", "compose", "--access", "access/agent-9.json5",
              "--connect-timeout", "30", "--wait-plant", "300"]

  agent10:
    <<: *dess
    depends_on: *after-access
    command: ["agent", "--id", "10", *scenario, "--run", "compose", "--access", "access/agent-10.json5",
              "--connect-timeout", "30", "--wait-plant", "300"]

  # --- profile cluster: a Dask scheduler and workers for `dess study` / `dess screen` --------
  #   docker compose --profile cluster up --build --exit-code-from study dask-scheduler dask-worker study
  # runs studies/paper_choices.toml on two workers (results in ./logs/study-paper_choices/) and
  # stops the cluster when the study ends;
  # `--scale dask-worker=N` for more. With the scheduler's port published, a dess on the host
  # (same version as the image) can use it too: dess study FILE --scheduler tcp://localhost:8786.
  # The image is built with the cluster extra (dask[distributed]); the workers import dess from it.
  dask-scheduler:
    image: dess-cluster:latest
    build: {context: ., args: {EXTRAS: "[cluster]"}}
    profiles: [cluster]
    entrypoint: ["dask"]
    command: ["scheduler", "--port", "8786"]
    ports: ["8786:8786"]

  dask-worker:
    image: dess-cluster:latest
    build: {context: ., args: {EXTRAS: "[cluster]"}}
    profiles: [cluster]
    entrypoint: ["dask"]
    command: ["worker", "tcp://dask-scheduler:8786", "--nworkers", "1", "--nthreads", "1"]
    depends_on: {dask-scheduler: {condition: service_started}}
    deploy: {replicas: 2}

  study:
    image: dess-cluster:latest
    build: {context: ., args: {EXTRAS: "[cluster]"}}
    profiles: [cluster]
    volumes: ["./logs:/app/logs", "./studies:/app/studies:ro"]
    command: ["study", "studies/paper_choices.toml", "--scheduler", "tcp://dask-scheduler:8786",
              "--scheduler-timeout", "60", "--out", "logs/study-paper_choices"]
    depends_on: {dask-worker: {condition: service_started}}

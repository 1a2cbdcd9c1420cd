# Recall's roles as containers on one host (docs/deploy.md), secured (docs/security.md):
#
#   bash deploy/build-image.sh && bash deploy/make-secrets.sh
#   docker compose -f deploy/docker-compose.yml up --scale env=2 --scale actor=4
#
# Every replica of a service runs the same command: env servers and actors name
# themselves after their container, and actors claim free environment instances, so
# scaling up or down, before or during a run, needs no other change. The learner resumes
# the run from its checkpoint when the run directory holds one, and the replay server
# reloads its snapshot and journal from the volume replay-data. The router requires
# credentials and gives each role's user only that role's rights; each service logs in
# with its own secret from deploy/secrets/ (made by make-secrets.sh, never committed).
#
# Variables (from the shell or an .env file beside this one):
#   RECALL_CONFIG         the run config on the host (default ../configs/distributed.toml)
#   RECALL_RUN            the run name, key prefix recall/<run>/ (default r1)
#   RECALL_RUNS           where run directories go on the host (default ../runs, so the
#                         run is runs/<run>/ as for `recall train`)
#   RECALL_SECRETS        the folder make-secrets.sh wrote (default ./secrets)
#   RECALL_PORT           the router's port on the host (default 7447)
#   RECALL_BIND           the host address the port is published on (default 127.0.0.1:
#                         only this host reaches the router)
#   RECALL_UPSTREAM       routers on other hosts this one connects to, as a JSON list,
#                         e.g. '["tcp/10.0.0.1:7447"]' (default none)
#   RECALL_ROUTER_ID      this router's Zenoh id in hex (default random)
#   RECALL_UPSTREAM_ID    the ids of the RECALL_UPSTREAM routers, comma-separated: they
#                         carry everything here (default none)
#   RECALL_ENV_INSTANCES  environment instances per env server (default 4)
#   RECALL_IMAGE          the image (default recall:local)

x-role: &role
  image: ${RECALL_IMAGE:-recall:local}
  restart: on-failure
  volumes:
    - ${RECALL_CONFIG:-../configs/distributed.toml}:/etc/recall/run.toml:ro
  networks: [recall]
  depends_on:
    router:
      condition: service_healthy

x-health: &health
  interval: 5s
  timeout: 5s
  retries: 3

services:
  router:
    image: ${RECALL_IMAGE:-recall:local}
    restart: on-failure
    command: ["router", "--listen", "tcp/0.0.0.0:7447", "--users", "/run/secrets/users",
              "--credentials", "/run/secrets/router", "--cfg", "scouting/multicast/enabled:false",
              "--zid", "${RECALL_ROUTER_ID:-}", "--cfg", "connect/endpoints:${RECALL_UPSTREAM:-[]}",
              "--upstream-id", "${RECALL_UPSTREAM_ID:-}"]
    secrets: [users, router]
    ports:
      - "${RECALL_BIND:-127.0.0.1}:${RECALL_PORT:-7447}:7447"
    networks: [recall]
    healthcheck:
      test: ["CMD", "/usr/local/bin/recall", "health", "--role", "router",
             "--connect", "tcp/127.0.0.1:7447", "--credentials", "/run/secrets/router"]
      interval: 2s
      timeout: 5s
      retries: 30

  replay:
    <<: *role
    secrets: [replay]
    command: ["replay", "/etc/recall/run.toml", "--run", "${RECALL_RUN:-r1}", "--data", "/data",
              "--connect", "tcp/router:7447", "--credentials", "/run/secrets/replay"]
    volumes:
      - ${RECALL_CONFIG:-../configs/distributed.toml}:/etc/recall/run.toml:ro
      - replay-data:/data
    # Time to write the last snapshot after SIGTERM.
    stop_grace_period: 60s
    healthcheck:
      <<: *health
      test: ["CMD", "/usr/local/bin/recall", "health", "--role", "replay", "--run", "${RECALL_RUN:-r1}",
             "--connect", "tcp/router:7447", "--credentials", "/run/secrets/replay"]

  learner:
    <<: *role
    secrets: [learner]
    command: ["learner", "/etc/recall/run.toml", "--run", "${RECALL_RUN:-r1}", "--runs-dir", "/runs",
              "--connect", "tcp/router:7447", "--credentials", "/run/secrets/learner"]
    volumes:
      - ${RECALL_CONFIG:-../configs/distributed.toml}:/etc/recall/run.toml:ro
      - ${RECALL_RUNS:-../runs}:/runs
    # Time to write the checkpoint after SIGTERM.
    stop_grace_period: 60s
    healthcheck:
      <<: *health
      test: ["CMD", "/usr/local/bin/recall", "health", "--role", "learner", "--run", "${RECALL_RUN:-r1}",
             "--connect", "tcp/router:7447", "--credentials", "/run/secrets/learner"]

  evaluator:
    <<: *role
    secrets: [evaluator]
    command: ["evaluator", "/etc/recall/run.toml", "--run", "${RECALL_RUN:-r1}",
              "--connect", "tcp/router:7447", "--credentials", "/run/secrets/evaluator"]
    healthcheck:
      <<: *health
      test: ["CMD", "/usr/local/bin/recall", "health", "--role", "evaluator", "--run", "${RECALL_RUN:-r1}",
             "--connect", "tcp/router:7447", "--credentials", "/run/secrets/evaluator"]

  env:
    <<: *role
    secrets: [env]
    command: ["env", "serve", "/etc/recall/run.toml", "--run", "${RECALL_RUN:-r1}",
              "--instances", "${RECALL_ENV_INSTANCES:-4}",
              "--connect", "tcp/router:7447", "--credentials", "/run/secrets/env"]
    healthcheck:
      <<: *health
      test: ["CMD", "/usr/local/bin/recall", "health", "--role", "env", "--here", "--run", "${RECALL_RUN:-r1}",
             "--connect", "tcp/router:7447", "--credentials", "/run/secrets/env"]

  actor:
    <<: *role
    secrets: [actor]
    command: ["actor", "/etc/recall/run.toml", "--run", "${RECALL_RUN:-r1}",
              "--connect", "tcp/router:7447", "--credentials", "/run/secrets/actor"]
    healthcheck:
      <<: *health
      test: ["CMD", "/usr/local/bin/recall", "health", "--role", "actor", "--here", "--run", "${RECALL_RUN:-r1}",
             "--connect", "tcp/router:7447", "--credentials", "/run/secrets/actor"]

secrets:
  users: {file: "${RECALL_SECRETS:-./secrets}/users.txt"}
  router: {file: "${RECALL_SECRETS:-./secrets}/router.cred"}
  replay: {file: "${RECALL_SECRETS:-./secrets}/replay.cred"}
  learner: {file: "${RECALL_SECRETS:-./secrets}/learner.cred"}
  evaluator: {file: "${RECALL_SECRETS:-./secrets}/evaluator.cred"}
  env: {file: "${RECALL_SECRETS:-./secrets}/env.cred"}
  actor: {file: "${RECALL_SECRETS:-./secrets}/actor.cred"}

networks:
  recall: {}

volumes:
  replay-data: {}

# Two hosts on one machine (docs/deploy.md, "More than one host"): the learner, the
# replay server and the evaluator sit on the network `core` behind the router `router`;
# actors and env servers sit on the network `edge` behind their own router `edge-router`,
# which logs in to `router` as the user `router`. Only the two routers share a third
# network, `wan`, which stands for the link between two hosts: no role is on more than
# one network, and everything the roles say to each other crosses both routers.
#
#   bash deploy/build-image.sh && bash deploy/make-secrets.sh
#   docker compose -f deploy/docker-compose.two-hosts.yml up --scale actor=2
#
# Variables as in docker-compose.yml.

x-role: &role
  image: ${RECALL_IMAGE:-recall:local}
  restart: on-failure
  volumes:
    - ${RECALL_CONFIG:-../configs/distributed.toml}:/etc/recall/run.toml:ro

x-router: &router
  image: ${RECALL_IMAGE:-recall:local}
  restart: on-failure
  secrets: [users, router]
  healthcheck:
    test: ["CMD", "/usr/local/bin/recall", "health", "--role", "router",
           "--connect", "tcp/127.0.0.1:7447", "--credentials", "/run/secrets/router"]
    interval: 2s
    timeout: 5s
    retries: 30

services:
  router:
    <<: *router
    # A fixed Zenoh id: the edge router knows the router it connects to only by its id.
    command: ["router", "--listen", "tcp/0.0.0.0:7447", "--users", "/run/secrets/users",
              "--zid", "7ec411a0", "--cfg", "scouting/multicast/enabled:false"]
    ports:
      - "127.0.0.1:${RECALL_PORT:-7447}:7447"
    networks: [core, wan]

  edge-router:
    <<: *router
    command: ["router", "--listen", "tcp/0.0.0.0:7447", "--users", "/run/secrets/users",
              "--connect", "tcp/router:7447", "--credentials", "/run/secrets/router",
              "--upstream-id", "7ec411a0", "--cfg", "scouting/multicast/enabled:false"]
    networks: [edge, wan]
    depends_on:
      router:
        condition: service_healthy

  replay:
    <<: *role
    secrets: [replay]
    command: ["replay", "/etc/recall/run.toml", "--run", "${RECALL_RUN:-r1}", "--data", "/data",
              "--connect", "tcp/router:7447", "--credentials", "/run/secrets/replay"]
    volumes:
      - ${RECALL_CONFIG:-../configs/distributed.toml}:/etc/recall/run.toml:ro
      - replay-data:/data
    stop_grace_period: 60s
    networks: [core]
    depends_on:
      router:
        condition: service_healthy

  learner:
    <<: *role
    secrets: [learner]
    command: ["learner", "/etc/recall/run.toml", "--run", "${RECALL_RUN:-r1}", "--runs-dir", "/runs",
              "--connect", "tcp/router:7447", "--credentials", "/run/secrets/learner"]
    volumes:
      - ${RECALL_CONFIG:-../configs/distributed.toml}:/etc/recall/run.toml:ro
      - ${RECALL_RUNS:-../runs}:/runs
    stop_grace_period: 60s
    networks: [core]
    depends_on:
      router:
        condition: service_healthy

  evaluator:
    <<: *role
    secrets: [evaluator]
    command: ["evaluator", "/etc/recall/run.toml", "--run", "${RECALL_RUN:-r1}",
              "--connect", "tcp/router:7447", "--credentials", "/run/secrets/evaluator"]
    networks: [core]
    depends_on:
      router:
        condition: service_healthy

  env:
    <<: *role
    secrets: [env]
    command: ["env", "serve", "/etc/recall/run.toml", "--run", "${RECALL_RUN:-r1}",
              "--instances", "${RECALL_ENV_INSTANCES:-4}",
              "--connect", "tcp/edge-router:7447", "--credentials", "/run/secrets/env"]
    networks: [edge]
    depends_on:
      edge-router:
        condition: service_healthy

  actor:
    <<: *role
    secrets: [actor]
    command: ["actor", "/etc/recall/run.toml", "--run", "${RECALL_RUN:-r1}",
              "--connect", "tcp/edge-router:7447", "--credentials", "/run/secrets/actor"]
    networks: [edge]
    depends_on:
      edge-router:
        condition: service_healthy

secrets:
  users: {file: "${RECALL_SECRETS:-./secrets}/users.txt"}
  router: {file: "${RECALL_SECRETS:-./secrets}/router.cred"}
  replay: {file: "${RECALL_SECRETS:-./secrets}/replay.cred"}
  learner: {file: "${RECALL_SECRETS:-./secrets}/learner.cred"}
  evaluator: {file: "${RECALL_SECRETS:-./secrets}/evaluator.cred"}
  env: {file: "${RECALL_SECRETS:-./secrets}/env.cred"}
  actor: {file: "${RECALL_SECRETS:-./secrets}/actor.cred"}

networks:
  core: {}
  edge: {}
  wan: {}

volumes:
  replay-data: {}

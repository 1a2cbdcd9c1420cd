# Two hosts on one machine (docs/deploy.md, "More than one host"): the learner, the
# replay server and the evaluator sit on the network `core` behind the router `router`;
# actors and env servers sit on the network `edge` behind their own router `edge-router`.
# Only the two routers share a third network, `wan`, which stands for the link between
# two hosts: no role is on more than one network, and everything the roles say to each
# other crosses both routers.
#
#   bash deploy/build-image.sh
#   docker compose -f deploy/docker-compose.two-hosts.yml up --scale actor=2
#
# Variables as in docker-compose.yml.

x-role: &role
  image: ${RECALL_IMAGE:-recall:local}
  restart: on-failure
  volumes:
    - ${RECALL_CONFIG:-../configs/distributed.toml}:/etc/recall/run.toml:ro

x-router-health: &router-health
  test: ["CMD", "/usr/local/bin/recall", "health", "--role", "router", "--connect", "tcp/127.0.0.1:7447"]
  interval: 2s
  timeout: 5s
  retries: 30

services:
  router:
    image: ${RECALL_IMAGE:-recall:local}
    restart: on-failure
    command: ["router", "--listen", "tcp/0.0.0.0:7447", "--cfg", "scouting/multicast/enabled:false"]
    ports:
      - "127.0.0.1:${RECALL_PORT:-7447}:7447"
    networks: [core, wan]
    healthcheck: *router-health

  edge-router:
    image: ${RECALL_IMAGE:-recall:local}
    restart: on-failure
    command: ["router", "--listen", "tcp/0.0.0.0:7447", "--connect", "tcp/router:7447",
              "--cfg", "scouting/multicast/enabled:false"]
    networks: [edge, wan]
    depends_on:
      router:
        condition: service_healthy
    healthcheck: *router-health

  replay:
    <<: *role
    command: ["replay", "/etc/recall/run.toml", "--run", "${RECALL_RUN:-r1}", "--connect", "tcp/router:7447"]
    networks: [core]
    depends_on:
      router:
        condition: service_healthy

  learner:
    <<: *role
    command: ["learner", "/etc/recall/run.toml", "--run", "${RECALL_RUN:-r1}", "--connect", "tcp/router:7447",
              "--runs-dir", "/runs"]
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
    command: ["evaluator", "/etc/recall/run.toml", "--run", "${RECALL_RUN:-r1}", "--connect", "tcp/router:7447"]
    networks: [core]
    depends_on:
      router:
        condition: service_healthy

  env:
    <<: *role
    command: ["env", "serve", "/etc/recall/run.toml", "--run", "${RECALL_RUN:-r1}",
              "--connect", "tcp/edge-router:7447", "--instances", "${RECALL_ENV_INSTANCES:-4}"]
    networks: [edge]
    depends_on:
      edge-router:
        condition: service_healthy

  actor:
    <<: *role
    command: ["actor", "/etc/recall/run.toml", "--run", "${RECALL_RUN:-r1}", "--connect", "tcp/edge-router:7447"]
    networks: [edge]
    depends_on:
      edge-router:
        condition: service_healthy

networks:
  core: {}
  edge: {}
  wan: {}

# The whole loop in containers. The one-command way is docker/bench (it builds the
# image without any registry, prepares the report folder and works with Compose v1
# and v2): `docker/bench run scenarios/fig2_roll_north.toml`. This file by hand:
#
#   docker/bench image                       # or, with a registry: docker compose build
#   mkdir -p reports
#   SINSBENCH_USER=$(id -u):$(id -g) docker compose up --exit-code-from nav-client
#   docker compose down                      # removes the network (also after a failure)
#
# (`docker-compose` instead of `docker compose` with Compose v1.) Variables:
#   SCENARIO      file in the scenarios folder (default fig2_roll_north.toml, Fig. 2)
#   SCENARIOS     host folder of scenario files (default ./scenarios)
#   REPORTS       host folder of reports (default ./reports): each run writes
#                 <scenario stem>/<RUN_ID>/report.json and series.csv (-2, -3, ... if
#                 that folder holds a report already: none is overwritten). It must
#                 exist and be writable by the containers' user, or nav-client stops
#                 before the run and says so
#   SINSBENCH_USER  the containers' uid:gid (default 10001:10001, the image's user)
#   RUN_ID        separates runs on one network and names the report folder
#   SINSBENCH_DOCKERFILE  docker/Dockerfile (default: builds from source, pulls the
#                 rust and debian base images: needs a registry) or
#                 docker/Dockerfile.local (no pull: host-built binaries staged by
#                 docker/stage-rootfs.sh; docker/bench image does both steps)
#
# The services are Zenoh peers connected by service name over the compose network
# (multicast scouting does not cross into containers). For a router topology and for
# running each service on its own host, see docs/deployment.md.

x-bench: &bench
  image: sinsbench:${SINSBENCH_TAG:-latest}
  build:
    context: .
    dockerfile: ${SINSBENCH_DOCKERFILE:-docker/Dockerfile}
  user: "${SINSBENCH_USER:-10001:10001}"
  read_only: true
  cap_drop: [ALL]
  security_opt: ["no-new-privileges:true"]
  tmpfs: [/tmp]
  volumes:
    - ${SCENARIOS:-./scenarios}:/scenarios:ro
  environment:
    RUST_LOG: "${RUST_LOG:-warn}"
  stop_grace_period: 20s

services:
  nav-client:
    <<: *bench
    command:
      - nav-client
      - /scenarios/${SCENARIO:-fig2_roll_north.toml}
      - --listen=tcp/0.0.0.0:7447
      - --report-root=/reports
      - --run-id=${RUN_ID:-default}
    volumes:
      - ${SCENARIOS:-./scenarios}:/scenarios:ro
      - ${REPORTS:-./reports}:/reports

  imu-emu:
    <<: *bench
    depends_on: [nav-client]
    command:
      - imu-emu
      - /scenarios/${SCENARIO:-fig2_roll_north.toml}
      - --listen=tcp/0.0.0.0:7447
      - --connect=tcp/nav-client:7447
      - --run-id=${RUN_ID:-default}

  table-sim:
    <<: *bench
    depends_on: [nav-client, imu-emu]
    command:
      - table-sim
      - /scenarios/${SCENARIO:-fig2_roll_north.toml}
      - --listen=tcp/0.0.0.0:7447
      - --connect=tcp/nav-client:7447
      - --connect=tcp/imu-emu:7447
      - --run-id=${RUN_ID:-default}

# The whole loop in containers: `docker compose up --exit-code-from nav-client`
# (or `docker-compose ...` with Compose v1) runs a scenario and returns its verdict.
#
#   SCENARIO      file in the scenarios folder (default fig2_roll_north.toml, Fig. 2)
#   SCENARIOS     host folder of scenario files (default ./scenarios)
#   REPORTS       host folder for report.json and series.csv (default ./reports; it must
#                 be writable by uid 10001, or set SINSBENCH_USER to your uid:gid)
#   SINSBENCH_DOCKERFILE  docker/Dockerfile (default: builds from source, needs the
#                 rust and debian base images) or docker/Dockerfile.local (no pull:
#                 host-built binaries staged by docker/stage-rootfs.sh)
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
      - --report-dir=/reports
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

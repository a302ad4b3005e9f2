# Foreign navigators beside the loop, added on top of compose.yaml:
#   docker/bench foreign                        # builds both images, runs, prints verdicts
# or by hand (Compose v2; `docker-compose` with v1), after `docker/bench image --foreign`:
#   SCENARIO=foreign_algorithm_roll.toml SINSBENCH_USER=$(id -u):$(id -g) \
#     docker compose -f compose.yaml -f compose.foreign.yaml up --exit-code-from nav-eval
# The Python example navigator (examples/python/py_sins.py, algorithm "py-sins") and
# ours (nav-client --publish-solution, algorithm "sinsbench") navigate the same IMU
# stream; nav-eval scores both against the table's truth. Reports, in
# REPORTS/<scenario stem>/<RUN_ID>/: nav-client's own report.json, and
# nav-eval/<algorithm>/report.json for each algorithm. The scenario's [run] wait_for
# must name imu-emu, nav-eval, nav-client and py-sins (foreign_algorithm_roll.toml does).
#
# Five processes, one of them slow to start (Python), meet at a Zenoh router (our
# zenoh-router, plain TCP), each a client of it: a peer mesh whose links come up one by
# one while the run is already going failed 5 of 7 runs here (samples lost, or the
# Python navigator receiving nothing).

x-foreign: &foreign
  image: sinsbench:${SINSBENCH_TAG:-latest}
  user: "${SINSBENCH_USER:-10001:10001}"
  read_only: true
  cap_drop: [ALL]
  security_opt: ["no-new-privileges:true"]
  tmpfs: [/tmp]
  environment:
    RUST_LOG: "${RUST_LOG:-warn}"
  stop_grace_period: 20s

services:
  router:
    <<: *foreign
    command: [zenoh-router, --listen=tcp/0.0.0.0:7447]

  nav-eval:
    <<: *foreign
    depends_on: [router]
    command:
      - nav-eval
      - /scenarios/${SCENARIO:-foreign_algorithm_roll.toml}
      - --algorithm=py-sins
      - --algorithm=sinsbench
      - --mode=client
      - --connect=tcp/router:7447
      - --report-root=/reports
      - --run-id=${RUN_ID:-default}
    volumes:
      - ${SCENARIOS:-./scenarios}:/scenarios:ro
      - ${REPORTS:-./reports}:/reports

  py-sins:
    <<: *foreign
    image: sinsbench-python:${SINSBENCH_TAG:-latest}
    depends_on: [router]
    command:
      - python3
      - /opt/py-sins/py_sins.py
      - --mode=client
      - --connect=tcp/router:7447
      - --run-id=${RUN_ID:-default}
      - --algorithm=py-sins

  nav-client:
    depends_on: [router]
    command:
      - nav-client
      - /scenarios/${SCENARIO:-foreign_algorithm_roll.toml}
      - --mode=client
      - --connect=tcp/router:7447
      - --report-root=/reports
      - --run-id=${RUN_ID:-default}
      - --publish-solution

  imu-emu:
    depends_on: [router]
    command:
      - imu-emu
      - /scenarios/${SCENARIO:-foreign_algorithm_roll.toml}
      - --mode=client
      - --connect=tcp/router:7447
      - --run-id=${RUN_ID:-default}

  table-sim:
    depends_on: [router]
    command:
      - table-sim
      - /scenarios/${SCENARIO:-foreign_algorithm_roll.toml}
      - --mode=client
      - --connect=tcp/router:7447
      - --run-id=${RUN_ID:-default}

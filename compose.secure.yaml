# Secure topology, added on top of compose.yaml:
#   docker compose -f compose.yaml -f compose.secure.yaml up --exit-code-from nav-client
# A Zenoh router (a session in router mode) is the only listener: it serves QUIC (TLS
# 1.3), authenticates every process by user/password (HMAC challenge, inside TLS) and
# enforces an access-control list (Zenoh enforces ACLs at routers). The services are
# clients of the router, so every message crosses it. SECURE_CONFIG is a host folder
# holding the per-process Zenoh configs, the test certificate, its key and the password
# dictionary (see docs/deployment.md; the tests generate one, nothing is committed).

x-secure: &secure
  volumes:
    - ${SCENARIOS:-./scenarios}:/scenarios:ro
    - ${SECURE_CONFIG:?set SECURE_CONFIG to the folder of Zenoh configs}:/config:ro

services:
  router:
    image: sinsbench:${SINSBENCH_TAG:-latest}
    user: "${SINSBENCH_USER:-10001:10001}"
    read_only: true
    cap_drop: [ALL]
    security_opt: ["no-new-privileges:true"]
    volumes:
      - ${SECURE_CONFIG:?set SECURE_CONFIG to the folder of Zenoh configs}:/config:ro
    environment:
      RUST_LOG: "${RUST_LOG:-warn}"
    command: [zenoh-router, --zenoh-config=/config/router.json5]

  nav-client:
    depends_on: [router]
    command:
      - nav-client
      - /scenarios/${SCENARIO:-fig2_roll_north.toml}
      - --zenoh-config=/config/nav-client.json5
      - --report-root=/reports
      - --run-id=${RUN_ID:-default}
    volumes:
      - ${SCENARIOS:-./scenarios}:/scenarios:ro
      - ${REPORTS:-./reports}:/reports
      - ${SECURE_CONFIG:?set SECURE_CONFIG to the folder of Zenoh configs}:/config:ro

  imu-emu:
    <<: *secure
    depends_on: [router, nav-client]
    command:
      - imu-emu
      - /scenarios/${SCENARIO:-fig2_roll_north.toml}
      - --zenoh-config=/config/imu-emu.json5
      - --run-id=${RUN_ID:-default}

  table-sim:
    <<: *secure
    depends_on: [router, nav-client, imu-emu]
    command:
      - table-sim
      - /scenarios/${SCENARIO:-fig2_roll_north.toml}
      - --zenoh-config=/config/table-sim.json5
      - --run-id=${RUN_ID:-default}

# The bench image for machines with a container registry: builds the binaries from this
# checkout, then copies them into a small runtime image. `docker compose build` uses it
# by default. Runtime layout (shared with docker/Dockerfile.local, the no-pull path):
#   /usr/local/bin/{table-sim,imu-emu,nav-client,nav-eval,table-ctl,zenoh-router,zenoh-put,sinsbench-experiments}
#   /scenarios (the shipped scenarios; compose mounts ./scenarios over it)
#   /reports   (nav-client writes here; compose mounts a host folder)
#   user sinsbench, uid/gid 10001, no shell needed
FROM rust:1-bookworm AS build
WORKDIR /src
COPY . .
RUN cargo build --release --bins -p table-sim -p imu-emu -p nav-client -p nav-eval -p sinsbench-tools -p sinsbench-experiments \
 && mkdir /out \
 && for b in table-sim imu-emu nav-client nav-eval table-ctl zenoh-router zenoh-put sinsbench-experiments; do \
      objcopy --strip-debug target/release/$b /out/$b; done

FROM debian:bookworm-slim
RUN groupadd -g 10001 sinsbench && useradd -u 10001 -g 10001 -M -s /usr/sbin/nologin sinsbench \
 && mkdir /reports && chown 10001:10001 /reports
COPY --from=build /out/ /usr/local/bin/
COPY scenarios /scenarios
USER 10001:10001
WORKDIR /reports

"""A foreign navigation algorithm in the sinsbench loop: a simple strapdown INS in
Python that subscribes to the bench's IMU stream over Zenoh, integrates it, and
publishes its solution for the evaluator (nav-eval) to score. A template for plugging
in your own algorithm: replace `Strapdown.step`.

    python generate.py                       # bindings from proto/*.proto, once
    python py_sins.py --connect tcp/127.0.0.1:7447 --run-id default --algorithm py-sins

The protocol is in docs/protocol.md. In short, per run under {prefix}/{run_id}/:
  table/plan     TablePlan  (start_truth: the state at plan time 0 to align to)
  imu/batch      ImuBatch   (increments over [t_{k-1}, t_k] stamped t_k = k / rate)
  eor/imu-emu    EndOfRun   (last_sample_index)
  nav/{alg}/solution  NavSolution, one per IMU sample, published here
  nav/{alg}/eor       EndOfRun after the last solution
  alive/{alg}         liveliness token, raised once subscribed (the table waits for it)

The algorithm, deliberately simpler than nav-client's (docs/protocol.md lists the
differences): ENU local level on WGS-84, attitude by the rotation-vector quaternion
update with the navigation-frame rotation (Earth rate + transport rate), no coning
correction; velocity with the first-order rotation compensation dtheta x dv / 2, no
sculling; vertical channel held at the start height (a bench), so gravity is not
needed; Euler position. Rates (form = rates) are turned into increments
by the trapezoidal rule.
"""
import argparse
import json
import math
import os
import pathlib
import queue
import sys
import time

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE / "gen"))

import zenoh  # noqa: E402

try:
    from sinsbench.v1 import control_pb2, imu_pb2, nav_pb2, table_pb2  # noqa: E402
except ImportError:
    sys.exit("py_sins.py: no bindings in gen/: run `python generate.py` first")

# WGS-84
A_M = 6378137.0
F = 1.0 / 298.257223563
E2 = F * (2.0 - F)
OMEGA_IE = 7.292115e-5  # rad/s


def radii(lat):
    s2 = math.sin(lat) ** 2
    w = math.sqrt(1.0 - E2 * s2)
    r_n = A_M * (1.0 - E2) / w**3  # meridian
    r_e = A_M / w  # prime vertical
    return r_n, r_e


# Quaternions (w, x, y, z), Hamilton, nav_from_body: v_enu = q v_body q*.
def qmul(a, b):
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


def qrotvec(v):
    th = math.sqrt(v[0] ** 2 + v[1] ** 2 + v[2] ** 2)
    if th < 1e-12:
        return (1.0, 0.5 * v[0], 0.5 * v[1], 0.5 * v[2])
    s = math.sin(0.5 * th) / th
    return (math.cos(0.5 * th), s * v[0], s * v[1], s * v[2])


def qrot(q, v):
    w, x, y, z = q
    # v + 2 w (u x v) + 2 u x (u x v), u = (x, y, z)
    cx = y * v[2] - z * v[1]
    cy = z * v[0] - x * v[2]
    cz = x * v[1] - y * v[0]
    return (
        v[0] + 2.0 * (w * cx + y * cz - z * cy),
        v[1] + 2.0 * (w * cy + z * cx - x * cz),
        v[2] + 2.0 * (w * cz + x * cy - y * cx),
    )


def cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def qnormalize(q):
    n = math.sqrt(sum(c * c for c in q))
    return tuple(c / n for c in q)


class Strapdown:
    """The navigation state and its update by one increment pair."""

    def __init__(self, lat, lon, h, vel, q):
        self.lat, self.lon, self.h = lat, lon, h
        self.h0 = h
        self.v = list(vel)
        self.v[2] = 0.0
        self.q = q

    def step(self, dth, dv, dt):
        r_n, r_e = radii(self.lat)
        ve, vn, _ = self.v
        w_ie = (0.0, OMEGA_IE * math.cos(self.lat), OMEGA_IE * math.sin(self.lat))
        w_en = (-vn / (r_n + self.h), ve / (r_e + self.h), ve * math.tan(self.lat) / (r_e + self.h))
        w_in = tuple(a + b for a, b in zip(w_ie, w_en))
        # Velocity: body increment with the first-order rotation compensation, into ENU
        # with the attitude at the start of the interval, less Coriolis. The vertical
        # channel is held, so gravity (which acts on it alone) is not needed.
        comp = cross(dth, dv)
        dv_b = tuple(dv[i] + 0.5 * comp[i] for i in range(3))
        dv_n = qrot(self.q, dv_b)
        cor = cross(tuple(2.0 * a + b for a, b in zip(w_ie, w_en)), self.v)
        self.v[0] += dv_n[0] - cor[0] * dt
        self.v[1] += dv_n[1] - cor[1] * dt
        self.v[2] = 0.0  # held vertical channel (a bench at a known height)
        # Attitude: body rotation on the right, navigation-frame rotation on the left.
        self.q = qnormalize(qmul(qmul(qrotvec(tuple(-w * dt for w in w_in)), self.q), qrotvec(dth)))
        # Position (Euler), height held.
        self.lat += self.v[1] / (r_n + self.h) * dt
        self.lon += self.v[0] / ((r_e + self.h) * math.cos(self.lat)) * dt
        self.h = self.h0


def zenoh_config(args):
    conf = zenoh.Config()
    if args.zenoh_config:
        conf = zenoh.Config.from_file(args.zenoh_config)
    else:
        conf.insert_json5("mode", json.dumps(args.mode))
        # As the bench's own sessions: peers find each other through explicit
        # endpoints only (no multicast, no gossip).
        conf.insert_json5("scouting/multicast/enabled", "false")
        conf.insert_json5("scouting/gossip/enabled", "false")
        # As the bench's sessions: wait up to 60 s for a slow peer's queue before the
        # link is closed (Zenoh's default, 5 s, loses the stream of a slow consumer).
        conf.insert_json5(
            "transport/link/tx/queue/congestion_control/block/wait_before_close", "60000000"
        )
    if args.connect:
        conf.insert_json5("connect/endpoints", json.dumps(args.connect))
    if args.listen:
        conf.insert_json5("listen/endpoints", json.dumps(args.listen))
    return conf


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--connect", action="append", default=[], help="Zenoh endpoint (repeatable)")
    ap.add_argument("--listen", action="append", default=[], help="Zenoh endpoint (repeatable)")
    ap.add_argument("--zenoh-config", help="full Zenoh config file (JSON5)")
    ap.add_argument("--mode", default="peer", choices=["peer", "client"])
    ap.add_argument("--prefix", default="sinsbench")
    ap.add_argument("--run-id", default="default")
    ap.add_argument("--algorithm", default="py-sins")
    ap.add_argument("--timeout-s", type=float, default=60.0, help="give up after this long without data")
    ap.add_argument(
        "--ros2-odometry",
        metavar="TOPIC",
        help="also publish the solution as ROS 2 nav_msgs/msg/Odometry on TOPIC, as rmw_zenoh "
        "does (ros2_odometry.py; needs `rosbags`), for nav-eval --ros2-odometry TOPIC",
    )
    ap.add_argument("--ros2-domain-id", type=int, default=int(os.environ.get("ROS_DOMAIN_ID") or 0))
    args = ap.parse_args()
    if not args.algorithm or any(c in args.algorithm for c in "/*$?# "):
        sys.exit(f"py_sins.py: --algorithm {args.algorithm!r}: must be non-empty without '/', '*', '$', '?', '#' or spaces")

    base = f"{args.prefix}/{args.run_id}"
    session = zenoh.open(zenoh_config(args))
    # One bounded inbox for every stream keeps their order and, once full, blocks
    # Zenoh's receive thread: back-pressure towards the publishers, nothing dropped.
    inbox = queue.Queue(maxsize=4096)

    def on(kind):
        return lambda sample: inbox.put((kind, sample.payload.to_bytes()))

    subs = [
        session.declare_subscriber(f"{base}/table/plan", on("plan")),
        session.declare_subscriber(f"{base}/imu/batch", on("batch")),
        session.declare_subscriber(f"{base}/eor/imu-emu", on("eor")),
    ]
    sol_pub = session.declare_publisher(
        f"{base}/nav/{args.algorithm}/solution", congestion_control=zenoh.CongestionControl.BLOCK
    )
    token = session.liveliness().declare_token(f"{base}/alive/{args.algorithm}")
    print(f"py_sins.py: {args.algorithm} waiting on {base}", file=sys.stderr)

    odom = None  # the ROS 2 Odometry publisher, once the plan gives the site and clock
    nav = None
    pending = []  # batches that came before the plan
    expected_seq = 0
    next_index = 1
    last_rates = None
    last_index = None
    published = 0
    lost = 0
    rc = 0
    started = time.monotonic()
    try:
        while True:
            try:
                kind, payload = inbox.get(timeout=args.timeout_s)
            except queue.Empty:
                print(f"py_sins.py: nothing for {args.timeout_s} s, giving up", file=sys.stderr)
                rc = 1
                break
            if kind == "plan":
                plan = table_pb2.TablePlan.FromString(payload)
                st = plan.start_truth
                if nav is None and st.HasField("position"):
                    q = st.nav_from_body
                    nav = Strapdown(
                        st.position.latitude_rad,
                        st.position.longitude_rad,
                        st.position.height_m,
                        (st.vel_enu_mps.x, st.vel_enu_mps.y, st.vel_enu_mps.z),
                        (q.w, q.x, q.y, q.z),
                    )
                if args.ros2_odometry and odom is None:
                    from ros2_odometry import OdometryPublisher

                    site = plan.setup.site
                    realtime = plan.pacing == table_pb2.PACING_REALTIME
                    odom = OdometryPublisher(
                        session,
                        args.ros2_domain_id,
                        args.ros2_odometry,
                        "py_sins",
                        (site.latitude_rad, site.longitude_rad, site.height_m),
                        plan.start_unix_ns if realtime else 0,
                    )
                work, pending = pending, []
            elif kind == "batch":
                work = [payload]
            else:
                eor = control_pb2.EndOfRun.FromString(payload)
                last_index = eor.last_sample_index
                work = []
            if nav is None:
                pending.extend(work)
                continue
            for raw in work:
                b = imu_pb2.ImuBatch.FromString(raw)
                if b.seq != expected_seq:
                    print(f"py_sins.py: batch {b.seq} after {expected_seq - 1}", file=sys.stderr)
                    lost += max(0, b.seq - expected_seq)
                expected_seq = b.seq + 1
                dt = 1.0 / b.sample_rate_hz
                rates = b.form == imu_pb2.IMU_FORM_RATES
                out = []
                for j in range(b.count):
                    k = b.first_index + j
                    if k < next_index:
                        continue
                    next_index = k + 1
                    if rates:
                        w = tuple(b.omega_body_rad_s[3 * j : 3 * j + 3])
                        f = tuple(b.f_body_mps2[3 * j : 3 * j + 3])
                        if last_rates is not None:
                            w0, f0 = last_rates
                            nav.step(
                                tuple(0.5 * (a + c) * dt for a, c in zip(w0, w)),
                                tuple(0.5 * (a + c) * dt for a, c in zip(f0, f)),
                                dt,
                            )
                        last_rates = (w, f)
                    else:
                        nav.step(
                            tuple(b.dtheta_body_rad[3 * j : 3 * j + 3]),
                            tuple(b.dv_body_mps[3 * j : 3 * j + 3]),
                            dt,
                        )
                    out.append(
                        nav_pb2.NavSolution(
                            algorithm=args.algorithm,
                            sample_index=k,
                            t_ns=(k * 1_000_000_000 + b.sample_rate_hz // 2) // b.sample_rate_hz,
                        )
                    )
                    s = out[-1]
                    s.position.latitude_rad = nav.lat
                    s.position.longitude_rad = nav.lon
                    s.position.height_m = nav.h
                    s.vel_enu_mps.x, s.vel_enu_mps.y, s.vel_enu_mps.z = nav.v
                    s.nav_from_body.w, s.nav_from_body.x, s.nav_from_body.y, s.nav_from_body.z = nav.q
                for s in out:
                    sol_pub.put(s.SerializeToString())
                    if odom is not None:
                        p, v, q = s.position, s.vel_enu_mps, s.nav_from_body
                        odom.publish(
                            s.t_ns,
                            p.latitude_rad,
                            p.longitude_rad,
                            p.height_m,
                            (v.x, v.y, v.z),
                            (q.w, q.x, q.y, q.z),
                        )
                published += len(out)
            if last_index is not None and next_index > last_index:
                break
        end = control_pb2.EndOfRun(process=args.algorithm, last_sample_index=next_index - 1)
        session.put(
            f"{base}/nav/{args.algorithm}/eor",
            end.SerializeToString(),
            congestion_control=zenoh.CongestionControl.BLOCK,
        )
        # Stay until the solutions' consumers (nav-eval) have them all and leave: a
        # session closed at once can drop what is still queued for them.
        deadline = time.monotonic() + args.timeout_s
        while (sol_pub.matching_status.matching or (odom and odom.matching())) and time.monotonic() < deadline:
            time.sleep(0.01)
        print(
            f"py_sins.py: {published} solutions published in {time.monotonic() - started:.1f} s"
            f" (last sample {next_index - 1}, {lost} batches lost)",
            file=sys.stderr,
        )
    except KeyboardInterrupt:
        rc = 130
    finally:
        if odom is not None:
            odom.close()
        token.undeclare()
        for s in subs:
            s.undeclare()
        session.close()
    return rc


if __name__ == "__main__":
    sys.exit(main())

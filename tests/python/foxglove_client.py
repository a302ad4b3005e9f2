"""An independent client of the Foxglove WebSocket protocol, for the live view's test.

Written from the protocol's specification (foxglove/ws-protocol, docs/spec.md), not
from the server's code: it offers the subprotocols, reads the JSON control messages
(`serverInfo`, `advertise`, `status`), subscribes to every advertised channel, and
decodes the binary `Message Data` frames (opcode 0x01, u32 subscription id, u64 log
time in ns, little-endian, then the payload) with the schema each channel advertised
(a protobuf FileDescriptorSet, base64), through the protobuf runtime's own descriptor
pool. It stops once every navigator named by --until has sent its report on
/nav/report and the view's own status says it finished, then prints one JSON object:

  {"channels": {topic: schemaName}, "counts": {topic: n},
   "reports": {algorithm: {field: value}}, "last": {topic: {field: value}},
   "tf_children": [...], "view_status": {...}}

Usage: foxglove_client.py --url ws://127.0.0.1:PORT --until sinsbench [--timeout-s 60]
"""

import argparse
import asyncio
import base64
import json
import struct
import sys

import websockets
from google.protobuf import descriptor_pb2, descriptor_pool, json_format, message_factory

# Subprotocols, newest first: the SDK's names and the original ws-protocol's.
SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]
OP_MESSAGE_DATA = 0x01


def message_class(schema_name, schema_b64):
    """A protobuf message class for `schema_name` from a base64 FileDescriptorSet."""
    fds = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(schema_b64))
    pool = descriptor_pool.DescriptorPool()
    for f in fds.file:
        pool.Add(f)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(schema_name))


async def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--url", required=True)
    ap.add_argument("--until", action="append", default=[])
    ap.add_argument("--timeout-s", type=float, default=60.0)
    args = ap.parse_args()

    channels = {}  # channel id -> (topic, schemaName, class)
    subs = {}  # subscription id -> channel id
    counts = {}
    last = {}
    reports = {}
    tf_children = set()
    view_status = None
    next_sub = 1
    async with websockets.connect(
        args.url, subprotocols=SUBPROTOCOLS, max_size=64 * 1024 * 1024
    ) as ws:
        loop = asyncio.get_running_loop()
        deadline = loop.time() + args.timeout_s
        while True:
            remaining = deadline - loop.time()
            if remaining <= 0:
                raise SystemExit(
                    f"timeout: reports {sorted(reports)}, view status {view_status}"
                )
            frame = await asyncio.wait_for(ws.recv(), remaining)
            if isinstance(frame, str):
                msg = json.loads(frame)
                op = msg.get("op")
                if op == "advertise":
                    new = []
                    for ch in msg["channels"]:
                        if ch["encoding"] != "protobuf":
                            raise SystemExit(f"unexpected encoding {ch}")
                        cls = message_class(ch["schemaName"], ch["schema"])
                        channels[ch["id"]] = (ch["topic"], ch["schemaName"], cls)
                        subs[next_sub] = ch["id"]
                        new.append({"id": next_sub, "channelId": ch["id"]})
                        next_sub += 1
                    if new:
                        await ws.send(json.dumps({"op": "subscribe", "subscriptions": new}))
                elif op == "status" and msg.get("level", 0) >= 2:
                    raise SystemExit(f"server error: {msg}")
                continue
            if frame[0] != OP_MESSAGE_DATA:
                continue
            sub_id, log_time = struct.unpack_from("<IQ", frame, 1)
            topic, schema, cls = channels[subs[sub_id]]
            m = cls.FromString(frame[13:])
            d = json_format.MessageToDict(
                m, preserving_proto_field_name=True, always_print_fields_with_no_presence=True
            )
            counts[topic] = counts.get(topic, 0) + 1
            last[topic] = d
            if topic == "/tf":
                for t in d.get("transforms", []):
                    tf_children.add((t["parent_frame_id"], t["child_frame_id"]))
            elif topic == "/nav/report":
                reports[d["algorithm"]] = d
            elif topic == "/run/status" and d.get("process") == "live-view":
                view_status = d
            if (
                all(a in reports for a in args.until)
                and view_status is not None
                and view_status.get("state") == "RUN_STATE_FINISHED"
            ):
                break
    print(
        json.dumps(
            {
                "channels": {t: s for (t, s, _) in channels.values()},
                "counts": counts,
                "reports": reports,
                "last": last,
                "tf_children": sorted(tf_children),
                "view_status": view_status,
            }
        )
    )


if __name__ == "__main__":
    asyncio.run(main())
    sys.exit(0)

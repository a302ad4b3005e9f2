"""Reads a sinsbench recording (MCAP) with the standard Python tools, decoding every
message with the protobuf schema embedded in the file (no bindings of ours needed):
what Foxglove and other MCAP tools see.

    python read_mcap.py run.mcap            # prints a count per topic and a few fields
"""
import collections
import sys

from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory


def main() -> int:
    if len(sys.argv) != 2:
        print(__doc__, file=sys.stderr)
        return 2
    counts = collections.Counter()
    types = {}
    last_sample = None
    with open(sys.argv[1], "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            counts[channel.topic] += 1
            types[channel.topic] = schema.name
            if channel.topic == "imu/batch":
                last_sample = decoded.first_index + decoded.count - 1
    for topic in sorted(counts):
        print(f"{topic}: {counts[topic]} x {types[topic]}")
    print(f"last IMU sample: {last_sample}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Reads a tonus recording with the official `mcap` reader and prints what a
test checks, as one JSON object: per channel the schema, encodings, message
count, MCAP sequence and JSON `seq` gaps, and a few values; the events; the
metadata records.

    read_mcap.py FILE.mcap
"""

import pins

pins.require("mcap", "zstandard", "lz4")

import json
import sys

from mcap.reader import make_reader


def main(path):
    channels = {}
    events = []
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            body = json.loads(message.data)
            c = channels.setdefault(
                channel.topic,
                {
                    "schema": schema.name,
                    "schema_encoding": schema.encoding,
                    "message_encoding": channel.message_encoding,
                    "schema_is_json": bool(json.loads(schema.data)),
                    "count": 0,
                    "seq_gaps": 0,
                    "sequence_mismatches": 0,
                    "first_seq": None,
                    "last_seq": None,
                    "log_time_mismatches": 0,
                    "values": {},
                    # What the schema declares and what the first message
                    # carries: a test checks they are the same fields.
                    "schema_properties": sorted(json.loads(schema.data).get("properties", {})),
                    "message_keys": sorted(body),
                },
            )
            seq = body["seq"]
            if c["last_seq"] is not None and seq > c["last_seq"] + 1:
                c["seq_gaps"] += seq - c["last_seq"] - 1
            if message.sequence != (seq & 0xFFFFFFFF):
                c["sequence_mismatches"] += 1
            if abs(message.log_time - round(body["time_s"] * 1e9)) > 1000:
                c["log_time_mismatches"] += 1
            if c["first_seq"] is None:
                c["first_seq"] = seq
            c["last_seq"] = seq
            c["count"] += 1
            if channel.topic == "/state":
                v = c["values"]
                p = body["position"][0]
                v["position_min"] = min(v.get("position_min", p), p)
                v["position_max"] = max(v.get("position_max", p), p)
            elif channel.topic == "/command":
                # seq of the state → desired torque, to compare with the trace.
                c["values"].setdefault("desired_by_state", {})[str(body["state_seq"])] = body[
                    "desired_effort"
                ][0]
            elif channel.topic == "/events":
                events.append(body)
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    out = {
        "channels": channels,
        "events": events,
        "metadata": metadata,
        "statistics_message_count": summary.statistics.message_count if summary else None,
    }
    print(json.dumps(out))


if __name__ == "__main__":
    main(sys.argv[1])

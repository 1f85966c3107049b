#!/usr/bin/env python3
"""Reads a facepilot session recording with the independent MCAP reader (PyPI `mcap`, not our
code) and checks what Foxglove needs: every channel there with its JSON schema, every message
JSON that parses, the images decodable PNG or JPEG, one image per frame record, frame numbers in
order. Prints one line per channel; exits 1 on the first thing wrong.

    python3 scripts/check_mcap.py session.mcap [--frames N] [--require TOPIC,...]
"""
import argparse
import base64
import json
import sys

from mcap.reader import make_reader

CHANNELS = ["/camera", "/camera/frame", "/camera/annotations", "/face", "/recognizer/probabilities",
            "/events", "/commands", "/acks", "/robot/state"]


def fail(msg):
    print(f"check_mcap: {msg}", file=sys.stderr)
    sys.exit(1)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("file")
    ap.add_argument("--frames", type=int, help="the frame count the file must hold")
    ap.add_argument("--require", default="", help="topics that must have messages, comma-separated")
    a = ap.parse_args()
    with open(a.file, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        if summary is None:
            fail("no summary section (a file cut short?)")
        channels = {c.topic: c for c in summary.channels.values()}
        for t in CHANNELS:
            if t not in channels:
                fail(f"channel {t} missing")
            c = channels[t]
            schema = summary.schemas.get(c.schema_id)
            if c.message_encoding != "json" or schema is None or schema.encoding != "jsonschema":
                fail(f"{t}: not JSON with a JSON schema")
            json.loads(schema.data)
        counts = {t: 0 for t in channels}
        frames, last_index, last_time = 0, -1, 0
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            body = json.loads(message.data)
            counts[channel.topic] += 1
            if channel.topic == "/camera/frame":
                if body["index"] <= last_index:
                    fail(f"frame {body['index']} after {last_index}")
                last_index = body["index"]
            if channel.topic == "/camera":
                frames += 1
                data = base64.b64decode(body["data"])
                magic = {"png": b"\x89PNG", "jpeg": b"\xff\xd8"}.get(body["format"])
                if magic is None or not data.startswith(magic):
                    fail(f"image {frames}: not {body['format']}")
                t = body["timestamp"]["sec"] * 10**9 + body["timestamp"]["nsec"]
                if t < last_time:
                    fail(f"image {frames}: its time goes back")
                last_time = t
        stats = summary.statistics
        if stats is not None and stats.message_count != sum(counts.values()):
            fail(f"statistics say {stats.message_count} messages, read {sum(counts.values())}")
    if counts["/camera/frame"] != frames:
        fail(f"{frames} images for {counts['/camera/frame']} frame records")
    if a.frames is not None and frames != a.frames:
        fail(f"{frames} frames, expected {a.frames}")
    for t in filter(None, a.require.split(",")):
        if counts.get(t, 0) == 0:
            fail(f"no message on {t}")
    for t in sorted(counts):
        print(f"{t:28} {counts[t]:7} messages  ({summary.schemas[channels[t].schema_id].name})")
    print(f"ok: {frames} frames")


if __name__ == "__main__":
    main()

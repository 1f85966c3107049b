#!/usr/bin/env python3
"""An independent ROS 2 peer for facepilot's Zenoh topics: eclipse-zenoh (PyPI) joins the
network as any node would, and rosbags' ROS 2 Jazzy type store (PyPI) reads every sample as
ROS 2 does. Not our code on either side.

Two modes:

  listen (rmw_zenoh keys): be the router (--listen) or a peer (--connect) for --seconds, and
  check every sample: the key's type name and RIHS01 hash against rosbags' own, the CDR payload
  decoded and re-encoded byte for byte, rmw_zenoh's 33-byte attachment with rising sequence
  numbers, the liveliness tokens `ros2 node list` reads; then that each gesture event's command
  gave the twist it should (FWD 0.3 m/s, IS the next level, LT +1 rad/s, …), and the Zenoh hop
  (publisher's source time -> received here) as p50/p99.

    python3 scripts/check_ros2.py --listen tcp/127.0.0.1:7447 --seconds 12 \\
        --require /r0/cmd_vel,/r0/odom,/tf --moving /r0

  drive (zenoh-bridge-ros2dds keys): publish ARM and a Twist to NS, as a DDS robot's bridge
  would carry it, and check that NS/odom moves.

    python3 scripts/check_ros2.py --connect tcp/127.0.0.1:7447 --drive r0

Prints a JSON summary; exits 1 on any malformed sample, wrong twist or missing topic.
"""
import argparse
import json
import struct
import sys
import threading
import time

import zenoh
from rosbags.typesys import Stores, get_typestore

STORE = get_typestore(Stores.ROS2_JAZZY)
SPEEDS = [0.3, 0.6, 1.0]


def type_name(dds):
    """geometry_msgs::msg::dds_::Twist_ -> geometry_msgs/msg/Twist"""
    parts = dds.split("::")
    if len(parts) < 2 or parts[-2] != "dds_" or not parts[-1].endswith("_"):
        raise ValueError(f"not a DDS type name: {dds}")
    return "/".join(parts[:-2] + [parts[-1][:-1]])


def open_session(a, mode):
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(mode))
    conf.insert_json5("scouting/multicast/enabled", "false")
    if a.listen:
        conf.insert_json5("listen/endpoints", json.dumps([a.listen]))
    if a.connect:
        conf.insert_json5("connect/endpoints", json.dumps([a.connect]))
    return zenoh.open(conf)


def percentile(xs, q):
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(q * len(xs)))] if xs else None


def check_twists(events):
    """Each gesture event's command against the first twist published after it (by source time)."""
    problems, level, drive = [], 0, 0.0
    checked = 0
    events.sort(key=lambda e: e[0])
    for i, (t, kind, value) in enumerate(events):
        if kind != "gesture":
            continue
        cmd = value
        want = None
        if cmd == "FWD":
            drive = 1.0
            want = ("linear", SPEEDS[level])
        elif cmd == "BWD":
            drive = -1.0
            want = ("linear", -SPEEDS[level])
        elif cmd == "IS":
            level = (level + 1) % 3
            want = ("linear", drive * SPEEDS[level]) if drive else None
        elif cmd in ("LT", "RT"):
            want = ("angular", 1.0 if cmd == "LT" else -1.0)
        elif cmd in ("STOP", "DIS"):
            drive = 0.0
            want = ("linear", 0.0)
        if want is None:
            continue
        nxt = next((e for e in events[i + 1:] if e[1] == "twist" and e[0] - t < 1e9), None)
        if nxt is None:
            problems.append(f"{cmd}: no twist within 1 s")
            continue
        lin, ang = nxt[2]
        got = lin if want[0] == "linear" else ang
        if abs(got - want[1]) > 1e-6:
            problems.append(f"{cmd}: twist {want[0]} {got}, expected {want[1]}")
        checked += 1
    return checked, problems


def listen(a):
    session = open_session(a, "router" if a.listen else "peer")
    lock = threading.Lock()
    topics, errors, last_seq, odom_x, events, hop_ms = {}, [], {}, {}, [], []

    def on_sample(sample):
        key = str(sample.key_expr)
        received_ns = time.time_ns()
        try:
            head, dds, rihs = key.rsplit("/", 2)
            topic = "/" + head.split("/", 1)[1]
            name = type_name(dds)
            want = STORE.hash_rihs01(name)
            if rihs != want:
                raise ValueError(f"type hash {rihs}, ROS 2 Jazzy's is {want}")
            payload = bytes(sample.payload.to_bytes())
            msg = STORE.deserialize_cdr(payload, name)
            if STORE.serialize_cdr(msg, name) != payload:
                raise ValueError("the payload is not what ROS 2 writes for its own value")
            if sample.attachment is None:
                raise ValueError("no rmw_zenoh attachment")
            att = bytes(sample.attachment.to_bytes())
            if len(att) != 33 or att[16] != 16:
                raise ValueError(f"attachment of {len(att)} bytes: {att.hex()}")
            seq, source_ns = struct.unpack("<qq", att[:16])
            gid = att[17:]
            with lock:
                prev = last_seq.get((key, gid))
                if prev is not None and seq <= prev:
                    raise ValueError(f"sequence number {seq} after {prev}")
                last_seq[(key, gid)] = seq
                t = topics.setdefault(topic, {"type": name, "samples": 0})
                t["samples"] += 1
                if name == "nav_msgs/msg/Odometry":
                    odom_x.setdefault(topic, []).append(msg.pose.pose.position.x)
                if topic.endswith("/facepilot/gesture"):
                    g = json.loads(msg.data)
                    events.append((source_ns, "gesture", g["command"]))
                    t.setdefault("seen", []).append(f'{g["gesture"]} -> {g["command"]}')
                elif name == "std_msgs/msg/String" and topic.endswith("/facepilot/command"):
                    t.setdefault("seen", []).append(msg.data)
                if name in ("geometry_msgs/msg/Twist", "geometry_msgs/msg/TwistStamped"):
                    tw = msg.twist if name.endswith("Stamped") else msg
                    events.append((source_ns, "twist", (tw.linear.x, tw.angular.z)))
                    hop_ms.append((received_ns - source_ns) / 1e6)
                    t.setdefault("twists", set()).add((round(tw.linear.x, 3), round(tw.angular.z, 3)))
        except Exception as e:  # noqa: BLE001 - every failure is reported
            with lock:
                errors.append(f"{key}: {e}")

    sub = session.declare_subscriber(f"{a.domain}/**", on_sample)
    time.sleep(a.seconds)
    tokens = [str(r.ok.key_expr) for r in session.liveliness().get("@ros2_lv/**") if r.ok is not None]
    sub.undeclare()
    session.close()

    summary = {"topics": {}, "tokens": len(tokens)}
    for k, v in sorted(topics.items()):
        v = dict(v)
        if "twists" in v:
            v["twists"] = [f"linear.x {x}, angular.z {z}" for x, z in sorted(v["twists"])]
        summary["topics"][k] = v
    missing = [t for t in a.require.split(",") if t and t not in summary["topics"]]
    kinds = {t.split("/")[5] for t in tokens if len(t.split("/")) > 5}
    missing += [f"a liveliness token of kind {k}" for k in ("NN", "MP", "MS") if k not in kinds]
    for t in tokens:
        parts = t.split("/")
        if len(parts) > 11 and parts[5] in ("MP", "MS") and parts[11] != STORE.hash_rihs01(type_name(parts[10])):
            errors.append(f"token {t}: not Jazzy's type hash")
    checked, problems = check_twists(events)
    summary["gestures_checked_against_twists"] = checked
    errors += problems
    if hop_ms:
        summary["zenoh_hop_ms"] = {"p50": round(percentile(hop_ms, 0.5), 3), "p99": round(percentile(hop_ms, 0.99), 3), "n": len(hop_ms)}
    if a.moving:
        xs = odom_x.get(a.moving.rstrip("/") + "/odom", [])
        summary["moved_m"] = round(max(xs) - min(xs), 3) if xs else 0.0
        if summary["moved_m"] < 0.1:
            missing.append(f"motion on {a.moving}/odom")
    summary["errors"] = errors[:20]
    summary["missing"] = missing
    print(json.dumps(summary, indent=1))
    return 1 if errors or missing else 0


def drive(a):
    """Bridge keys: plain topic names, CDR with its header, no attachment."""
    session = open_session(a, "peer")
    ns = a.drive.strip("/")
    xs = []
    sub = session.declare_subscriber(
        f"{ns}/odom",
        lambda s: xs.append(STORE.deserialize_cdr(bytes(s.payload.to_bytes()), "nav_msgs/msg/Odometry").pose.pose.position.x),
    )
    String = STORE.types["std_msgs/msg/String"]
    Twist = STORE.types["geometry_msgs/msg/Twist"]
    Vector3 = STORE.types["geometry_msgs/msg/Vector3"]
    arm = bytes(STORE.serialize_cdr(String(data="ARM"), "std_msgs/msg/String"))
    go = bytes(STORE.serialize_cdr(Twist(linear=Vector3(x=0.5, y=0.0, z=0.0), angular=Vector3(x=0.0, y=0.0, z=0.0)), "geometry_msgs/msg/Twist"))
    try:
        time.sleep(1.0)
        session.put(f"{ns}/facepilot/command", arm)
        time.sleep(0.3)
        start = len(xs)
        for _ in range(int(a.seconds * 10)):
            session.put(f"{ns}/cmd_vel", go)
            time.sleep(0.1)
    finally:
        sub.undeclare()
        session.close()
    moved = round(max(xs[start:]) - min(xs[start:]), 3) if len(xs) > start else 0.0
    summary = {"odom_samples": len(xs), "moved_m": moved, "published": f"ARM, then Twist linear.x 0.5 on {ns}/cmd_vel for {a.seconds} s"}
    print(json.dumps(summary, indent=1))
    return 0 if moved > 0.3 else 1


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--listen", help="be the router, listening here (tcp/HOST:PORT)")
    ap.add_argument("--connect", help="join as a peer through this endpoint")
    ap.add_argument("--domain", type=int, default=0)
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--require", default="", help="comma-separated topics that must carry samples")
    ap.add_argument("--moving", default="", help="a namespace whose odom must show motion")
    ap.add_argument("--drive", help="bridge keys: drive this namespace and watch its odom")
    a = ap.parse_args()
    if not (a.listen or a.connect):
        ap.error("give --listen ENDPOINT or --connect ENDPOINT")
    sys.exit(drive(a) if a.drive else listen(a))


if __name__ == "__main__":
    main()

"""An outside zenoh client for the security tests, run inside a namespace: opens a plain
zenoh session (client mode, optionally TLS with or without a client certificate), then
subscribes or publishes, and prints one JSON line with what happened.

    python zprobe.py --connect tls/10.77.0.1:7447 --ca ca.pem --cert viewer.pem --key viewer.key \\
        sub 'atlas/g/sensor/odom' --seconds 2
    python zprobe.py --connect ... put atlas/g/driver/cmd_vel --type operators.msgs:Twist --json '{"v": 7.7}'
"""
from __future__ import annotations

import argparse
import json
import sys
import threading
import time

import zenoh


def open_client(args: argparse.Namespace) -> zenoh.Session:
    c = zenoh.Config()
    c.insert_json5("mode", '"client"')
    c.insert_json5("connect/endpoints", json.dumps(args.connect))
    c.insert_json5("scouting/multicast/enabled", "false")
    c.insert_json5("connect/timeout_ms", json.dumps(int(args.timeout * 1000)))
    c.insert_json5("connect/exit_on_failure", "true")
    if args.ca:
        c.insert_json5("transport/link/tls/root_ca_certificate", json.dumps(args.ca))
    if args.cert:
        c.insert_json5("transport/link/tls/connect_certificate", json.dumps(args.cert))
        c.insert_json5("transport/link/tls/connect_private_key", json.dumps(args.key))
        c.insert_json5("transport/link/tls/enable_mtls", "true")  # else zenoh sends no client certificate
    return zenoh.open(c)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--connect", action="append", required=True)
    ap.add_argument("--ca")
    ap.add_argument("--cert")
    ap.add_argument("--key")
    ap.add_argument("--timeout", type=float, default=3.0)
    ap.add_argument("--log", help="zenoh log level to stderr (debug, info, ...)")
    sub = ap.add_subparsers(dest="cmd", required=True)
    s = sub.add_parser("open")
    s = sub.add_parser("sub")
    s.add_argument("keyexpr")
    s.add_argument("--seconds", type=float, default=2.0)
    s = sub.add_parser("put")
    s.add_argument("keyexpr")
    s.add_argument("--type", required=True)
    s.add_argument("--json", default="{}")
    s.add_argument("--repeat", type=int, default=20)
    s.add_argument("--rate", type=float, default=20.0)
    args = ap.parse_args(argv)
    if args.log:
        zenoh.init_log_from_env_or(args.log)

    out: dict = {"cmd": args.cmd}
    try:
        session = open_client(args)
    except Exception as e:
        out.update(opened=False, error=str(e)[:300])
        print(json.dumps(out))
        return 0
    out["opened"] = True
    out["routers"] = len(list(session.info.routers_zid())) + len(list(session.info.peers_zid()))
    try:
        if args.cmd == "sub":
            n = [0]
            lock = threading.Lock()

            def cb(_s: zenoh.Sample) -> None:
                with lock:
                    n[0] += 1
            sub_ = session.declare_subscriber(args.keyexpr, cb)
            time.sleep(args.seconds)
            sub_.undeclare()
            out["count"] = n[0]
        elif args.cmd == "put":
            import msgspec

            from atlas_flow.messages import resolve_type
            from atlas_flow.transport import TypedPublisher

            typ = resolve_type(args.type)
            msg = msgspec.json.decode(args.json.encode(), type=typ)
            pub = TypedPublisher(session, args.keyexpr, typ)
            time.sleep(0.5)  # let the routing of the publication settle
            for _ in range(args.repeat):
                msg.header.stamp = time.time_ns()
                pub.put(msg)
                time.sleep(1.0 / args.rate)
            out["sent"] = args.repeat
            # true when this session learned of a subscriber on the key: its puts went out on the
            # wire (zenoh sends nothing to where it knows of no subscriber)
            out["matching"] = bool(pub._pub.matching_status.matching)
            pub.undeclare()
    finally:
        session.close()
    print(json.dumps(out))
    sys.stdout.flush()
    return 0


if __name__ == "__main__":
    sys.exit(main())

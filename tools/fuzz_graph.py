#!/usr/bin/env python
"""Fuzz a running graph from outside: publish bad samples on every input key, then check
from each node's ``_diag`` Diagnostics that no operator crashed and that the drop counters
account for every bad sample.

    python tools/fuzz_graph.py GRAPH --samples 10000 [--json OUT] [--machine M] [--connect EP]

Per input key (``atlas/<graph>/<node>/<output>``, ``external/NAME`` sources included) it sends
``--samples`` samples, cycling through these kinds, each checked before sending against the
same rules the runner's subscriber applies (so none of them is a valid message by accident):

- ``garbage``       random bytes, right type attachment
- ``truncated``     a valid message of the right type cut short
- ``confused``      a valid message with one field replaced by a value of another kind
- ``wrong-type``    a valid message of another type, with that type's attachment
- ``schema``        the right type name with a stale schema hash
- ``no-attachment`` a valid payload without any attachment
- ``bad-attachment`` random bytes as the attachment
- ``nested``        deeply nested msgpack arrays (decoder recursion)
- ``oversized``     a valid message followed by 16 KiB..--max-size of junk
- ``bad-array``     (types with arrays) an array whose shape/dtype does not match its bytes

Inputs typed ``Message`` accept anything by design (they get raw bytes): their samples are
checked as received, not as dropped. Exit code 0 when every typed input counted exactly what
it was sent and no node restarted or reported errors.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import random
import sys
import threading
import time
from dataclasses import dataclass, field
from typing import Any

import msgspec
import zenoh

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from atlas_flow.graph import GraphSpec, endpoints_for, join_run, load_graph  # noqa: E402
from atlas_flow.messages import (Diagnostics, Message, NDArray, Tick, attachment_for, decode,  # noqa: E402
                                 parse_attachment, resolve_type, schema_hash, type_name)
from atlas_flow.transport import open_session, topic_key  # noqa: E402

KINDS = ["garbage", "truncated", "confused", "wrong-type", "schema", "no-attachment",
         "bad-attachment", "nested", "oversized", "bad-array"]
ANY = type_name(Message)


# ---------------------------------------------------------------- valid values of a type

def example(t: msgspec.inspect.Type, rng: random.Random, depth: int = 0) -> Any:
    """A random valid value (msgpack builtins) of msgspec type ``t``."""
    I = msgspec.inspect
    if isinstance(t, I.StructType):
        if t.cls is NDArray:
            n = rng.randint(0, 6)
            return ["<f4", [n], bytes(rng.getrandbits(8) for _ in range(4 * n))]
        vals = [(f.encode_name, example(f.type, rng, depth + 1)) for f in t.fields
                if f.required or rng.random() < 0.8]
        return [v for _, v in vals] if t.array_like else dict(vals)
    if isinstance(t, I.UnionType):
        return example(rng.choice([a for a in t.types if not isinstance(a, I.NoneType)] or t.types), rng, depth)
    if isinstance(t, (I.ListType, I.SetType, I.FrozenSetType, I.VarTupleType)):
        return [example(t.item_type, rng, depth + 1) for _ in range(rng.randint(0, 3 if depth < 3 else 0))]
    if isinstance(t, I.TupleType):
        return [example(a, rng, depth + 1) for a in t.item_types]
    if isinstance(t, I.DictType):
        return {f"k{i}": example(t.value_type, rng, depth + 1) for i in range(rng.randint(0, 2 if depth < 3 else 0))}
    if isinstance(t, I.LiteralType):
        return rng.choice(list(t.values))
    if isinstance(t, I.BoolType):
        return rng.random() < 0.5
    if isinstance(t, I.IntType):
        lo = t.ge if t.ge is not None else (t.gt + 1 if t.gt is not None else -1000)
        return rng.randint(lo, lo + 2000)
    if isinstance(t, I.FloatType):
        return rng.uniform(-100, 100)
    if isinstance(t, I.StrType):
        return "".join(rng.choice("abcxyz_/") for _ in range(rng.randint(0, 8)))
    if isinstance(t, (I.BytesType, I.ByteArrayType, I.MemoryViewType)):
        return bytes(rng.getrandbits(8) for _ in range(rng.randint(0, 8)))
    if isinstance(t, I.NoneType):
        return None
    return 0  # Any and friends: anything valid


def valid_payload(cls: type, rng: random.Random) -> tuple[bytes, Any]:
    value = example(msgspec.inspect.type_info(cls), rng)
    return msgspec.msgpack.encode(value), value


def _wrong_kind(v: Any, rng: random.Random) -> Any:
    if isinstance(v, bool) or isinstance(v, (int, float)):
        return rng.choice(["not a number", [1, 2], {"x": 1}])
    if isinstance(v, str):
        return rng.choice([12345, [b"x"], {"y": 2.5}])
    if isinstance(v, (list, dict)):
        return rng.choice(["text", 3.25, b"\x00\x01"])
    return "text"


def _arrays(v: Any) -> list[NDArray]:
    if isinstance(v, NDArray):
        return [v]
    if isinstance(v, msgspec.Struct):
        return [a for f in v.__struct_fields__ for a in _arrays(getattr(v, f))]
    if isinstance(v, (list, tuple)):
        return [a for x in v for a in _arrays(x)]
    if isinstance(v, dict):
        return [a for x in v.values() for a in _arrays(x)]
    return []


def has_arrays(cls: type) -> bool:
    return "NDArray" in json.dumps(msgspec.json.schema(cls))


# ---------------------------------------------------------------- the oracle

def verdict(cls: type, payload: bytes, attachment: bytes | None) -> str | None:
    """Why the runner's subscriber for an input of type ``cls`` must drop this sample (the
    reason it counts it under), or None when it is a valid message an operator would get.
    An array whose bytes do not fit its dtype and shape is bad too ("bad-array"): decoding
    accepts it, and the operator's ``.array()`` would then raise."""
    name, h = parse_attachment(attachment)
    if name != type_name(cls):
        return "wrong-type"
    if h != schema_hash(cls):
        return "schema-mismatch"
    try:
        msg = decode(cls, payload)
    except (msgspec.DecodeError, msgspec.ValidationError):
        return "malformed"
    except Exception:  # the runner counts any other decoder failure as "error"
        return "error"
    for a in _arrays(msg):
        try:
            a.array()
        except (ValueError, TypeError):
            return "bad-array"
    return None


# ---------------------------------------------------------------- bad samples

OTHER_TYPES = [Tick, Diagnostics]


def bad_sample(kind: str, cls: type, rng: random.Random, max_size: int) -> tuple[bytes, bytes | None]:
    att = attachment_for(cls)
    if kind == "garbage":
        return bytes(rng.getrandbits(8) for _ in range(rng.randint(1, 256))), att
    if kind == "truncated":
        p, _ = valid_payload(cls, rng)
        return p[: rng.randrange(0, max(1, len(p)))], att
    if kind == "confused":
        _, v = valid_payload(cls, rng)
        if isinstance(v, dict) and v:
            k = rng.choice(sorted(v))
            v[k] = _wrong_kind(v[k], rng)
        else:
            v = _wrong_kind(v, rng)
        return msgspec.msgpack.encode(v), att
    if kind == "wrong-type":
        other = rng.choice([t for t in OTHER_TYPES if t is not cls] + [_Alien])
        p, _ = valid_payload(other, rng)
        return p, attachment_for(other)
    if kind == "schema":
        p, _ = valid_payload(cls, rng)
        return p, f"{type_name(cls)}#{rng.getrandbits(64):016x}".encode()
    if kind == "no-attachment":
        p, _ = valid_payload(cls, rng)
        return p, None
    if kind == "bad-attachment":
        p, _ = valid_payload(cls, rng)
        return p, bytes(rng.getrandbits(8) for _ in range(rng.randint(1, 64)))
    if kind == "nested":
        depth = rng.randint(500, 20000)
        return b"\x91" * depth + b"\xc0", att
    if kind == "oversized":
        p, _ = valid_payload(cls, rng)
        size = int(math.exp(rng.uniform(math.log(16 << 10), math.log(max(max_size, 16 << 10)))))
        return p + rng.randbytes(size), att
    if kind == "bad-array":
        _, v = valid_payload(cls, rng)
        _break_an_array(v, rng)
        return msgspec.msgpack.encode(v), att
    raise ValueError(f"unknown kind {kind!r}")


class _Alien(Message, kw_only=True):
    """A type no graph uses (wrong-type samples of a type the receiver cannot even import)."""

    payload: str = "alien"


def _break_an_array(v: Any, rng: random.Random) -> bool:
    """Make one NDArray (a ``[dtype, shape, bytes]`` list) inconsistent, in place."""
    if isinstance(v, list) and len(v) == 3 and isinstance(v[0], str) and isinstance(v[1], list) \
            and isinstance(v[2], bytes):
        choice = rng.randrange(3)
        if choice == 0:
            v[1] = [len(v[2]) + rng.randint(1, 1 << 20)]         # more elements than bytes
        elif choice == 1:
            v[0] = rng.choice(["not-a-dtype", "O", "<f99", ""])   # unknown or object dtype
        else:
            v[1] = [-rng.randint(1, 9), 3]                       # negative dimension
        return True
    items = v.values() if isinstance(v, dict) else v if isinstance(v, list) else []
    return any(_break_an_array(x, rng) for x in items)


def make_samples(cls: type, n: int, rng: random.Random, max_size: int) -> tuple[list[tuple[bytes, bytes | None, str]], dict]:
    """``n`` samples that the oracle says must be dropped, as (payload, attachment, kind)."""
    kinds = [k for k in KINDS if k != "bad-array" or has_arrays(cls)]
    out: list[tuple[bytes, bytes | None, str]] = []
    by_kind: dict[str, int] = {}
    for i in range(n):
        kind = kinds[i % len(kinds)]
        for _ in range(50):
            payload, att = bad_sample(kind, cls, rng, max_size)
            if verdict(cls, payload, att) is not None:
                break
        else:  # this type accepts nearly anything of this kind: a stale schema never passes
            kind = "schema"
            payload, att = bad_sample(kind, cls, rng, max_size)
        out.append((payload, att, kind))
        by_kind[kind] = by_kind.get(kind, 0) + 1
    return out, by_kind


# ---------------------------------------------------------------- the graph's inputs

@dataclass
class Consumer:
    node: str
    input: str
    type: str            # declared input type name, "" when unknown (command node)


@dataclass
class Target:
    key: str
    type: str
    consumers: list[Consumer] = field(default_factory=list)


def targets_of(spec: GraphSpec) -> list[Target]:
    """Every zenoh key some input of the graph subscribes to, with its consumers."""
    by_key: dict[str, Target] = {}
    for n in spec.nodes:
        for name, inp in n.inputs.items():
            if inp.source.startswith("timer/"):
                continue
            node, out = inp.node_output
            key = topic_key(spec.name, node, out)
            t = by_key.setdefault(key, Target(key=key, type=""))
            want = n.input_types.get(name, "")
            t.consumers.append(Consumer(n.id, name, want))
            if want and want != ANY and not t.type:
                t.type = want
    if spec.clock_mode == "sim" and spec.clock_source:
        node, _, out = spec.clock_source.partition("/")
        key = topic_key(spec.name, node, out)
        t = by_key.setdefault(key, Target(key=key, type="atlas_flow.messages:Clock"))
        t.type = t.type or "atlas_flow.messages:Clock"
        t.consumers += [Consumer(n.id, "__clock__", "atlas_flow.messages:Clock") for n in spec.nodes if n.operator]
    return [t for t in by_key.values() if t.type]


# ---------------------------------------------------------------- diagnostics

class DiagWatch:
    def __init__(self, session: zenoh.Session, graph: str) -> None:
        self.latest: dict[str, Diagnostics] = {}
        self.arrivals: dict[str, float] = {}
        self.pids: dict[str, set[int]] = {}
        self._lock = threading.Lock()
        self._sub = session.declare_subscriber(topic_key(graph, "*", "_diag"), self._cb)

    def _cb(self, sample: zenoh.Sample) -> None:
        try:
            d = decode(Diagnostics, sample.payload.to_bytes())
        except (msgspec.DecodeError, msgspec.ValidationError):
            return
        with self._lock:
            self.latest[d.node] = d
            self.arrivals[d.node] = time.monotonic()
            self.pids.setdefault(d.node, set()).add(d.pid)

    def snapshot(self) -> dict[str, Diagnostics]:
        with self._lock:
            return dict(self.latest)

    def fresh_since(self, t: float) -> set[str]:
        with self._lock:
            return {n for n, a in self.arrivals.items() if a >= t}

    def close(self) -> None:
        self._sub.undeclare()


def dropped_bad(d: Diagnostics | None, inp: str) -> dict[str, int]:
    """The per-reason drop counts of one input (queue overflow of good samples left out)."""
    if d is None:
        return {}
    pre = inp + "."
    return {k[len(pre):]: v for k, v in d.dropped.items() if k.startswith(pre)}


# ---------------------------------------------------------------- the run

def fuzz(spec: GraphSpec, session: zenoh.Session, samples: int, seed: int = 0, max_size: int = 256 << 10,
         wait_s: float = 20.0, log=print) -> dict:
    rng = random.Random(seed)
    targets = targets_of(spec)
    nodes = sorted({c.node for t in targets for c in t.consumers if c.type})
    watch = DiagWatch(session, spec.name)
    try:
        t0 = time.monotonic()
        while set(nodes) - watch.fresh_since(t0) and time.monotonic() - t0 < wait_s:
            time.sleep(0.1)
        missing = set(nodes) - watch.fresh_since(t0)
        if missing:
            raise RuntimeError(f"no _diag from {sorted(missing)} within {wait_s:.0f} s: is the graph running, "
                               f"and do --machine/--connect reach it?")
        before = watch.snapshot()
        report: dict[str, Any] = {"graph": spec.name, "samples_per_key": samples, "seed": seed, "keys": {}}
        sent_total = 0
        t_pub = time.monotonic()
        for t in targets:
            cls = resolve_type(t.type)
            batch, by_kind = make_samples(cls, samples, rng, max_size)
            pub = session.declare_publisher(t.key, congestion_control=zenoh.CongestionControl.BLOCK,
                                            reliability=zenoh.Reliability.RELIABLE)
            nbytes = 0
            for payload, att, _kind in batch:
                if att is None:
                    pub.put(payload)
                else:
                    pub.put(payload, attachment=att)
                nbytes += len(payload)
            pub.undeclare()
            sent_total += len(batch)
            report["keys"][t.key] = {"type": t.type, "sent": len(batch), "bytes": nbytes, "by_kind": by_kind}
            log(f"{t.key}: sent {len(batch)} bad samples ({nbytes / 1e6:.1f} MB) as {t.type}")
        report["publish_s"] = round(time.monotonic() - t_pub, 2)

        def accounting() -> list[dict]:
            now = watch.snapshot()
            rows = []
            for t in targets:
                sent = report["keys"][t.key]["sent"]
                for c in t.consumers:
                    b, a = before.get(c.node), now.get(c.node)
                    row = {"node": c.node, "input": c.input, "key": t.key, "type": c.type, "sent": sent}
                    if not c.type:
                        row.update(checked=False, why="command node: no diagnostics of its inputs")
                    elif c.type == ANY:
                        got = (a.received.get(c.input, 0) if a else 0) - (b.received.get(c.input, 0) if b else 0)
                        row.update(checked=True, accepted_any_type=True, received=got, ok=got >= sent)
                    else:
                        da, db = dropped_bad(a, c.input), dropped_bad(b, c.input)
                        by_reason = {r: da.get(r, 0) - db.get(r, 0) for r in da if da.get(r, 0) - db.get(r, 0)}
                        counted = sum(by_reason.values())
                        row.update(checked=True, counted=counted, by_reason=by_reason, ok=counted == sent)
                    rows.append(row)
            return rows

        deadline = time.monotonic() + wait_s
        t_end = time.monotonic()
        while True:
            rows = accounting()
            fresh = watch.fresh_since(t_end) >= set(nodes)
            if fresh and all(r.get("ok", True) for r in rows):
                break
            if time.monotonic() >= deadline:
                break
            time.sleep(0.25)
        after = watch.snapshot()
        node_rows = {}
        for n in nodes:
            b, a = before.get(n), after.get(n)
            pids = sorted(watch.pids.get(n, set()))
            node_rows[n] = {"pid_before": b.pid if b else None, "pid_after": a.pid if a else None,
                            "pids_seen": pids, "errors_before": b.errors if b else None,
                            "errors_after": a.errors if a else None, "alive": n in watch.fresh_since(t_end)}
        crashes = sum(1 for r in node_rows.values()
                      if len(r["pids_seen"]) > 1 or not r["alive"] or (r["errors_after"] or 0) > (r["errors_before"] or 0))
        report.update(consumers=rows, nodes=node_rows, crashes=crashes, sent_total=sent_total,
                      counted_total=sum(r.get("counted", 0) for r in rows),
                      expected_total=sum(r["sent"] for r in rows if r.get("checked") and "counted" in r))
        report["ok"] = crashes == 0 and all(r.get("ok", True) for r in rows)
        return report
    finally:
        watch.close()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("graph", help="the graph file of the running graph")
    ap.add_argument("--samples", type=int, default=10000, help="bad samples per input key")
    ap.add_argument("--json", help="write the report here")
    ap.add_argument("--machine", help="use this machine's endpoints of the graph")
    ap.add_argument("--connect", action="append", help="zenoh endpoint of the running graph")
    ap.add_argument("--run", help="the run to fuzz (default: the graph's one live run)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--max-size", type=int, default=256 << 10, help="largest oversized sample, bytes")
    ap.add_argument("--wait", type=float, default=20.0, help="seconds to wait for diagnostics")
    args = ap.parse_args(argv)
    spec = load_graph(args.graph)
    try:  # the graph's run: --run, else its one live run
        join_run(spec, args.machine, args.connect, args.run)
    except (LookupError, ValueError) as e:
        print(f"fuzz_graph: {e}", file=sys.stderr)
        return 2
    session = open_session(endpoints_for(spec, args.machine, role="tool", connect=args.connect))
    try:
        report = fuzz(spec, session, args.samples, args.seed, args.max_size, args.wait,
                      log=lambda s: print(s, file=sys.stderr))
    except RuntimeError as e:
        print(f"fuzz_graph: {e}", file=sys.stderr)
        return 2
    finally:
        session.close()
    for r in report["consumers"]:
        if r.get("accepted_any_type"):
            what = f"any-type input: received {r['received']} >= {r['sent']}"
        elif "counted" in r:
            what = f"dropped {r['counted']}/{r['sent']} {r['by_reason']}"
        else:
            what = r.get("why", "")
        print(f"{'ok  ' if r.get('ok', True) else 'FAIL'} {r['node']}.{r['input']} <- {r['key']}: {what}")
    for n, r in report["nodes"].items():
        print(f"     node {n}: pids {r['pids_seen']}, errors {r['errors_before']} -> {r['errors_after']}, "
              f"{'alive' if r['alive'] else 'NOT REPORTING'}")
    print(f"{'ok' if report['ok'] else 'FAILED'}: {report['sent_total']} bad samples on {len(report['keys'])} keys, "
          f"{report['counted_total']}/{report['expected_total']} counted by the consumers' drop counters, "
          f"{report['crashes']} crashes")
    if args.json:
        with open(args.json, "w", encoding="utf-8") as f:
            json.dump(report, f, indent=1)
    return 0 if report["ok"] else 1


if __name__ == "__main__":
    sys.exit(main())

#!/usr/bin/env python3
"""How much a burst of messages raises a zenoh-python subscriber's resident memory.

The flood test (tests/nodes/test_faults.py) sees every turnpath-hil process grow by 20-50 MB on
its first 10,000 malformed messages per key and by little after. This isolates the cause: one
process, a loopback hub and a client, 50,000 messages of a given size put as fast as Zenoh takes
them, the subscriber either decoding them (strictly, all rejected) or only copying the bytes.

    python bench/burst_memory.py

prints one row per case (payload size, decoded or not, callback thread or Zenoh's thread).
Loopback only, scouting off.
"""

from __future__ import annotations

import json
import socket
import subprocess
import sys
import threading
from pathlib import Path

N = 50_000
CASES = [("small", False, True), ("small", True, True), ("5 KB", False, True), ("5 KB", True, True),
         ("5 KB", True, False)]


def _rss_mb() -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def _one(size: str, decode: bool, indirect: bool) -> None:
    import zenoh

    from turnpath_hil.bus import RejectCounter
    from turnpath_hil.bus.messages import Odometry

    payloads = [b"not json", b'{"v":2}'] if size == "small" else [b"[" * 5000, b" " * 5000]
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]

    def conf(mode: str) -> zenoh.Config:
        c = zenoh.Config()
        c.insert_json5("mode", json.dumps(mode))
        c.insert_json5("listen/endpoints" if mode == "peer" else "connect/endpoints",
                       json.dumps([f"tcp/127.0.0.1:{port}"]))
        c.insert_json5("scouting/multicast/enabled", "false")
        c.insert_json5("scouting/gossip/enabled", "false")
        return c

    zenoh.init_log_from_env_or("error")
    counter = RejectCounter("bench")
    run = counter.decoder(Odometry, "bench/odom")
    got = 0
    first, done = threading.Event(), threading.Event()

    def on_sample(sample: zenoh.Sample) -> None:
        nonlocal got
        raw = sample.payload.to_bytes()
        if decode:
            run(raw)
        got += 1
        first.set()
        if got == N:
            done.set()

    hub = zenoh.open(conf("peer"))
    sub = hub.declare_subscriber("bench/odom", zenoh.handlers.Callback(on_sample, indirect=indirect))
    client = zenoh.open(conf("client"))
    pub = client.declare_publisher("bench/odom", congestion_control=zenoh.CongestionControl.BLOCK)
    pub.put(payloads[0])  # the route is up once the first sample is in
    first.wait(30)
    before = _rss_mb()
    for i in range(N - 1):
        pub.put(payloads[i % len(payloads)])
    done.wait(120)
    after = _rss_mb()
    sub.undeclare()
    client.close()
    hub.close()
    print(json.dumps({"size": size, "decoded": decode, "indirect": indirect, "received": got,
                      "rejected": counter.total, "rss_growth_mb": round(after - before, 1)}))


def main() -> int:
    if len(sys.argv) == 4:  # one case per fresh process: RSS high-water marks do not carry over
        _one(sys.argv[1], sys.argv[2] == "1", sys.argv[3] == "1")
        return 0
    header = ("payload", "decoded", "cb thread", "received", "rejected", "RSS growth MB")
    print(f"{header[0]:>8} {header[1]:>8} {header[2]:>10} {header[3]:>9} {header[4]:>9} {header[5]:>14}")
    for size, decode, indirect in CASES:
        out = subprocess.run([sys.executable, __file__, size, str(int(decode)), str(int(indirect))],
                             capture_output=True, text=True, timeout=300, check=True).stdout
        row = json.loads(out.strip().splitlines()[-1])
        print(f"{size:>8} {decode!s:>8} {'python' if indirect else 'zenoh':>10} {row['received']:>9} "
              f"{row['rejected']:>9} {row['rss_growth_mb']:>14.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

#!/usr/bin/env python3
"""Junk for every port of a running rinknavd, for scripts/soak: what an arena network can
throw at it. Runs for SECONDS, then prints what it sent, one kind per line.

usage: soak_junk.py HTTP_PORT UDP_PORT BRIDGE_PORT SECONDS
"""
import base64
import json
import os
import random
import socket
import sys
import time

http_port, udp_port, bridge_port, seconds = (int(a) for a in sys.argv[1:5])
host = "127.0.0.1"
rng = random.Random(18)
sent = {}


def count(kind, n=1):
    sent[kind] = sent.get(kind, 0) + n


def ws_connect(path="/ws"):
    """A WebSocket handshake by hand (the client side of RFC 6455 §4.1)."""
    s = socket.create_connection((host, http_port))
    key = base64.b64encode(os.urandom(16)).decode()
    s.sendall((f"GET {path} HTTP/1.1\r\nHost: x\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
               f"Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n\r\n").encode())
    reply = b""
    while b"\r\n\r\n" not in reply:
        chunk = s.recv(4096)
        if not chunk:
            break
        reply += chunk
    return s


def ws_frame(payload: bytes, opcode=1) -> bytes:
    """One masked client frame."""
    mask = os.urandom(4)
    n = len(payload)
    head = bytes([0x80 | opcode])
    if n < 126:
        head += bytes([0x80 | n])
    elif n < 65536:
        head += bytes([0x80 | 126]) + n.to_bytes(2, "big")
    else:
        head += bytes([0x80 | 127]) + n.to_bytes(8, "big")
    return head + mask + bytes(b ^ mask[i % 4] for i, b in enumerate(payload))


def sensorlog(device, t, value="0.0"):
    return json.dumps({"deviceID": device, "accelerometerTimestamp_sinceReboot": f"{t:.6f}",
                       "accelerometerAccelerationX": value, "accelerometerAccelerationY": "0.0",
                       "accelerometerAccelerationZ": "-1.0", "gyroTimestamp_sinceReboot": f"{t:.6f}",
                       "gyroRotationX": "0.0", "gyroRotationY": "0.0", "gyroRotationZ": "0.0"})


# The misbehaving dashboards and links that stay for the whole run, then 200 idle connections
# (the per-address cap, 32, refuses most of them; the server closes the rest after 30 s idle).
try:
    sleeper = ws_connect()  # subscribes to everything and never reads
    sleeper.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    sleeper.sendall(ws_frame(b'{"type":"subscribe","skaters":"*","rate_hz":0}'))
    count("ws_never_reads")
except OSError:
    count("ws_never_reads_refused")
bridge_no_eor = socket.create_connection((host, bridge_port))  # P3 that never ends
bridge_no_eor.sendall(b"\x8e\x02\x33\x00")
count("bridge_p3_without_end")
bridge_no_newline = socket.create_connection((host, bridge_port))  # AMMC text that never ends
bridge_no_newline.sendall(b'{"msg":"PASSING","decoder_id":"C00D1"')
count("bridge_ammc_without_newline")
idle = []
for _ in range(200):
    try:
        idle.append(socket.create_connection((host, http_port)))
        count("idle_http_connections")
    except OSError:
        count("idle_http_refused")

udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
udp.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 1 << 20)
start = time.monotonic()
round_no = 0
while time.monotonic() - start < seconds:
    round_no += 1
    # UDP: random bytes, a truncated record, the largest datagram, huge and malformed JSON,
    # NaN and 1e308, unknown devices (10 000 over the run), invalid UTF-8.
    batch = [
        ("udp_random", os.urandom(rng.randint(1, 1400))),
        ("udp_truncated", sensorlog("ada-iphone", 10.0)[: rng.randint(5, 200)].encode()),
        ("udp_64k", b"{" + b" " * 65000 + b"}"),
        ("udp_huge_json", json.dumps({"deviceID": "x", "k": ["y" * 100] * 500}).encode()),
        ("udp_malformed_json", b'{"deviceID":"ada-iphone","accelerometerAccelerationX":,}'),
        ("udp_nan", sensorlog("junk-phone", 20.0 + round_no, "NaN").encode()),
        ("udp_1e308", sensorlog("junk-phone", 30.0 + round_no, "1e308").encode()),
        ("udp_invalid_utf8", sensorlog("\xff\xfe-phone", 1.0).encode("latin-1")),
    ]
    for i in range(10):
        batch.append(("udp_unknown_device", sensorlog(f"stranger-{(round_no * 10 + i) % 10000}", 1.0).encode()))
    for kind, payload in batch:
        try:
            udp.sendto(payload[:65507], (host, udp_port))
            count(kind)
        except OSError:
            count(kind + "_send_failed")
    # Bridge: random bytes and a P3 record with a bad CRC, on a link that comes and goes.
    try:
        b = socket.create_connection((host, bridge_port))
        b.sendall(os.urandom(rng.randint(1, 2000)))
        b.sendall(bytes.fromhex("8e0211004e4e000024000100040005008f"))
        b.close()
        count("bridge_junk_links")
    except OSError:
        count("bridge_junk_refused")
    # HTTP: a dashboard that sends 1 MiB, one that sends junk frames, paths that try to escape.
    if round_no % 20 == 0:
        try:
            w = ws_connect()
            w.sendall(ws_frame(b"x" * (1 << 20)))
            w.close()
            count("ws_1mib_message")
        except OSError:
            count("ws_1mib_closed_early")
        try:
            w = ws_connect()
            w.sendall(ws_frame(os.urandom(100), opcode=2))
            w.sendall(ws_frame(b'{"type":"subscribe","skaters":' + b'"a",' * 1000 + b'"b"]}'))
            w.close()
            count("ws_junk_frames")
        except OSError:
            count("ws_junk_closed_early")
        try:
            h = socket.create_connection((host, http_port))
            h.sendall(b"GET /../../etc/passwd HTTP/1.1\r\nHost: x\r\n\r\n")
            h.close()
            count("http_escape_paths")
        except OSError:
            count("http_escape_refused")
    time.sleep(0.05)

for kind in sorted(sent):
    print(f"{kind} {sent[kind]}")

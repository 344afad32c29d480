#!/usr/bin/env python3
"""Soak test (issue 13, item 7): run `cyolo serve` for a long time at a sustainable rate
and report, per interval, its resident memory, open file descriptors, answered frames and
latency percentiles. Flat RSS and descriptors over the run mean no leak.

Usage: scripts/soak.py [--minutes 10] [--sensors 2] [--rate 10] [--interval-s 30]
                       [--bin target/release/cyolo] [--model models/complex-yolo-v1.onnx]
                       [--frames ../shared/data/kitti/training/velodyne] [--out soak.md]
                       [--serve-arg=--max-batch=4 ...]

Each simulated sensor is a thread with its own keep-alive HTTP/1.1 connection that sends
`POST /v1/detect` of the real KITTI frames (round robin) every 1/rate s on a fixed
schedule; latency counts from the intended send time, so a stall shows. At the end it
reads the server's own /metrics and prints the inference batches it formed (count, mean
size, size distribution) and the queue wait of its frames (mean and the p50 / p99 that the
`stage="queue"` histogram buckets bound), which compare queue implementations under the
same load. Standard library only; Linux (/proc) only. Exit status 1 if any frame failed
or the server died.
"""

import argparse
import http.client
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def rss_mib(pid):
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return float("nan")


def open_fds(pid):
    return len(os.listdir(f"/proc/{pid}/fd"))


def threads(pid):
    return len(os.listdir(f"/proc/{pid}/task"))


def percentile(sorted_values, q):
    if not sorted_values:
        return float("nan")
    k = min(len(sorted_values) - 1, max(0, int(round(q * (len(sorted_values) - 1)))))
    return sorted_values[k]


class Recorder:
    """Latencies (ms) and failures of the current interval, shared by the sensors."""

    def __init__(self):
        self.lock = threading.Lock()
        self.latencies = []
        self.failures = 0
        self.failure_examples = []

    def ok(self, ms):
        with self.lock:
            self.latencies.append(ms)

    def failed(self, what):
        with self.lock:
            self.failures += 1
            if len(self.failure_examples) < 5:
                self.failure_examples.append(what)

    def take(self):
        with self.lock:
            lat, fail, ex = self.latencies, self.failures, self.failure_examples
            self.latencies, self.failures, self.failure_examples = [], 0, []
        return sorted(lat), fail, ex


def sensor(port, frames, offset, period, stop, rec):
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=30)
    due = time.monotonic() + period * offset / max(1, len(frames))
    i = offset
    while not stop.is_set():
        now = time.monotonic()
        if due > now:
            time.sleep(due - now)
        body = frames[i % len(frames)]
        i += 1
        try:
            conn.request(
                "POST",
                "/v1/detect",
                body=body,
                headers={"Content-Type": "application/octet-stream"},
            )
            r = conn.getresponse()
            r.read()
            if r.status == 200:
                rec.ok((time.monotonic() - due) * 1000.0)
            else:
                rec.failed(f"HTTP {r.status}")
        except (OSError, http.client.HTTPException) as e:
            rec.failed(repr(e))
            conn.close()
            conn = http.client.HTTPConnection("127.0.0.1", port, timeout=30)
        due += period
        # A sensor that fell more than a period behind skips ahead (counted as late, not lost).
        if time.monotonic() - due > period:
            due = time.monotonic()


def histograms(text, name, match=""):
    """The cumulative buckets (le, count), sum and count of histogram `name` in a
    Prometheus text exposition, from the series whose labels contain `match`."""
    buckets, total, count = [], 0.0, 0
    for line in text.splitlines():
        if line.startswith("#") or match not in line:
            continue
        key, _, value = line.rpartition(" ")
        if key.startswith(name + "_bucket"):
            le = key.split('le="')[1].split('"')[0]
            buckets.append((float("inf") if le == "+Inf" else float(le), float(value)))
        elif key.startswith(name + "_sum"):
            total = float(value)
        elif key.startswith(name + "_count"):
            count = int(float(value))
    return sorted(buckets), total, count


def bucket_quantile(buckets, count, q):
    """The upper bound of the bucket holding quantile `q`."""
    for le, c in buckets:
        if c >= q * count:
            return le
    return float("nan")


def server_report(port):
    """The server's batch sizes and queue waits, from its /metrics."""
    c = http.client.HTTPConnection("127.0.0.1", port, timeout=10)
    c.request("GET", "/metrics")
    text = c.getresponse().read().decode()
    b, b_sum, b_count = histograms(text, "cyolo_batch_size")
    q, q_sum, q_count = histograms(text, "cyolo_stage_duration_seconds", 'stage="queue"')
    lines = ["", "server /metrics:"]
    if b_count:
        shares, below = [], 0.0
        for le, c in b:
            if c > below:
                shares.append(f"≤{le:g}: {100 * (c - below) / b_count:.0f} %")
            below = c
        lines.append(
            f"- inference batches: {b_count}, mean size {b_sum / b_count:.2f} frames ({', '.join(shares)})"
        )
    if q_count:
        lines.append(
            f"- queue wait over {q_count} frames: mean {1000 * q_sum / q_count:.2f} ms, "
            f"p50 ≤ {1000 * bucket_quantile(q, q_count, 0.5):g} ms, "
            f"p99 ≤ {1000 * bucket_quantile(q, q_count, 0.99):g} ms (histogram bucket bounds)"
        )
    return "\n".join(lines)


def wait_ready(port, proc, limit_s=120):
    deadline = time.monotonic() + limit_s
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            return False
        try:
            c = http.client.HTTPConnection("127.0.0.1", port, timeout=2)
            c.request("GET", "/readyz")
            if c.getresponse().status == 200:
                return True
        except OSError:
            pass
        time.sleep(0.2)
    return False


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--sensors", type=int, default=2)
    ap.add_argument("--rate", type=float, default=10.0, help="frames/s per sensor")
    ap.add_argument("--interval-s", type=float, default=30.0)
    ap.add_argument("--bin", default="target/release/cyolo")
    ap.add_argument("--model", default="models/complex-yolo-v1.onnx")
    ap.add_argument("--frames", default="../shared/data/kitti/training/velodyne")
    ap.add_argument("--out", default=None, help="also write the Markdown report here")
    ap.add_argument(
        "--serve-arg",
        action="append",
        default=[],
        help="one more `cyolo serve` argument (repeatable, e.g. --serve-arg=--max-batch=4)",
    )
    args = ap.parse_args()

    frames = [p.read_bytes() for p in sorted(Path(args.frames).glob("*.bin"))]
    if not frames:
        sys.exit(f"no .bin frames in {args.frames}")
    port = free_port()
    proc = subprocess.Popen(
        [args.bin, "serve", "--model", args.model, "--http-addr", f"127.0.0.1:{port}", *args.serve_arg],
        env={k: v for k, v in os.environ.items() if k != "CYOLO_GRPC_ADDR"},
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        if not wait_ready(port, proc):
            sys.exit("cyolo serve did not become ready")
        rec, stop = Recorder(), threading.Event()
        period = 1.0 / args.rate
        workers = [
            threading.Thread(target=sensor, args=(port, frames, k, period, stop, rec), daemon=True)
            for k in range(args.sensors)
        ]
        for w in workers:
            w.start()
        header = (
            f"soak: {args.sensors} sensors × {args.rate:g} Hz for {args.minutes:g} min, "
            f"`{args.bin} serve --model {args.model}{''.join(' ' + a for a in args.serve_arg)}`, "
            f"{len(frames)} real KITTI frames\n\n"
            "| t (s) | RSS (MiB) | fds | threads | answered | failed | p50 (ms) | p99 (ms) | max (ms) |\n"
            "|---|---|---|---|---|---|---|---|---|"
        )
        print(header, flush=True)
        rows, total_failed, examples = [], 0, []
        start = time.monotonic()
        end = start + args.minutes * 60.0
        while time.monotonic() < end and proc.poll() is None:
            time.sleep(min(args.interval_s, max(0.0, end - time.monotonic())))
            if proc.poll() is not None:
                break
            lat, failed, ex = rec.take()
            total_failed += failed
            examples += ex
            row = (
                f"| {time.monotonic() - start:.0f} | {rss_mib(proc.pid):.1f} | {open_fds(proc.pid)} "
                f"| {threads(proc.pid)} | {len(lat)} | {failed} | {percentile(lat, 0.5):.1f} "
                f"| {percentile(lat, 0.99):.1f} | {max(lat) if lat else float('nan'):.1f} |"
            )
            rows.append(row)
            print(row, flush=True)
        stop.set()
        for w in workers:
            w.join(timeout=35)
        died = proc.poll() is not None
        summary = f"\nfailed frames: {total_failed}" + (f" (e.g. {examples[:3]})" if examples else "")
        if died:
            summary += f"; the server exited with {proc.returncode} during the run"
        else:
            summary += server_report(port)
        print(summary)
        if args.out:
            Path(args.out).write_text(header + "\n" + "\n".join(rows) + "\n" + summary + "\n")
        return 1 if total_failed or died else 0
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(timeout=60)
            except subprocess.TimeoutExpired:
                proc.kill()


if __name__ == "__main__":
    sys.exit(main())

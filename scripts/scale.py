#!/usr/bin/env python3
"""The scale figure (issue 24 item 5): N instances of `cyolo serve` sharded 0/N..N-1/N over
one site-wide sensors file, S replayed sensors at R Hz (`cyolo replay --loop`, one process a
sensor), every answered rotation published to a real Mosquitto and counted by one
subscriber (`mosquitto_sub`). Reports published / answered / offered, the end-to-end
latency from a rotation's last packet (`capture_unix_ms`, stamped by the server on the
same clock) to the subscriber's receipt (p50 / p99), message sizes, and what happens when
one instance is killed (SIGKILL) and restarted: the broker's last will, the gap, the new
epoch in `track_uid`.

The replays start 1 / (rate x sensors) s apart (`--phase spread`), so the sensors' rotations
end at spread times as free-running sensors' do; `--phase together` starts them at once, as
phase-locked sensors run, and each instance then gets its sensors' rotations as one burst.
The report adds the means of every instance's stage histograms (`cyolo_stage_duration_seconds`,
`cyolo_sensor_stage_duration_seconds`, `cyolo_mqtt_objects_delay_seconds`) from `/metrics`.

Everything runs on loopback as real processes. `--fake-backend` (the default here) serves
the deterministic fake detector, so the figure is about transport, tracking, sharding and
publishing, not the network; `--model FILE` serves a real model instead.

    cargo build --release --bin cyolo
    scripts/scale.py --cyolo target/release/cyolo --duration-s 60 --json scale.json
    ORT_DYLIB_PATH=$PWD/third_party/onnxruntime/libonnxruntime.so \
      scripts/scale.py --cyolo target/release/cyolo --model models/complex-yolo-v1.onnx \
      --rate 1 --warmup-s 10 --json scale-model.json
"""

import argparse
import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
import urllib.request



def free_port(kind=socket.SOCK_STREAM):
    s = socket.socket(socket.AF_INET, kind)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def pct(values, p):
    if not values:
        return None
    v = sorted(values)
    k = min(len(v) - 1, max(0, int(round(p / 100.0 * (len(v) - 1)))))
    return v[k]


def cpu_s(pid):
    """User + system CPU seconds of process `pid` so far (0 when it is gone)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return 0.0


def stage_means(text):
    """Mean seconds and count of each `stage` of every `*_stage_duration_seconds` histogram
    in a Prometheus text page: {metric: {stage: (count, mean_ms)}}."""
    sums, counts = {}, {}
    for line in text.splitlines():
        if line.startswith("#") or not ("stage_duration_seconds_" in line
                                        or line.startswith("cyolo_mqtt_objects_delay_seconds_")):
            continue
        if "{" not in line:  # an unlabelled histogram's _sum / _count
            line = line.replace(" ", "{stage=\"-\"} ", 1)
        name, rest = line.split("{", 1)
        labels, value = rest.rsplit("}", 1)
        stage = dict(kv.split("=", 1) for kv in labels.split(",")).get("stage", "").strip('"')
        base = name.rsplit("_", 1)[0]
        if name.endswith("_sum"):
            sums[(base, stage)] = float(value)
        elif name.endswith("_count"):
            counts[(base, stage)] = float(value)
    out = {}
    for (base, stage), n in counts.items():
        if n > 0:
            out.setdefault(base, {})[stage] = (n, sums.get((base, stage), 0.0) / n * 1000)
    return out


def get_json(url):
    with urllib.request.urlopen(url, timeout=5) as r:
        return json.loads(r.read())


class Subscriber:
    """One mosquitto_sub on every topic of the site; records each message's receipt."""

    def __init__(self, port, site):
        self.proc = subprocess.Popen(
            ["mosquitto_sub", "-h", "127.0.0.1", "-p", str(port), "-q", "1",
             "-t", f"cyolo/{site}/#", "-F", "%U %t %p"],
            stdout=subprocess.PIPE, text=True, bufsize=1)
        self.objects = []  # (recv_s, sensor, seq, capture_ms, bytes, uids, phase)
        self.status = []  # (recv_s, sensor, payload)
        self.phase = "run"
        self.lock = threading.Lock()
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self):
        for line in self.proc.stdout:
            try:
                stamp, topic, payload = line.rstrip("\n").split(" ", 2)
            except ValueError:
                continue
            recv = float(stamp)
            kind = topic.rsplit("/", 1)[-1]
            try:
                msg = json.loads(payload)
            except json.JSONDecodeError:
                continue
            with self.lock:
                if kind == "objects":
                    uids = [o.get("track_uid") for o in msg.get("objects", [])]
                    self.objects.append((recv, msg["sensor"], msg["sequence"],
                                         msg["capture_unix_ms"], len(payload.encode()),
                                         uids, self.phase))
                elif kind == "status":
                    self.status.append((recv, msg["sensor"], msg))

    def stop(self):
        self.proc.terminate()
        self.proc.wait(5)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cyolo", default="target/debug/cyolo", help="the cyolo binary")
    ap.add_argument("--instances", type=int, default=3)
    ap.add_argument("--sensors", type=int, default=12)
    ap.add_argument("--rate", type=float, default=10.0, help="rotations per second a sensor")
    ap.add_argument("--duration-s", type=float, default=60.0, help="recorded seconds")
    ap.add_argument("--warmup-s", type=float, default=5.0)
    ap.add_argument("--kill-at-s", type=float, default=30.0,
                    help="SIGKILL instance --kill-index this far into the recorded window (<0: never)")
    ap.add_argument("--kill-index", type=int, default=1)
    ap.add_argument("--down-s", type=float, default=5.0, help="seconds before the restart")
    ap.add_argument("--pcap", help="HDL-32E capture, replayed looped (default: `cyolo synth "
                    "--sequence --sequences 1 --frames 100 --seed 7 --sensor hdl-32e`, 10 s of a "
                    "street at 10 Hz)")
    ap.add_argument("--capture-rate", type=float, default=10.0,
                    help="the capture's recorded rotations per second")
    ap.add_argument("--model", help="serve this model instead of the fake backend")
    ap.add_argument("--phase", choices=["spread", "together"], default="spread",
                    help="spread: the replays start 1 / (rate x sensors) s apart, so the sensors' "
                    "rotations end at evenly spread times, as free-running sensors' do; together: "
                    "all at once, so every sensor's rotation ends at the same moment, as "
                    "phase-locked (PPS-synchronised) sensors' do")
    ap.add_argument("--stagger-cut", action="store_true",
                    help="give sensor k of S the cut azimuth 180 + 360 k / S degrees (mod 360), so "
                    "phase-locked sensors' rotations end at different times")
    ap.add_argument("--workers", type=int, default=1, help="--workers of each instance")
    ap.add_argument("--serve-arg", action="append", default=[],
                    help="one more flag for every `cyolo serve` (repeat), e.g. "
                    "--serve-arg=--mqtt-tcp-nodelay=false")
    ap.add_argument("--broker-nodelay", action="store_true",
                    help="run Mosquitto with set_tcp_nodelay true (its default is false: "
                    "Nagle's algorithm on its connections to the subscriber)")
    ap.add_argument("--json", help="also write the figures here")
    a = ap.parse_args()

    work = tempfile.mkdtemp(prefix="cyolo-scale-")
    if not a.pcap:
        a.pcap = os.path.join(work, "street.pcap")
        subprocess.run([a.cyolo, "synth", "--sequence", "--sequences", "1", "--frames", "100",
                        "--seed", "7", "--sensor", "hdl-32e", "--pcap", a.pcap],
                       check=True, stdout=subprocess.DEVNULL)
    site = "scale"
    mqtt_port = free_port()
    broker_cmd = ["mosquitto", "-p", str(mqtt_port)]
    if a.broker_nodelay:
        conf = os.path.join(work, "mosquitto.conf")
        with open(conf, "w") as f:
            f.write(f"listener {mqtt_port} 127.0.0.1\nallow_anonymous true\n"
                    "set_tcp_nodelay true\n")
        broker_cmd = ["mosquitto", "-c", conf]
    broker = subprocess.Popen(broker_cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    time.sleep(0.5)
    names = [f"sensor-{i:02d}" for i in range(1, a.sensors + 1)]
    udp = {n: free_port(socket.SOCK_DGRAM) for n in names}
    with open(os.path.join(work, "site.yaml"), "w") as f:
        f.write("sensors:\n")
        for k, n in enumerate(names):
            cut = f", cut_azimuth: {(180 + 360 * k / a.sensors) % 360:.1f}" if a.stagger_cut else ""
            f.write(f"  - {{name: {n}, url: \"udp://127.0.0.1:{udp[n]}\", type: hdl-32e{cut}}}\n")
    http = [free_port() for _ in range(a.instances)]

    def start(i):
        cmd = [a.cyolo, "serve", "--sensor-config", os.path.join(work, "site.yaml"),
               "--shard", f"{i}/{a.instances}",
               "--http-addr", f"127.0.0.1:{http[i]}", "--site", site,
               "--mqtt-url", f"mqtt://127.0.0.1:{mqtt_port}", "--workers", str(a.workers)]
        cmd += ["--model", a.model] if a.model else ["--fake-backend"]
        cmd += a.serve_arg
        log = open(os.path.join(work, f"serve-{i}.log"), "a")
        return subprocess.Popen(cmd, stdout=log, stderr=log)

    servers = [start(i) for i in range(a.instances)]
    sub = Subscriber(mqtt_port, site)
    deadline = time.time() + 120
    for i in range(a.instances):
        while True:
            try:
                urllib.request.urlopen(f"http://127.0.0.1:{http[i]}/readyz", timeout=2)
                break
            except Exception:
                if time.time() > deadline or servers[i].poll() is not None:
                    sys.exit(f"instance {i} did not become ready; see {work}/serve-{i}.log")
                time.sleep(0.3)
    placement = {}
    for i in range(a.instances):
        for s in get_json(f"http://127.0.0.1:{http[i]}/v1/sensors")["sensors"]:
            placement[s["name"]] = i
    speed = a.rate / a.capture_rate
    replays = []
    for n in names:
        replays.append(subprocess.Popen([a.cyolo, "replay", a.pcap, "--to", f"127.0.0.1:{udp[n]}",
                                         "--loop", "--speed", str(speed)],
                                        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        if a.phase == "spread":
            time.sleep(1.0 / (a.rate * a.sensors))
    time.sleep(a.warmup_s)

    def counters():
        out = {}
        for i in range(a.instances):
            try:
                for s in get_json(f"http://127.0.0.1:{http[i]}/v1/sensors")["sensors"]:
                    out[s["name"]] = (s["frames"], s["detected"])
            except Exception:
                pass
        return out

    before = counters()
    cpu0 = {"servers": sum(cpu_s(p.pid) for p in servers),
            "replays": sum(cpu_s(p.pid) for p in replays),
            "broker": cpu_s(broker.pid), "subscriber": cpu_s(sub.proc.pid)}
    t0 = time.time()
    sub.phase = "run"
    killed = restarted = None
    answered_lost = {}
    while time.time() - t0 < a.duration_s:
        now = time.time() - t0
        if a.kill_at_s >= 0 and killed is None and now >= a.kill_at_s:
            # What the instance answered before it died, read just before the kill.
            last = counters()
            answered_lost = {n: last.get(n, (0, 0)) for n in names if placement[n] == a.kill_index}
            killed = time.time()
            cpu_killed = cpu_s(servers[a.kill_index].pid)
            servers[a.kill_index].send_signal(signal.SIGKILL)
            servers[a.kill_index].wait()
        if killed and restarted is None and time.time() - killed >= a.down_s:
            servers[a.kill_index] = start(a.kill_index)
            restarted = time.time()
        time.sleep(0.05)
    t1 = time.time()
    after = counters()
    # A killed instance's CPU before the kill counts; its restart started from 0.
    cpu1 = {"servers": sum(cpu_s(p.pid) for p in servers) + (cpu_killed if killed else 0.0),
            "replays": sum(cpu_s(p.pid) for p in replays),
            "broker": cpu_s(broker.pid), "subscriber": cpu_s(sub.proc.pid)}
    time.sleep(1.0)  # messages in flight
    stages = {}
    for i in range(a.instances):
        try:
            with urllib.request.urlopen(f"http://127.0.0.1:{http[i]}/metrics", timeout=5) as r:
                text = r.read().decode()
        except Exception:
            continue
        for base, by_stage in stage_means(text).items():
            for stage, (n, mean) in by_stage.items():
                tot = stages.setdefault(base, {}).setdefault(stage, [0.0, 0.0])
                tot[0] += n
                tot[1] += n * mean
    for r in replays:
        r.terminate()
    sub.stop()
    for s in servers:
        s.send_signal(signal.SIGTERM)
    for s in servers:
        try:
            s.wait(20)
        except subprocess.TimeoutExpired:
            s.kill()
    broker.terminate()

    # Rotations answered in the window: the servers' own counters (an instance that was
    # killed restarts from 0: its answers before the kill are added).
    answered = 0
    assembled = 0
    for n in names:
        f0, d0 = before.get(n, (0, 0))
        f1, d1 = after.get(n, (0, 0))
        if n in answered_lost:
            fl, dl = answered_lost[n]
            answered += (dl - d0) + d1
            assembled += (fl - f0) + f1
        else:
            answered += d1 - d0
            assembled += f1 - f0
    window = [m for m in sub.objects if t0 * 1000 <= m[3] <= t1 * 1000]
    lat = [m[0] * 1000 - m[3] for m in window]
    # How close together the sensors' rotations end: for each rotation, the nearest end of
    # another sensor's rotation (capture times; ~1000 / (rate x sensors) ms when spread).
    ends = sorted((m[3], m[1]) for m in window)
    nearest = []
    for k, (t, sensor) in enumerate(ends):
        gaps = [abs(ends[j][0] - t) for j in (k - 1, k + 1)
                if 0 <= j < len(ends) and ends[j][1] != sensor]
        if gaps:
            nearest.append(min(gaps))
    sizes = [m[4] for m in window]
    offered = a.sensors * a.rate * (t1 - t0)
    healthy = [n for n in names if n not in answered_lost]
    rate = (sum(after.get(n, (0, 0))[0] - before.get(n, (0, 0))[0] for n in healthy)
            / max(1, len(healthy)) / (t1 - t0))
    per_instance = {i: sorted(n for n in names if placement[n] == i) for i in range(a.instances)}
    report = {
        "instances": a.instances, "sensors": a.sensors, "rate_hz": a.rate,
        "window_s": round(t1 - t0, 1), "backend": a.model or "fake",
        "sensors_per_instance": {i: len(v) for i, v in per_instance.items()},
        "offered_rotations": round(offered),
        "assembled_rotations": assembled,
        "measured_rotations_per_s_per_healthy_sensor": round(rate, 2),
        "answered_rotations": answered,
        "published_received": len(window),
        "latency_ms_p50": pct(lat, 50), "latency_ms_p99": pct(lat, 99),
        "latency_ms_max": max(lat) if lat else None,
        "nearest_other_rotation_end_ms_p50": pct(nearest, 50),
        "objects_message_bytes_mean": sum(sizes) / len(sizes) if sizes else None,
        "cores_used": {k: round((cpu1[k] - cpu0[k]) / (t1 - t0), 2) for k in cpu0},
        "load_average_1m_at_end": os.getloadavg()[0],
        "phase": a.phase, "workers": a.workers, "serve_args": a.serve_arg,
        "broker_nodelay": a.broker_nodelay, "stagger_cut": a.stagger_cut,
        # Since each instance's start (a restarted one's since its restart), warm-up included.
        "stage_mean_ms": {base: {st: round(t / n, 2) for st, (n, t) in by.items() if n}
                          for base, by in stages.items()},
    }
    if killed:
        victims = per_instance[a.kill_index]
        wills = [(t, s, m) for t, s, m in sub.status
                 if s in victims and m.get("state") == "offline" and t >= killed]
        back = [m for m in sub.objects if m[1] in victims and m[0] >= restarted]
        before_kill = [m for m in sub.objects if m[1] in victims and m[0] < killed]
        epochs_before = {u.split("-")[0] for m in before_kill for u in m[5] if u}
        epochs_after = {u.split("-")[0] for m in back for u in m[5] if u}
        others = [m for m in window if m[1] not in victims and killed <= m[0] <= restarted]
        victim_answered = sum(answered_lost[n][1] - before.get(n, (0, 0))[1]
                              + after.get(n, (0, 0))[1] for n in victims)
        status = [(round(t - killed, 3), s, m.get("state"), m.get("reason"))
                   for t, s, m in sub.status if s in victims]
        report["kill_status_messages"] = status
        report["kill"] = {
            "instance": a.kill_index, "its_sensors": victims,
            "last_will_offline_after_s": round(min(t for t, _, _ in wills) - killed, 2) if wills else None,
            "last_will_reason": wills[0][2].get("reason") if wills else None,
            "first_objects_after_restart_s": round(min(m[0] for m in back) - restarted, 2) if back else None,
            "down_s": round(restarted - killed, 2),
            "sequence_after_restart_starts_at": min((m[2] for m in back), default=None),
            "epoch_changed": bool(epochs_before and epochs_after and not (epochs_before & epochs_after)),
            "other_instances_messages_while_down": len(others),
            "its_sensors_offered": round(len(victims) * a.rate * (t1 - t0)),
            "its_sensors_answered": victim_answered,
        }
    print(json.dumps(report, indent=2))
    if a.json:
        with open(a.json, "w") as f:
            json.dump(report, f, indent=2)
    print(f"logs: {work}", file=sys.stderr)


if __name__ == "__main__":
    main()

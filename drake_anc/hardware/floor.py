"""The transport floor: what LCM over UDP costs on this machine with no
simulation and no controller in the way, a yardstick for the loop's latency
(``loop_measurement`` measures it before the loop, in the same run).  Two
bare processes, :func:`publish` and :func:`receive` (``python -m
drake_anc.hardware.floor receive URL CHANNEL OUT.npz`` and ``... publish URL
CHANNEL RATE BYTES SLEEPING_S BUSY_S``); :func:`measure_floor` runs both and
returns the figures (:func:`analyse_floor`).

See docs/hardware.md, "Measured" (item 1, the transport floor)."""

from __future__ import annotations

import json
import os
import struct
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from pydrake.lcm import DrakeLcm

from ..outputs.files import atomic_savez

WARMUP, SLEEPING, SWITCH, BUSY, END = 0, 1, 2, 3, 4
PHASES = {SLEEPING: "sleeping", BUSY: "busy_poll"}
WARMUP_SECONDS = 0.3
#: The controller's wait in ``ControllerNode.spin`` (ms).
SLEEP_WAIT_MS = 20
_HEADER = struct.Struct("<qBd")  # sequence, phase, send stamp (s, CLOCK_MONOTONIC)


def publish(url: str, channel: str, rate: float, size: int, sleeping: float, busy: float, spin: float = 5e-5):
    """The publisher (module docstring); prints what it sent, as JSON."""
    lcm = DrakeLcm(url)
    h = 1.0 / rate
    pad = b"\0" * max(0, size - _HEADER.size)
    sent = {SLEEPING: 0, BUSY: 0}
    plan = [(WARMUP, WARMUP_SECONDS), (SLEEPING, sleeping)]
    if busy > 0:
        plan += [(SWITCH, 0.2), (BUSY, busy)]
    plan += [(END, 0.05)]
    seq = 0
    origin = time.monotonic()
    k = 0
    for phase, seconds in plan:
        for _ in range(max(1, int(round(seconds * rate)))):
            deadline = origin + k * h
            remaining = deadline - time.monotonic()
            if remaining > spin:
                time.sleep(remaining - spin)
            while time.monotonic() < deadline:
                pass
            lcm.Publish(channel, _HEADER.pack(seq, phase, time.monotonic()) + pad)
            if phase in sent:
                sent[phase] += 1
            seq += 1
            k += 1
    print(json.dumps({"sent": {PHASES[p]: n for p, n in sent.items()}, "bytes": _HEADER.size + len(pad)}),
          flush=True)


def receive(url: str, channel: str, out: str, deadline_s: float = 600.0):
    """The receiver (module docstring): writes ``(sequence, phase, sent,
    arrival)`` per message to ``out`` (``.npz``) when the publisher says it
    is done (or has been silent for 2 s after its first message)."""
    lcm = DrakeLcm(url)
    rows = []
    state = {"phase": WARMUP, "last": None}

    def on_message(data):
        arrival = time.monotonic()
        try:
            seq, phase, sent = _HEADER.unpack_from(data, 0)
            state["phase"], state["last"] = phase, arrival
            if phase in PHASES:
                rows.append((seq, phase, sent, arrival))
        except Exception:  # noqa: BLE001 - never raise into LCM's C code
            pass

    lcm.Subscribe(channel, on_message)
    print("ready", flush=True)
    start = time.monotonic()
    while state["phase"] != END:
        lcm.HandleSubscriptions(0 if state["phase"] in (SWITCH, BUSY) else SLEEP_WAIT_MS)
        now = time.monotonic()
        if (state["last"] is not None and now - state["last"] > 2.0) or now - start > deadline_s:
            break
    atomic_savez(out, compressed=False, rows=np.array(rows, dtype=float).reshape(-1, 4))


def percentiles(values):
    """``{count, p50, p99, max}`` of ``values`` (``{count: 0}`` when empty):
    every latency and timing row of the LCM measurements."""
    values = np.asarray(values, dtype=float)
    if not values.size:
        return {"count": 0}
    return {"count": int(values.size), "p50": float(np.percentile(values, 50)),
            "p99": float(np.percentile(values, 99)), "max": float(values.max())}


def analyse_floor(rows: np.ndarray, sent: dict) -> dict:
    """One-way latency percentiles (s) and loss per phase."""
    out = {}
    for phase, name in PHASES.items():
        n_sent = int(sent.get(name, 0))
        if not n_sent:
            continue
        mine = rows[rows[:, 1] == phase] if len(rows) else np.zeros((0, 4))
        received = len(np.unique(mine[:, 0])) if len(mine) else 0
        out[name] = {"one_way": percentiles(mine[:, 3] - mine[:, 2]), "sent": n_sent, "received": received,
                     "lost": max(0, n_sent - received), "loss": max(0, n_sent - received) / n_sent}
    return out


class FloorFailed(RuntimeError):
    """One of the two floor processes failed; the message says which."""


def measure_floor(url: str, rate: float, size: int, sleeping: float, busy: float, folder: Path, env=None,
                  rt_priority: int = 0, children=None) -> dict:
    """Runs the receiver and the publisher (module docstring) and returns
    ``{"url", "rate_hz", "bytes", "sleeping": {...}, "busy_poll": {...}}``;
    their output goes to ``folder/floor_*.log``, the receiver's stamps to
    ``folder/floor.npz``.  ``children`` (a list) is given every process
    started, for the caller to stop on an interrupt."""
    channel = f"FLOOR{os.getpid()}"
    npz = folder / "floor.npz"
    prefix = [sys.executable, "-m", "drake_anc.hardware.floor"]
    rt = ["--rt-priority", str(rt_priority)] if rt_priority else []
    env = env or dict(os.environ)
    started = [] if children is None else children
    with open(folder / "floor_receiver.log", "w") as rlog, open(folder / "floor_publisher.log", "w") as plog:
        receiver = subprocess.Popen(prefix + ["receive", url, channel, str(npz), *rt], stdout=subprocess.PIPE,
                                    stderr=rlog, text=True, env=env, stdin=subprocess.DEVNULL)
        started.append(receiver)
        try:
            line = receiver.stdout.readline()
            if line.strip() != "ready":
                receiver.wait(timeout=30)
                raise FloorFailed(f"the floor's receiver did not start (exit {receiver.returncode}): "
                                  f"{last_line(folder / 'floor_receiver.log')}")
            publisher = subprocess.Popen(prefix + ["publish", url, channel, repr(rate), str(size), repr(sleeping),
                                                   repr(busy), *rt], stdout=subprocess.PIPE, stderr=plog,
                                         text=True, env=env, stdin=subprocess.DEVNULL)
            started.append(publisher)
            out, _ = publisher.communicate(timeout=sleeping + busy + 120)
            if publisher.returncode != 0:
                raise FloorFailed(f"the floor's publisher failed (exit {publisher.returncode}): "
                                  f"{last_line(folder / 'floor_publisher.log')}")
            receiver.wait(timeout=30)
            if receiver.returncode != 0 or not npz.exists():
                raise FloorFailed(f"the floor's receiver failed (exit {receiver.returncode}): "
                                  f"{last_line(folder / 'floor_receiver.log')}")
        finally:
            for p in started:
                if p.poll() is None:
                    p.kill()
                    p.wait()
    info = json.loads(out.strip().splitlines()[-1])
    with np.load(npz) as f:
        rows = f["rows"]
    return {"url": url, "rate_hz": rate, "bytes": info["bytes"], "wait_ms": SLEEP_WAIT_MS,
            "warmup_s": WARMUP_SECONDS, **analyse_floor(rows, info["sent"])}


def floor_series(folder: Path) -> dict:
    """The one-way latencies (s) per phase of ``folder/floor.npz`` (for the plot)."""
    path = Path(folder) / "floor.npz"
    if not path.exists():
        return {}
    with np.load(path) as f:
        rows = f["rows"]
    return {name: rows[rows[:, 1] == phase, 3] - rows[rows[:, 1] == phase, 2] for phase, name in PHASES.items()
            if len(rows) and np.any(rows[:, 1] == phase)}


def last_line(path: Path) -> str:
    """The last non-blank line of a process's output file (``(no output)``)."""
    try:
        lines = [line for line in path.read_text(errors="replace").splitlines() if line.strip()]
    except OSError:
        return "(no output)"
    return lines[-1].strip() if lines else "(no output)"


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    rt = 0
    if "--rt-priority" in argv:
        i = argv.index("--rt-priority")
        rt = int(argv[i + 1])
        del argv[i:i + 2]
    if rt:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(rt))
    role, rest = argv[0], argv[1:]
    if role == "receive":
        receive(rest[0], rest[1], rest[2])
    elif role == "publish":
        publish(rest[0], rest[1], float(rest[2]), int(rest[3]), float(rest[4]), float(rest[5]))
    else:
        raise SystemExit(f"floor: unknown role {role!r}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

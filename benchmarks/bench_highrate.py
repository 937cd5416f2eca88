"""High-rate logging benchmark: a simulated 1 kHz, 6-channel sensor (accel + gyro, 3 axes each) logged
through the engine for 60 s of simulated time (60 points of 1000 samples on the simulated turntable).

Prints per run the wall time, the speed-up over real time (target >= 20x) and the run log's bytes per
sample (target <= 64), for the whole file and for the readings topic alone, then the medians. The
sensor's dtype is ``<f4`` (32-bit samples, as IMUs deliver) and ``<f8`` with ``--dtype f8``.

    .venv/bin/python benchmarks/bench_highrate.py [--runs 3] [--dtype f4|f8]
"""
from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from metrostand.devices import Identity
from metrostand.hooks import DeviceKind, hookimpl
from metrostand.readings import Channel, Reading

RATE_HZ = 1000.0
SECONDS = 60
BLOCK = 1000


class SimSixAxis:
    """Accelerometer (m/s^2) and gyroscope (rad/s) samples at RATE_HZ with white noise; one block per capture."""

    def __init__(self, settings: dict[str, Any], ctx: Any):
        self.name, self.clock = ctx.name, ctx.clock
        self.dtype = settings.get("dtype", "<f4")
        self.counter = 0
        self.rng = np.random.default_rng(ctx.seed or 0)
        self.frame_period_s = 1.0 / RATE_HZ

    def identify(self) -> Identity:
        return Identity("bench", "six-axis", "1", "sim")

    def describe(self) -> list[Channel]:
        return [Channel("accel", self.dtype, (3,), "m/s^2", ("x", "y", "z")),
                Channel("gyro", self.dtype, (3,), "rad/s", ("x", "y", "z"))]

    def capture(self, n: int) -> list[Reading]:
        t = self.clock.now() + np.arange(n) / RATE_HZ
        accel = np.array([0.0, 0.0, 9.81]) + 0.01 * self.rng.standard_normal((n, 3))
        gyro = 1e-4 * self.rng.standard_normal((n, 3))
        k = self.counter + np.arange(n)
        self.counter += n
        self.clock.sleep(n / RATE_HZ)
        return [Reading(t, {"accel": accel.astype(self.dtype), "gyro": gyro.astype(self.dtype)}, k)]

    def close(self) -> None: ...


class _Bench:
    @staticmethod
    @hookimpl
    def metrostand_device_kinds() -> list[DeviceKind]:
        return [DeviceKind("imu", "bench_six_axis", SimSixAxis, {"type": "object"}, "1 kHz six-axis (benchmark)",
                           simulated=True, role="sensor")]


def files(tmp: Path, dtype: str) -> tuple[Path, Path]:
    stand = tmp / "stand.yaml"
    stand.write_text(f"""name: bench_highrate
devices:
  table: {{kind: turntable, plugin: sim}}
  imu: {{kind: imu, plugin: bench_six_axis, settings: {{dtype: "{dtype}"}}}}
""")
    proc = tmp / "procedure.yaml"
    points = ", ".join(f"{{inner: {k}}}" for k in range(SECONDS))
    proc.write_text(f"name: bench_highrate\nsteps:\n  - track: {{points: [{points}], frames: {BLOCK}}}\n")
    return proc, stand


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--dtype", choices=("f4", "f8"), default="f4")
    args = ap.parse_args()
    from metrostand.registry import Registry
    from metrostand.runlog import RunLogReader
    from metrostand.session import run_procedure

    dtype = f"<{args.dtype}"
    reg = Registry(extra_plugins=[_Bench])
    samples = SECONDS * int(RATE_HZ)
    walls, per_file, per_topic = [], [], []
    with tempfile.TemporaryDirectory() as tmpd:
        tmp = Path(tmpd)
        proc, stand = files(tmp, dtype)
        print(f"sensor: 1 kHz, 6 channels ({dtype}), {SECONDS} s of simulated time = {samples} samples, blocks of {BLOCK}")
        for i in range(args.runs):
            out = tmp / f"run{i}.mcap"
            t0 = time.perf_counter()
            result, _ = run_procedure(proc, stand, registry=reg, out=out, seed=i, echo=lambda s: None)
            walls.append(time.perf_counter() - t0)
            got = sum(len(r) for p in result.points for r in p.readings)
            assert got == samples, (got, samples)
            reader = RunLogReader(out)
            topic = sum(len(d) for t, _, d in reader.messages if t == "/sensor/imu/readings")  # uncompressed message bytes
            per_file.append(out.stat().st_size / samples)
            per_topic.append(topic / samples)
            print(f"run {i + 1}: {walls[-1]:.2f} s wall ({SECONDS / walls[-1]:.0f}x real time), log {out.stat().st_size / 1e6:.2f} MB: "
                  f"{per_file[-1]:.1f} B/sample in the file, {per_topic[-1]:.1f} B/sample readings messages before compression")
    med = statistics.median(walls)
    print(f"median: {med:.2f} s wall, {SECONDS / med:.0f}x real time (target >= 20x), {statistics.median(per_file):.1f} bytes per "
          f"sample in the file (target <= 64)")
    sys.stdout.flush()


if __name__ == "__main__":
    main()

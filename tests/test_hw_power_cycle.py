"""A Modbus TCP controller power-cycled during a run: a real pymodbus server in its own process, killed with
SIGKILL (and restarted on the same port) as a point begins.

The kill and the restart run in the run's own thread at ``point_begin`` (``run_emulated``'s point
actions), so the driver meets the dead or the new controller at a known request, whatever the timing:
restarted, the run goes on over a new connection (``reconnect`` events) and keeps every point; left
dead, the run stops with a one-line device fault, every completed point kept and the log closed, and
``--resume`` completes it once the controller is back. A connection the controller resets while a
request waits for its answer (``ConnectionResetError`` from the operating system, not a pymodbus
exception) is retried the same way.
"""
import os
import re
import signal
import socket
import subprocess
import sys
import threading
from pathlib import Path

import yaml

from metrostand.conformance import recording_context
from metrostand.conformance.runs import run_emulated
from metrostand.plugins.modbus_turntable.driver import ModbusTurntable
from metrostand.plugins.modbus_turntable.emulator import ModbusTurntableEmulator
from metrostand.runlog import RunLogReader

sys.path.insert(0, str(Path(__file__).parent))
from emulated_grid import FRAMES, GRID, POINTS, STANDS  # noqa: E402

AT = 4


class Controller:
    """``metrostand emulate modbus_turntable`` in its own process (speed and settle of emu_modbus.yaml)."""

    def __init__(self, tmp_path: Path):
        self.settings = tmp_path / "controller.yaml"
        self.settings.write_text(yaml.safe_dump({"speed": 20, "settle_s": 0.2}))
        self.port = 0
        self.proc: subprocess.Popen | None = None

    def start(self) -> None:
        self.proc = subprocess.Popen([sys.executable, "-m", "metrostand.cli", "emulate", "modbus_turntable", "--listen",
                                      f"127.0.0.1:{self.port}", "--settings", str(self.settings)],
                                     stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        banner = self.proc.stdout.readline()  # printed once the server listens
        m = re.search(r"'port': (\d+)", banner)
        assert m, banner + self.proc.stderr.read()
        self.port = int(m.group(1))

    def kill(self) -> None:
        os.kill(self.proc.pid, signal.SIGKILL)
        assert self.proc.wait(10) == -signal.SIGKILL
        self.proc.stdout.close()
        self.proc.stderr.close()

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.kill()


def _stand(tmp_path: Path, port: int) -> Path:
    """emu_modbus.yaml with the turntable on the external controller (the sensor then sees fixed angles); its 1 s
    reply timeouts kept (a freshly started controller on a loaded host may take a while to answer)."""
    data = yaml.safe_load((STANDS / "emu_modbus.yaml").read_text())
    table = data["devices"]["turntable"]["settings"]
    del table["emulator"]
    table.update(host="127.0.0.1", port=port)
    path = tmp_path / "stand.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def _setup(tmp_path):
    controller = Controller(tmp_path)
    controller.start()
    proc = tmp_path / "grid.yaml"
    proc.write_text(GRID)
    return controller, proc, _stand(tmp_path, controller.port)


def _points(path):
    reader = RunLogReader(path)
    assert not reader.truncated, reader.error
    return reader, reader.points()


def test_controller_power_cycled_during_a_run_is_survived(tmp_path):
    controller, proc, stand = _setup(tmp_path)

    def power_cycle(devices):
        controller.kill()
        controller.start()

    try:
        run = run_emulated(proc, stand, tmp_path / "run.mcap", at_point={AT: power_cycle})
    finally:
        controller.stop()
    assert run.fired == [AT] and run.error is None, run.error
    reader, points = _points(run.path)
    assert [p.seq for p in points] == list(range(POINTS))
    assert all(len(p.samples("spots")) == FRAMES for p in points)
    assert all(set(p.angles_deg) == {"outer", "middle", "inner"} for p in points)
    kinds = [e["kind"] for e in reader.iter_topic("/device/turntable/events")]
    assert "reconnect" in kinds, kinds


def test_controller_dead_aborts_cleanly_and_resume_completes(tmp_path):
    controller, proc, stand = _setup(tmp_path)
    try:
        run = run_emulated(proc, stand, tmp_path / "run.mcap", at_point={AT: lambda devices: controller.kill()})
        assert run.fired == [AT]
        assert run.error is not None and run.error.device == "turntable", run.error
        assert f"tcp 127.0.0.1:{controller.port}" in str(run.error) and "failed after 3 attempts" in str(run.error)
        reader, done = _points(run.path)
        assert [p.seq for p in done] == list(range(AT))
        events = list(reader.iter_topic("/procedure/events"))
        assert events[-1]["event"] == "teardown" and "fault" in [e["event"] for e in events]

        controller.start()  # back on the same port
        out = subprocess.run([sys.executable, "-m", "metrostand.cli", "run", str(proc), "--stand", str(stand),
                              "--resume", str(run.path), "--out", str(tmp_path / "resumed.mcap"), "--no-progress"],
                             capture_output=True, text=True, timeout=120)
    finally:
        controller.stop()
    assert out.returncode == 0 and "Traceback" not in out.stderr, out.stderr
    _, points = _points(tmp_path / "resumed.mcap")
    assert [p.seq for p in points] == list(range(POINTS))
    assert [p.angles_deg for p in points[:AT]] == [p.angles_deg for p in done]


class ResettingProxy:
    """A TCP front of a real emulator that resets (RST, SO_LINGER 0) its first ``resets`` connections once
    a request has arrived on them, without answering; later connections are relayed both ways."""

    def __init__(self, target_port: int, resets: int):
        self.target_port = target_port
        self.resets = resets
        self.sock = socket.create_server(("127.0.0.1", 0))
        self.port = self.sock.getsockname()[1]
        threading.Thread(target=self._accept, daemon=True).start()

    def _accept(self) -> None:
        while True:
            try:
                conn, _ = self.sock.accept()
            except OSError:
                return
            if self.resets:
                self.resets -= 1
                conn.recv(260)  # the request arrived: the controller goes down while the driver waits
                conn.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, b"\x01\x00\x00\x00\x00\x00\x00\x00")
                conn.close()
                continue
            up = socket.create_connection(("127.0.0.1", self.target_port))
            for a, b in ((conn, up), (up, conn)):
                threading.Thread(target=self._pipe, args=(a, b), daemon=True).start()

    @staticmethod
    def _pipe(a: socket.socket, b: socket.socket) -> None:
        try:
            while data := a.recv(4096):
                b.sendall(data)
        except OSError:
            pass
        finally:
            b.close()

    def close(self) -> None:
        self.sock.close()


def test_connection_reset_while_waiting_for_a_reply_is_retried():
    emu = ModbusTurntableEmulator({"speed": 20, "settle_s": 0.0})
    conn = emu.start("127.0.0.1:0")
    proxy = ResettingProxy(conn["port"], resets=1)
    ctx, events = recording_context("table")
    table = ModbusTurntable({"host": "127.0.0.1", "port": proxy.port, "timeout_s": 1.0}, ctx)
    try:
        assert table.identify().vendor == "Metrostand-emu"
        table.move_to({"outer": 1.5}).wait(10)
        assert abs(table.position()["outer"] - 1.5) < 1e-4
    finally:
        table.close()
        proxy.close()
        emu.stop()
    retries = [f for kind, f in events if kind == "retry"]
    assert len(retries) == 1 and "ConnectionResetError" in retries[0]["reason"], events

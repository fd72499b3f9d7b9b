"""it3gen monitor (hil/monitor.py, docs/monitor.md) against a fake radio bridge on a TCP socket.

The fake plays the bridge and the robot behind it: it sends the robot's payloads (TELEM, the answers to
commands) in RADIO_RECV frames, one per slot, TELEM's seq counting the telemetry payloads and an answer
carrying its command's seq (docs/protocol.md §9); it leaves some TELEMs out
(lost on the air), corrupts one's radio CRC, sends one serial frame with a bad CRC and BRIDGE_STATUS
frames; it answers each RADIO_SEND with a serial ACK and, after a delay, with the robot's ACK or
PARAM_DATA payload, for some commands only from their 2nd attempt on, for others never. It records
everything it did, and the monitor's counts are checked against that record.
"""

from __future__ import annotations

import csv
import io
import json
import os
import re
import signal
import socket
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from codegen import plots
from codegen.robot_sim import FAULT_BITS
from hil import monitor as M
from hil import protocol as P
from hil import radio as R

from conftest import ROOT, run_cli

IMAGE_DATA = bytes(range(40))                     # 40 data bytes: a 54-byte image, three PARAM_READ chunks


def make_image(data: bytes = IMAGE_DATA) -> bytes:
    body = M._IMAGE_HEADER.pack(b"IT3L", 1, 0, 0x12345678, len(data)) + data
    return body + struct.pack("<H", P.crc16(body))


def telem(i: int) -> R.Telem:
    """The i-th TELEM of the fake: every field a function of i."""
    return R.Telem(period=4 * i, r_um=1000 * i, y_um=1000 * i - 7, u_mN=-25 * i, e1hat_um=3 * i,
                   theta_a_max_f16=R.f16_bits(0.5 + i / 64), ja_hat_f16=R.f16_bits(2e-4 * i),
                   delta_hat_f16=R.f16_bits(1e-5 * i), rate=40 * i,
                   faults=0x08 if i >= 100 else 0, misses=i % 5)


class FakeBridge(threading.Thread):
    """The bridge and robot (module docstring); ``url`` to connect to; the record in its attributes."""

    def __init__(self, telems: int = 150, slot_s: float = 0.003, drop: frozenset = frozenset({20, 21, 90}),
                 corrupt: frozenset = frozenset({60}), bad_serial_at: int = 70, first_seq: int = 0xFFC0,
                 answer_from: dict | None = None, never: frozenset = frozenset(), delay_s: float = 0.02,
                 statuses: dict | None = None):
        super().__init__(daemon=True)
        self.server = socket.create_server(("127.0.0.1", 0))
        self.url = f"socket://127.0.0.1:{self.server.getsockname()[1]}"
        self.telems, self.slot_s, self.drop, self.corrupt = telems, slot_s, drop, corrupt
        self.bad_serial_at, self.robot_seq = bad_serial_at, first_seq
        self.answer_from = answer_from or {}       # message class -> the attempt answered first
        self.never, self.delay_s = never, delay_s
        self.statuses = statuses if statuses is not None else {
            0: P.BridgeStatus(0, 1, 0, 0, 0), 80: P.BridgeStatus(-2, 5000, 3, 17, 2)}
        self.image = make_image()
        self.staged = bytearray(len(self.image))
        # the record
        self.valid_sent = 0          # radio payloads sent intact
        self.lost = 0                # TELEM seqs that never arrived intact (dropped or corrupted)
        self.telem_sent: list[tuple[int, R.Telem]] = []
        self.attempts: dict[tuple[str, int], int] = {}       # (message class name, seq) -> RADIO_SEND frames
        self.sent_period: dict[tuple[str, int], int] = {}    # ... -> the TELEM period sent before its first
        self.period = 0
        self.answered: set[tuple[str, int]] = set()
        self.last_status: P.BridgeStatus | None = None
        self.connected = threading.Event()
        self.done = threading.Event()            # every TELEM sent
        self._answers: list[tuple[float, int, R.Message]] = []     # (due, the command's seq, answer)
        self._halt = threading.Event()

    def stop(self) -> None:
        self._halt.set()
        self.join(5)
        self.server.close()

    def _frame(self, type_: int, payload: bytes) -> None:
        self.conn.sendall(P.encode(P.Frame(type_, 0, payload)))

    def _robot_payload(self, msg: R.Message, seq: int | None = None, lost: bool = False,
                       corrupt: bool = False) -> None:
        """A TELEM (seq None: the next telemetry seq) or an answer (its command's seq)."""
        if seq is None:
            seq, self.robot_seq = self.robot_seq, (self.robot_seq + 1) & 0xFFFF
        if lost or corrupt:
            self.lost += 1
        if lost:
            return
        payload = bytearray(R.encode(seq, msg))
        if corrupt:
            payload[R.CRC_OFFSET] ^= 0xFF
        else:
            self.valid_sent += 1
            if isinstance(msg, R.Telem):
                self.telem_sent.append((seq, msg))
        self._frame(P.MsgType.RADIO_RECV, bytes(payload))

    def _command(self, payload: bytes) -> None:
        """A RADIO_SEND: the bridge's serial ACK, then the robot's answer (if it gets one) after the delay."""
        self._frame(P.MsgType.ACK, bytes([P.MsgType.RADIO_SEND, P.AckStatus.OK]))
        seq, msg = R.decode(payload)
        key = (type(msg).__name__, seq)
        self.attempts[key] = self.attempts.get(key, 0) + 1
        self.sent_period.setdefault(key, self.period)
        if type(msg) in self.never or self.attempts[key] < self.answer_from.get(type(msg), 1):
            return
        self.answered.add(key)
        if isinstance(msg, R.ParamRead):
            if msg.offset + msg.length <= len(self.image):
                answer = R.ParamData(msg.offset, self.image[msg.offset:msg.offset + msg.length])
            else:
                answer = R.Ack(msg.TYPE, seq, P.AckStatus.BAD_OFFSET)
        else:
            if isinstance(msg, R.ParamWrite):
                self.staged[msg.offset:msg.offset + len(msg.data)] = msg.data
            answer = R.Ack(msg.TYPE, seq, P.AckStatus.OK)
        self._answers.append((time.monotonic() + self.delay_s, seq, answer))

    def run(self) -> None:
        self.server.settimeout(10)
        self.conn, _ = self.server.accept()
        self.conn.settimeout(self.slot_s)
        self.connected.set()
        decoder = P.Decoder()
        i, next_slot = 0, time.monotonic()
        while not self._halt.is_set():
            try:
                data = self.conn.recv(4096)
                if not data:
                    break
                for frame in decoder.feed(data):
                    if frame.type == P.MsgType.RADIO_SEND:
                        self._command(frame.payload)
            except socket.timeout:
                pass
            except OSError:
                break
            now = time.monotonic()
            if now < next_slot:
                continue
            next_slot = now + self.slot_s
            due = [a for a in self._answers if a[0] <= now]
            if due:                                          # an answer takes the robot's next slot
                self._answers.remove(due[0])
                self._robot_payload(due[0][2], seq=due[0][1])
            elif i < self.telems:
                if i in self.statuses:
                    self.last_status = self.statuses[i]
                    self._frame(P.MsgType.BRIDGE_STATUS, P.pack_bridge_status(self.statuses[i]))
                if i == self.bad_serial_at:                  # a serial frame whose CRC is wrong
                    decoded = bytearray(P.decoded_bytes(P.Frame(P.MsgType.RADIO_RECV, 0, R.encode(0, telem(0)))))
                    decoded[-1] ^= 0x01
                    self.conn.sendall(P.cobs_encode(bytes(decoded)) + b"\x00")
                self._robot_payload(telem(i), lost=i in self.drop, corrupt=i in self.corrupt)
                self.period = telem(i).period
                i += 1
                if i == self.telems:
                    self.done.set()
        self.conn.close()


@pytest.fixture
def bridge(request):
    fakes = []

    def start(**kwargs) -> FakeBridge:
        fake = FakeBridge(**kwargs)
        fake.start()
        fakes.append(fake)
        return fake

    yield start
    for fake in fakes:
        fake.stop()


def read_csv(path: Path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


# ---------------------------------------------------------------- the Python API


def test_counts_telemetry_commands_and_files_match_the_fake(bridge, tmp_path):
    fake = bridge(answer_from={R.SetAmplitude: 2, R.ParamRead: 2, R.ParamCommit: 3})
    image_file = tmp_path / "new.bin"
    image_file.write_bytes(make_image(bytes(range(100, 130))))
    link = M.BridgeLink(fake.url)
    monitor = M.Monitor(link, ts=0.0025, out_dir=tmp_path, fault_bits=FAULT_BITS, status=None, first_seq=0xFFFE)
    commands = ["start", "amplitude=1.5", "param-read", f"param-write={image_file}", "commit"]
    s = monitor.run(3.0, commands)
    link.close()
    assert fake.done.is_set()

    # what arrived, against what the fake sent
    assert s["failed"] is None and s["stopped_by"] == "duration"
    assert s["frames"] == fake.valid_sent and s["telemetry_frames"] == len(fake.telem_sent)
    assert s["lost"] == fake.lost == 4                     # 3 dropped + 1 with a bad CRC
    assert s["crc_errors"] == 1 and s["invalid_payloads"] == 0 and s["seq_restarts"] == 0
    assert s["serial_errors"]["crc_errors"] == 1 and sum(s["serial_errors"].values()) == 1
    assert s["link_quality_overall"] == len(fake.telem_sent) / (len(fake.telem_sent) + 4)
    assert s["bridge"]["status"] == vars(fake.last_status) and s["bridge"]["radio_send_refused"] == {}

    # the commands: one entry per radio message, attempts as the fake counted them
    sent = [(e["type"], e["seq"]) for e in s["commands"]]
    assert [e["type"] for e in s["commands"]] == (["Start", "SetAmplitude"] + ["ParamRead"] * 3
                                                  + ["ParamWrite"] * 2 + ["ParamCommit"])
    assert [seq for _, seq in sent] == [(0xFFFE + k) & 0xFFFF for k in range(len(sent))]   # wraps at 65536
    assert {k: e["attempts"] for k, e in zip(sent, s["commands"])} == fake.attempts
    assert all(e["status"] == "ok" for e in s["commands"]) and set(sent) == fake.answered
    assert s["commands_sent"] == len(sent) == s["commands_acked"]
    assert s["retries"] == sum(n - 1 for n in fake.attempts.values())
    assert s["retries"] >= 1 + 3 + 2                       # amplitude 1, each read 1, commit 2 at least
    assert bytes(fake.staged[:44]) == image_file.read_bytes()

    # params.bin: the fake's image, read in a 12-byte header and 22-byte chunks
    assert (tmp_path / "params.bin").read_bytes() == fake.image
    assert s["param_read"] == {"bytes": len(fake.image), "file": "params.bin", "checksum_ok": True}

    # telemetry.csv: a row per TELEM that arrived, in SI units
    rows = read_csv(tmp_path / "telemetry.csv")
    assert list(rows[0]) == list(M.CSV_COLUMNS)
    assert len(rows) == len(fake.telem_sent) == s["telemetry_rows"] == 150 - 4
    for row, (seq, m) in zip(rows, fake.telem_sent):
        assert int(row["seq"]) == seq and int(row["period"]) == m.period
        assert float(row["t"]) == pytest.approx(m.period * 0.0025, rel=1e-12)
        assert float(row["r"]) == pytest.approx(m.r_um * 1e-6, rel=1e-12)
        assert float(row["y"]) == pytest.approx(m.y_um * 1e-6, rel=1e-12)
        assert float(row["u"]) == pytest.approx(m.u_mN * 1e-3, rel=1e-12)
        assert float(row["e1hat"]) == pytest.approx(m.e1hat_um * 1e-6, rel=1e-12)
        for name in ("theta_a_max", "ja_hat", "delta_hat"):
            assert float(row[name]) == R.f16_value(getattr(m, f"{name}_f16"))
        assert (int(row["rate"]), int(row["faults"]), int(row["misses"])) == (m.rate, m.faults, m.misses)
    assert s["last_faults"] == ["obstacle"]

    # monitor.json is the summary
    assert json.loads((tmp_path / "monitor.json").read_text()) == json.loads(json.dumps(s))
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]


class Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_the_status_line_on_a_terminal_is_rewritten_at_most_5_times_a_second(bridge):
    fake = bridge()
    stream = Terminal()
    link = M.BridgeLink(fake.url)
    M.Monitor(link, fault_bits=FAULT_BITS, status=stream).run(1.0)
    link.close()
    lines = stream.getvalue().split("\r")[1:]
    assert 3 <= len(lines) <= 6 and stream.getvalue().endswith("\n")
    assert re.fullmatch(r"monitor +[0-9.]+ s: \d+ frames, \d+ lost, link +[0-9.]+ %, faults obstacle *\n", lines[-1])


def test_link_quality_is_over_the_last_two_seconds():
    link = M.BridgeLink("loop://")
    monitor = M.Monitor(link, status=None)
    payload = lambda seq: R.encode(seq, telem(1))                     # noqa: E731
    monitor._radio_payload(payload(0xFFFE), now=100.0)
    monitor._radio_payload(payload(0x0002), now=100.5)               # wraps: 0xFFFF, 0, 1 lost
    assert (monitor.frames, monitor.lost) == (2, 3)
    assert monitor.link_quality(now=101.0) == 2 / 5
    monitor._radio_payload(payload(0x0003), now=102.4)
    assert monitor.link_quality(now=102.45) == 2 / 5                 # 100.0 has left the window
    assert monitor.link_quality(now=104.45) is None                  # nothing in the last 2 s
    monitor._radio_payload(payload(0x0001), now=105.0)               # back: the robot reset, nothing lost
    assert (monitor.lost, monitor.seq_restarts) == (3, 1)
    link.close()


def test_monitor_figure_has_a_row_per_fault_seen():
    columns = {name: [0.0, 0.1, 0.2] for name in M.CSV_COLUMNS}
    columns["faults"] = [0, 0x08, 0x0A]
    fig = plots.monitor_figure(columns, "test", FAULT_BITS)
    assert len(fig.axes) == 4
    assert [t.get_text() for t in fig.axes[3].get_yticklabels()] == ["range", "obstacle"]
    plots.monitor_figure(columns, "again", FAULT_BITS, fig)           # the live window's redraw
    assert len(fig.axes) == 4 and fig.axes[0].get_title() == "again"


def test_bridge_status_round_trip():
    status = P.BridgeStatus(-5, 0xFFFFFFFF, 1, 2, 0xFFFF)
    assert len(P.pack_bridge_status(status)) == 15
    assert P.unpack_bridge_status(P.pack_bridge_status(status)) == status
    with pytest.raises(ValueError):
        P.unpack_bridge_status(bytes(14))


def test_the_image_format_is_codegen_s():
    from codegen import image
    assert (M.IMAGE_MAGIC, M.IMAGE_VERSION, M.IMAGE_CRC_BYTES) == (image.MAGIC, image.VERSION, image.CRC_BYTES)


def test_fault_names_and_unnamed_bits():
    monitor = M.Monitor(M.BridgeLink("loop://"), fault_bits={"range": 0x02}, status=None)
    assert monitor.fault_names(0x0A) == ["range", "0x08"] and monitor.fault_names(0) == []


def test_image_problem_names_what_is_wrong():
    good = make_image()
    assert M.image_problem(good) is None
    assert "checksum" in M.image_problem(good[:-1] + bytes([good[-1] ^ 1]))
    assert "header says" in M.image_problem(good + b"\x00")
    assert "magic" in M.image_problem(b"XXXX" + good[4:])


# ---------------------------------------------------------------- the command line


def test_a_command_never_acknowledged_exits_1(bridge, tmp_path):
    fake = bridge(never=frozenset({R.Stop}))
    out = tmp_path / "out"
    done = run_cli("monitor", "--port", fake.url, "--duration", "1", "--command-timeout", "0.6",
                   "--command", "stop", "--command", "start", "--out", str(out), "--no-plot", "--quiet")
    assert done.returncode == 1, done.stderr
    assert done.stderr.strip().splitlines() == [
        "it3gen: error: --command stop: Stop was not acknowledged; not run: start"]
    s = json.loads((out / "monitor.json").read_text())
    (entry,) = s["commands"]
    assert entry["status"] == "timeout" and entry["attempts"] == fake.attempts[("Stop", entry["seq"])]
    assert 5 <= entry["attempts"] <= 7                       # every 100 ms for 0.6 s
    assert s["commands_acked"] == 0 and s["skipped"] == ["start"] and not (out / "monitor.png").exists()


def test_no_frame_at_all_exits_1(tmp_path):
    server = socket.create_server(("127.0.0.1", 0))            # a port that accepts and says nothing
    try:
        done = run_cli("monitor", "--port", f"socket://127.0.0.1:{server.getsockname()[1]}", "--duration", "0.5",
                       "--out", str(tmp_path / "out"), "--quiet")
    finally:
        server.close()
    assert done.returncode == 1
    assert "no radio payload from the robot arrived" in done.stderr and len(done.stderr.splitlines()) == 1
    assert json.loads((tmp_path / "out" / "monitor.json").read_text())["frames"] == 0


@pytest.mark.parametrize("args, names", [
    (["--port", "socket://127.0.0.1:1"], "--port: Could not open port socket://127.0.0.1:1"),
    (["--port", "/dev/it3gen-no-such-port"], "/dev/it3gen-no-such-port"),
    (["--port", "bogus://x"], "--port: cannot open 'bogus://x'"),
    (["--port", "loop://", "--command", "jump"], "--command: 'jump' is not a command"),
    (["--port", "loop://", "--command", "amplitude=9"], "--command: amplitude=9: the amplitude must be"),
    (["--port", "loop://", "--command", "param-write=/nonexistent.bin"], "cannot read /nonexistent.bin"),
])
def test_a_bad_port_or_command_exits_2_with_one_line(tmp_path, args, names):
    done = run_cli("monitor", *args, "--duration", "0.2", "--out", str(tmp_path / "out"))
    assert done.returncode == 2
    assert len(done.stderr.splitlines()) == 1 and done.stderr.startswith("it3gen: error: ") and names in done.stderr
    assert not (tmp_path / "out").exists()


def test_ctrl_c_ends_the_run_with_complete_files(bridge, tmp_path):
    fake = bridge(telems=100000)
    out = tmp_path / "out"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    env.pop("DISPLAY", None)
    proc = subprocess.Popen([sys.executable, "-m", "codegen", "monitor", "--port", fake.url, "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT, env=env)
    assert fake.connected.wait(30)
    deadline = time.monotonic() + 30
    while fake.valid_sent < 100 and time.monotonic() < deadline:
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=30)
    assert proc.returncode == 0, stderr
    s = json.loads((out / "monitor.json").read_text())
    assert s["stopped_by"] == "stop" and s["failed"] is None and s["frames"] >= 100
    rows = read_csv(out / "telemetry.csv")
    assert len(rows) == s["telemetry_rows"] and [float(r["t"]) for r in rows[:2]] == [0.0, 0.01]
    assert (out / "monitor.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not [p for p in out.iterdir() if p.name.endswith(".tmp")]
    assert "wrote" in stdout


def test_wait_counts_the_robots_time(bridge):
    """wait=S holds the next command until S s of TELEM's period * ts have passed (the robot's clock)."""
    fake = bridge(telems=120, drop=frozenset(), corrupt=frozenset(), bad_serial_at=-1)
    link = M.BridgeLink(fake.url)
    monitor = M.Monitor(link, ts=0.01, status=None)
    s = monitor.run(2.0, ["stop", "wait=0.5", "commit"])
    link.close()
    assert s["failed"] is None
    (stop_key, stop_at), (commit_key, commit_at) = sorted(fake.sent_period.items(), key=lambda kv: kv[1])
    assert stop_key[0] == "Stop" and commit_key[0] == "ParamCommit"
    # 0.5 s = 50 periods from the first TELEM after STOP's answer (which came 20 ms = ~7 slots = 28 periods late)
    assert 50 <= commit_at - stop_at <= 50 + 40

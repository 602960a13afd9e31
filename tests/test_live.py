"""The live meshcat view: its server listens on 127.0.0.1 only and is gone when the command ends,
also when the command is stopped by SIGTERM."""

import re
import signal
import subprocess
import sys
import time

import pytest


def _listeners(port: int) -> set[str]:
    """Addresses with a socket in LISTEN state on ``port`` (from /proc/net/tcp and tcp6)."""
    found = set()
    for table, family in (("/proc/net/tcp", 4), ("/proc/net/tcp6", 6)):
        try:
            lines = open(table).read().splitlines()[1:]
        except FileNotFoundError:
            continue
        for line in lines:
            local, state = line.split()[1], line.split()[3]
            address, hex_port = local.split(":")
            if state == "0A" and int(hex_port, 16) == port:
                if family == 4:
                    found.add(".".join(str(int(address[i:i + 2], 16)) for i in (6, 4, 2, 0)))
                else:
                    found.add("::" if int(address, 16) == 0 else address)
    return found


def _start(tmp_path, speed: str) -> tuple[subprocess.Popen, int]:
    experiment = tmp_path / "short.toml"
    experiment.write_text('extends = "panda-qp"\ncompare = []\n[run]\nt_max = 4.0\n')
    process = subprocess.Popen([sys.executable, "-m", "zoomvs", "run", str(experiment), "--view", "--speed", speed,
                                "--no-figures", "--quiet", "--out", str(tmp_path / "out")],
                               stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    deadline = time.time() + 120
    while time.time() < deadline:
        line = process.stdout.readline()
        match = re.search(r"meshcat live view: http://127\.0\.0\.1:(\d+)/static/", line)
        if match:
            return process, int(match.group(1))
        if not line and process.poll() is not None:
            break
    process.kill()
    pytest.fail("the live view never printed its address")


def _gone(port: int, timeout: float = 10.0) -> bool:
    deadline = time.time() + timeout
    while time.time() < deadline:
        if not _listeners(port):
            return True
        time.sleep(0.2)
    return False


def test_live_view_listens_on_loopback_only_and_stops_with_the_command(tmp_path):
    process, port = _start(tmp_path, "2")
    assert _listeners(port) == {"127.0.0.1"}
    assert process.wait(timeout=120) == 0
    assert _gone(port)
    assert (tmp_path / "out" / "short" / "log.npz").is_file()


def test_sigterm_stops_the_command_and_its_server(tmp_path):
    process, port = _start(tmp_path, "0.2")  # paced slowly: still running when the signal comes
    assert _listeners(port) == {"127.0.0.1"}
    process.send_signal(signal.SIGTERM)
    assert process.wait(timeout=30) == 128 + signal.SIGTERM
    assert _gone(port)

"""The live meshcat view: its server listens on 127.0.0.1 only and is gone when the command ends,
also when the command is stopped by SIGTERM or killed by SIGKILL."""

import json
import os
import re
import signal
import subprocess
import sys
import time

import pytest

pytestmark = pytest.mark.slow  # a meshcat server in a subprocess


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


def _children(pid: int) -> list[int]:
    """The child processes of ``pid`` (Linux /proc)."""
    try:
        return [int(child) for child in open(f"/proc/{pid}/task/{pid}/children").read().split()]
    except FileNotFoundError:
        return []


def _kill_servers(pids: list[int]) -> None:
    """SIGKILL those of ``pids`` that are still meshcat servers (clean-up after a failed test)."""
    for pid in pids:
        try:
            if b"zoomvs.meshcat_server" in open(f"/proc/{pid}/cmdline", "rb").read():
                os.kill(pid, signal.SIGKILL)
        except (FileNotFoundError, ProcessLookupError):
            pass


def test_sigkill_of_the_command_stops_its_server(tmp_path):
    """kill -9 gives the command no chance to stop the server: the server sees its parent die."""
    process, port = _start(tmp_path, "0.2")
    servers = _children(process.pid)
    try:
        assert _listeners(port) == {"127.0.0.1"}
        process.kill()
        process.wait(timeout=30)
        assert _gone(port, timeout=5.0)
    finally:
        _kill_servers(servers)


#: a parent that starts a server watching it, prints the server's pid and URLs, and waits to be killed
PARENT = ("import os, subprocess, sys, time; "
          "server = subprocess.Popen([sys.executable, '-c', sys.argv[1], '--parent', str(os.getpid())], "
          "stdout=subprocess.PIPE, text=True, start_new_session=True); "
          "print(server.pid, server.stdout.readline().strip(), flush=True); time.sleep(300)")
SERVERS = {
    "parent-death signal and watchdog": "import sys, zoomvs.meshcat_server as m; m.main(sys.argv[1:])",
    "watchdog alone": ("import sys, zoomvs.meshcat_server as m; m.set_parent_death_signal = lambda signum: False; "
                       "m.main(sys.argv[1:])"),
}


@pytest.mark.parametrize("server", SERVERS.values(), ids=SERVERS.keys())
def test_server_stops_when_its_parent_is_killed(server):
    parent = subprocess.Popen([sys.executable, "-c", PARENT, server], stdout=subprocess.PIPE, text=True)
    pid, urls = parent.stdout.readline().split(" ", 1)
    try:
        port = int(re.search(r":(\d+)/static/", json.loads(urls)["web_url"]).group(1))
        assert _listeners(port) == {"127.0.0.1"}
        parent.kill()
        parent.wait(timeout=30)
        assert _gone(port, timeout=5.0)
    finally:
        parent.kill()
        _kill_servers([int(pid)])


def test_server_whose_parent_is_already_gone_exits_at_once():
    """--parent names a process that is no longer the parent (it died before the server started): the
    race that the watchdog's first check closes."""
    gone = subprocess.Popen([sys.executable, "-c", "pass"])
    gone.wait()
    result = subprocess.run([sys.executable, "-m", "zoomvs.meshcat_server", "--parent", str(gone.pid)],
                            capture_output=True, timeout=30)
    assert result.returncode == -signal.SIGTERM

"""`zoomvs replay LOG --html FILE`: one standalone page, checked in a real headless Chromium.

Chromium is driven over the DevTools protocol on a pipe (``--remote-debugging-pipe``: no port, no
websocket library): the test opens the page from disk at two times, takes screenshots, and records every
request the page makes.
"""

from __future__ import annotations

import base64
import fcntl
import io
import json
import os
import re
import select
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from zoomvs import files
from zoomvs.cli import main
from zoomvs.replay import frame_indices
from zoomvs.runlog import load_run

SHORT_PANDA = 'extends = "panda-qp"\ncompare = []\n[run]\nt_max = 6.0\n'
WIDTH, HEIGHT = 1280, 800
CHROMIUM = next((shutil.which(name) for name in ("chromium", "chromium-browser", "google-chrome") if shutil.which(name)), None)


class DevTools:
    """A headless Chromium and one page of it, driven over ``--remote-debugging-pipe`` (fd 3: commands
    in, fd 4: replies and events out, each a JSON text ending in a NUL byte)."""

    def __init__(self, binary: str, profile: Path) -> None:
        to_browser, self._to_browser = os.pipe()
        self._from_browser, from_browser = os.pipe()
        flags = ["--headless", "--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync",
                 "--no-first-run", "--disable-quic", f"--user-data-dir={profile}", f"--window-size={WIDTH},{HEIGHT}",
                 "--remote-debugging-pipe", "about:blank"]
        # bash moves the browser's pipe ends to fds 3 and 4 (from fds above 9, so that none is 3 or 4)
        inner, outer = (fcntl.fcntl(fd, fcntl.F_DUPFD_CLOEXEC, 10) for fd in (to_browser, from_browser))
        script = f'exec "$@" 3<&{inner} 4>&{outer} {inner}<&- {outer}>&-'
        self.process = subprocess.Popen(["bash", "-c", script, "bash", binary, *flags], pass_fds=(inner, outer),
                                        stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        for fd in (to_browser, from_browser, inner, outer):
            os.close(fd)
        self._buffer, self._next_id, self.events = b"", 0, []
        try:
            target = self.call("Target.createTarget", url="about:blank")["targetId"]
            self.session = self.call("Target.attachToTarget", targetId=target, flatten=True)["sessionId"]
            for method in ("Network.enable", "Page.enable", "Runtime.enable"):
                self.call(method, session=True)
            self.call("Emulation.setDeviceMetricsOverride", session=True, width=WIDTH, height=HEIGHT,
                      deviceScaleFactor=1, mobile=False)
        except BaseException:
            self.close()
            raise

    def call(self, method: str, session: bool = False, timeout: float = 60.0, **params) -> dict:
        """Send one command and wait for its reply; events met meanwhile are kept in ``events``."""
        self._next_id += 1
        message = {"id": self._next_id, "method": method, "params": params}
        if session:
            message["sessionId"] = self.session
        os.write(self._to_browser, json.dumps(message).encode() + b"\0")
        deadline = time.monotonic() + timeout
        while True:
            reply = self._receive(deadline)
            if reply.get("id") == self._next_id:
                if "error" in reply:
                    raise RuntimeError(f"{method}: {reply['error']}")
                return reply["result"]
            self.events.append(reply)

    def _receive(self, deadline: float) -> dict:
        while b"\0" not in self._buffer:
            left = deadline - time.monotonic()
            if left <= 0 or not select.select([self._from_browser], [], [], left)[0]:
                raise TimeoutError("Chromium did not answer in time")
            chunk = os.read(self._from_browser, 1 << 20)
            if not chunk:
                raise RuntimeError("Chromium closed the DevTools pipe")
            self._buffer += chunk
        text, self._buffer = self._buffer.split(b"\0", 1)
        return json.loads(text)

    def evaluate(self, expression: str, timeout: float = 60.0):
        result = self.call("Runtime.evaluate", session=True, timeout=timeout, expression=expression,
                           returnByValue=True, awaitPromise=True)
        if "exceptionDetails" in result:
            raise RuntimeError(f"{expression}: {result['exceptionDetails']}")
        return result["result"].get("value")

    def open(self, url: str, timeout: float = 120.0) -> None:
        """Load ``url`` as a new document (not a same-document jump to another #t) and wait until the
        replay says it is ready and two more frames are drawn."""
        self.call("Page.navigate", session=True, url="about:blank")
        self.call("Page.navigate", session=True, url=url)
        deadline = time.monotonic() + timeout
        loaded = f"location.href === {json.dumps(url)} && !!(window.zoomvsReplay && (zoomvsReplay.ready || zoomvsReplay.error))"
        while not self._ready(loaded):
            if time.monotonic() > deadline:
                raise TimeoutError(f"{url} did not get ready")
            time.sleep(0.2)
        error = self.evaluate("window.zoomvsReplay.error")
        assert error is None, error
        self.frames(2)

    def _ready(self, expression: str) -> bool:
        try:
            return bool(self.evaluate(expression))
        except RuntimeError:  # the page's context was replaced while loading: ask again
            return False

    def frames(self, count: int) -> None:
        """Wait until the page has drawn ``count`` more animation frames."""
        self.evaluate(f"new Promise(done => {{ let n = {count}; const step = () => --n ? requestAnimationFrame(step) : done(); "
                      "requestAnimationFrame(step); })")

    def screenshot(self) -> np.ndarray:
        """The page as an RGB array, HEIGHT × WIDTH × 3."""
        png = base64.b64decode(self.call("Page.captureScreenshot", session=True, format="png")["data"])
        return np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)

    def close(self) -> None:
        try:
            self.call("Browser.close", timeout=10.0)
        except (RuntimeError, TimeoutError, OSError):
            pass
        try:
            self.process.wait(timeout=10.0)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait()
        os.close(self._to_browser)
        os.close(self._from_browser)


# --- fixtures -------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def panda_log(tmp_path_factory) -> Path:
    """A 6 s Panda QP run (the shipped panda-qp, cut short, no baseline)."""
    folder = tmp_path_factory.mktemp("run")
    experiment = folder / "short-panda.toml"
    experiment.write_text(SHORT_PANDA)
    assert main(["run", str(experiment), "--no-figures", "--quiet", "--out", str(folder)]) == 0
    return folder / "short-panda" / "log.npz"


@pytest.fixture(scope="module")
def panda_replay(panda_log, tmp_path_factory) -> Path:
    html = tmp_path_factory.mktemp("replay") / "replay.html"
    assert main(["replay", str(panda_log), "--html", str(html)]) == 0
    return html


@pytest.fixture(scope="module")
def browser(tmp_path_factory):
    if CHROMIUM is None:
        pytest.skip("no chromium binary on PATH (.ci/run installs Debian's chromium)")
    devtools = DevTools(CHROMIUM, tmp_path_factory.mktemp("chromium-profile"))
    yield devtools
    devtools.close()


# --- the page in Chromium -------------------------------------------------------------------------------

def _rect(browser: DevTools, expression: str) -> tuple[int, int, int, int]:
    """(x0, y0, x1, y1) in screenshot pixels of an element's bounding box."""
    box = browser.evaluate(f"(() => {{ const r = {expression}.getBoundingClientRect(); return [r.left, r.top, r.right, r.bottom]; }})()")
    return tuple(round(v) for v in box)


def _open_at(browser: DevTools, html: Path, t: float) -> np.ndarray:
    browser.open(f"{html.as_uri()}#t={t}")
    assert browser.evaluate("viewer.animator.playing") is False
    assert browser.evaluate("viewer.animator.time") == pytest.approx(t)
    return browser.screenshot()


def _colour_count(image: np.ndarray, rgb: tuple[int, int, int], tolerance: int = 24) -> int:
    return int(np.all(np.abs(image - np.array(rgb)) <= tolerance, axis=-1).sum())


def test_replay_page_in_chromium(browser, panda_replay):
    early = _open_at(browser, panda_replay, 0.0)
    browser.evaluate('viewer.scene_tree.find(["zoomvs", "robot"]).object.visible = false; viewer.set_dirty(); true')
    browser.frames(2)
    no_robot = browser.screenshot()
    panel = _rect(browser, 'document.getElementById("zoomvs-panel")')
    controls = _rect(browser, "viewer.gui.domElement")
    late = _open_at(browser, panda_replay, 5.5)

    area = np.ones((HEIGHT, WIDTH), dtype=bool)  # the 3D view: all but the image panel and the controls
    for x0, y0, x1, y1 in (panel, controls):
        area[max(y0, 0):y1, max(x0, 0):x1] = False

    # (a) the robot is drawn: hiding it changes a clear part of the 3D view
    robot = (np.abs(early - no_robot).sum(axis=-1) > 60) & area
    assert robot.sum() > 0.01 * area.sum(), f"robot covers only {robot.sum()} px"
    # (b) it moves: at 5.5 s a good part of the robot's pixels have changed
    moved = (np.abs(early - late).sum(axis=-1) > 60) & robot
    assert moved.sum() > 0.05 * robot.sum(), f"only {moved.sum()} of the robot's {robot.sum()} px changed"
    # (c) the panel draws the 12 current points (green) and the desired ones (cyan rings), at both times
    x0, y0, x1, y1 = panel
    for image in (early, late):
        crop = image[y0:y1, x0:x1]
        assert _colour_count(crop, (0x33, 0xDD, 0x66)) > 12 * 15
        assert _colour_count(crop, (0x33, 0xDD, 0xFF)) > 12 * 10
    assert np.abs(early[y0:y1, x0:x1] - late[y0:y1, x0:x1]).sum(axis=-1).astype(bool).sum() > 500

    # (d) nothing but the file itself and inline data: no network, no websocket, no script error
    requested = [e["params"]["request"]["url"] for e in browser.events if e.get("method") == "Network.requestWillBeSent"]
    assert requested and all(url.split(":", 1)[0] in ("file", "data", "blob", "about") for url in requested), requested
    assert not [e for e in browser.events if e.get("method") == "Network.webSocketCreated"]
    assert not [e["params"] for e in browser.events if e.get("method") == "Runtime.exceptionThrown"]


# --- the file -------------------------------------------------------------------------------------------

def test_replay_is_one_small_self_contained_file(panda_replay, capsys):
    text = panda_replay.read_text(encoding="utf-8")
    assert panda_replay.stat().st_size < 15e6
    assert sorted(p.name for p in panda_replay.parent.iterdir()) == ["replay.html"]  # no temporary left
    # the only web address in the page is an XML namespace name, which is never fetched, and the viewer
    # never opens its websocket
    urls = set(re.findall(r"https?://[^\s\"'<>)]+", text))
    assert urls <= {"http://www.w3.org/1999/xhtml"}, urls
    assert "viewer.connect(" not in text
    assert not re.search(r"<(script|link|img|iframe)[^>]+(src|href)=", text)


def test_frames_are_subsampled_to_the_requested_rate():
    t = np.round(np.arange(0, 6.005, 0.01), 2)
    index = frame_indices(t, 25.0)
    assert index[0] == 0 and index[-1] == len(t) - 1
    assert np.allclose(np.diff(t[index])[:-1], 0.04)


# --- bad input ------------------------------------------------------------------------------------------

def _bad_logs(folder: Path, good: Path) -> dict[str, tuple[Path, str]]:
    """name -> (file, text the error must contain)."""
    text = folder / "notes.npz"
    text.write_text("not a run log\n")
    other = folder / "other.npz"
    np.savez(other, x=np.zeros(3))
    truncated = folder / "truncated.npz"
    truncated.write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    future = folder / "future.npz"
    with np.load(good) as data:
        arrays = {name: data[name] for name in data.files}
    meta = json.loads(str(arrays["meta"]))
    meta["version"] = 99
    np.savez_compressed(future, **{**arrays, "meta": np.array(json.dumps(meta))})
    return {"text": (text, "not a readable zoomvs run log"), "npz without meta": (other, "not a zoomvs run log"),
            "truncated": (truncated, "not a readable zoomvs run log"), "future version": (future, "version 99 is not supported")}


def test_bad_logs_give_one_line_and_no_file(panda_log, tmp_path, capsys):
    for name, (path, message) in _bad_logs(tmp_path, panda_log).items():
        html = tmp_path / f"{path.stem}.html"
        assert main(["replay", str(path), "--html", str(html)]) == 2, name
        err = capsys.readouterr().err.strip()
        assert err.startswith("zoomvs: error: ") and len(err.splitlines()) == 1, (name, err)
        assert message in err, (name, err)
        assert not html.exists(), name
    assert not list(tmp_path.glob(".*.tmp"))


def test_live_replay_serves_on_loopback_until_sigterm(panda_log):
    """``zoomvs replay LOG`` (no --html) serves the animated scene on 127.0.0.1 until stopped."""
    import signal
    import sys

    from test_live import _gone, _listeners

    process = subprocess.Popen([sys.executable, "-m", "zoomvs", "replay", str(panda_log)], stdout=subprocess.PIPE,
                               stderr=subprocess.STDOUT, text=True)
    line = ""
    for _ in range(50):
        line = process.stdout.readline()
        if "meshcat replay:" in line or not line:
            break
    match = re.search(r"http://127\.0\.0\.1:(\d+)/static/", line)
    assert match, line
    port = int(match.group(1))
    assert _listeners(port) == {"127.0.0.1"}
    process.send_signal(signal.SIGTERM)
    assert process.wait(timeout=30) == 128 + signal.SIGTERM
    assert _gone(port)


def test_replay_needs_a_positive_fps(panda_log, tmp_path, capsys):
    assert main(["replay", str(panda_log), "--html", str(tmp_path / "r.html"), "--fps", "0"]) == 2
    assert "--fps must be a number of frames per second of simulated time in (0, 200] (got 0)" in capsys.readouterr().err
    assert not (tmp_path / "r.html").exists()


# --- killed writers leave nothing -----------------------------------------------------------------------

#: writes 64 MiB through atomic_write, slowly; says when a few MiB are written; argv: target, kind
SLOW_WRITER = """
import os, sys, time
from zoomvs.files import atomic_write
if sys.argv[2] == "named":
    del os.O_TMPFILE  # as on a file system or an OS without it
with atomic_write(sys.argv[1]) as handle:
    for i in range(1024):
        handle.write(os.urandom(1 << 16))
        if i == 64:
            handle.flush()
            print("writing", flush=True)
        time.sleep(0.005)
"""


def _temporaries(folder: Path) -> list[str]:
    return sorted(path.name for path in folder.glob(".*.tmp"))


@pytest.mark.parametrize("kind", ["anonymous", "named"])
def test_sigkill_in_the_middle_of_an_atomic_write(tmp_path, kind):
    """The target keeps its previous complete version; an anonymous (O_TMPFILE) temporary vanishes with
    its writer, a named one (the fallback) is removed by the next write of the same target."""
    if kind == "anonymous" and files._open_anonymous(tmp_path) is None:
        pytest.skip("no O_TMPFILE on this file system")
    target = tmp_path / "big.bin"
    target.write_bytes(b"previous complete version")
    writer = subprocess.Popen([sys.executable, "-c", SLOW_WRITER, str(target), kind], stdout=subprocess.PIPE, text=True)
    assert writer.stdout.readline() == "writing\n"
    named = _temporaries(tmp_path)
    writer.kill()
    writer.wait()
    assert target.read_bytes() == b"previous complete version"
    if kind == "anonymous":
        assert named == [] and _temporaries(tmp_path) == []
    else:
        assert len(named) == 1 and named[0].startswith(f".big.bin.{writer.pid}@")
        assert (tmp_path / named[0]).stat().st_size > 4 << 20
        files.write_text(target, "next version")
        assert _temporaries(tmp_path) == [] and target.read_text() == "next version"


def test_sigterm_while_run_writes_the_replay_page_leaves_no_temporary(tmp_path):
    """SIGTERM lands while ``zoomvs run --replay`` has the page open for writing (seen in /proc)."""
    if files._open_anonymous(tmp_path) is None:
        pytest.skip("no O_TMPFILE on this file system: a named temporary stays until the next write")
    experiment = tmp_path / "short-panda.toml"
    experiment.write_text(SHORT_PANDA)
    pages = tmp_path / "pages"
    pages.mkdir()
    process = subprocess.Popen([sys.executable, "-m", "zoomvs", "run", str(experiment), "--no-figures", "--quiet",
                                "--out", str(tmp_path / "out"), "--replay", str(pages / "page.html")])
    log = tmp_path / "out" / "short-panda" / "log.npz"
    while process.poll() is None and not (log.exists() and _writes_in(process.pid, pages)):
        time.sleep(0.0005)
    process.send_signal(signal.SIGTERM)
    assert process.wait(timeout=60) == 128 + signal.SIGTERM, "the run ended before the page was being written"
    assert list(pages.iterdir()) == []
    load_run(log)  # written whole before the page


def _writes_in(pid: int, folder: Path) -> bool:
    """Whether process ``pid`` has a file of ``folder`` open (an anonymous one reads 'folder/#inode (deleted)')."""
    try:
        descriptors = os.listdir(f"/proc/{pid}/fd")
    except FileNotFoundError:
        return False
    for fd in descriptors:
        try:
            if os.readlink(f"/proc/{pid}/fd/{fd}").startswith(f"{folder}/"):
                return True
        except FileNotFoundError:
            continue
    return False

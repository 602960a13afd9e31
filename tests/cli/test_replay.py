"""`zoomvs replay LOG --html FILE`: one standalone page, checked in a real headless Chromium: a run
with its baseline (``compare-<controller>/log.npz`` beside its log) as a ghost, and a run alone.

Chromium is driven over the DevTools protocol on a pipe (``--remote-debugging-pipe``: no port, no
websocket library): the test opens the page from disk at two times, takes screenshots, reads the scene's
transforms, and records every request the page makes.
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
from zoomvs.replay import baseline_logs, frame_indices, record_runs, scene_commands

pytestmark = pytest.mark.slow  # whole runs, and the page in a headless browser
from zoomvs.report import COLORS
from zoomvs.runlog import load_run

SHORT_PANDA = 'extends = "panda-qp"\ncompare = []\n[run]\nt_max = 6.0\n'
#: the main job's experiment with its baseline (compare = ["pseudo-inverse"]), cut short: the QP turns
#: the camera with every point in view, the pseudo-inverse law loses points from the image
SHORT_LENS_LIMIT = 'extends = "panda-qp-lens-limit"\n[run]\nt_max = 6.0\n'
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
    """A 6 s Panda QP run (the shipped panda-qp-lens-limit, cut short) and, beside it, its pseudo-inverse
    baseline."""
    folder = tmp_path_factory.mktemp("run")
    experiment = folder / "short-lens-limit.toml"
    experiment.write_text(SHORT_LENS_LIMIT)
    assert main(["run", str(experiment), "--no-figures", "--quiet", "--out", str(folder)]) == 0
    return folder / "short-lens-limit" / "log.npz"


@pytest.fixture(scope="module")
def baseline_log(panda_log) -> Path:
    """The baseline's log: a run log with no compare-* folder beside it."""
    return panda_log.parent / "compare-pseudo-inverse" / "log.npz"


@pytest.fixture(scope="module")
def panda_replay(panda_log, tmp_path_factory) -> Path:
    """The page of the QP run and its baseline."""
    html = tmp_path_factory.mktemp("replay") / "replay.html"
    assert main(["replay", str(panda_log), "--html", str(html)]) == 0
    return html


@pytest.fixture(scope="module")
def single_replay(baseline_log, tmp_path_factory) -> Path:
    """The page of a run alone."""
    html = tmp_path_factory.mktemp("single") / "replay.html"
    assert main(["replay", str(baseline_log), "--html", str(html)]) == 0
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


def _rgb(colour: str) -> tuple[int, int, int]:
    return tuple(int(colour[i:i + 2], 16) for i in (1, 3, 5))


def _no_network(browser: DevTools) -> None:
    """Nothing but the file itself and inline data: no network, no websocket, no script error."""
    requested = [e["params"]["request"]["url"] for e in browser.events if e.get("method") == "Network.requestWillBeSent"]
    assert requested and all(url.split(":", 1)[0] in ("file", "data", "blob", "about") for url in requested), requested
    assert not [e for e in browser.events if e.get("method") == "Network.webSocketCreated"]
    assert not [e["params"] for e in browser.events if e.get("method") == "Runtime.exceptionThrown"]


#: per run key: the world matrices of its robot links and its camera, and how many meshes its robot draws
POSES = """(() => {
  const out = {};
  for (const run of RUNS.runs) {
    const at = (path) => { const o = viewer.scene_tree.find(["zoomvs", run.key, ...path]).object; o.updateMatrixWorld(true); return Array.from(o.matrixWorld.elements); };
    let meshes = 0;
    viewer.scene_tree.find(["zoomvs", run.key, "robot"]).object.traverse((o) => { if (o.isMesh && o.geometry.attributes.position.count > 0) meshes++; });
    out[run.key] = { links: Object.fromEntries(run.links.map((name) => [name, at(["robot", name])])), camera: at(["camera"]), meshes };
  }
  return out;
})()"""


def _hide(browser: DevTools, *paths: list[str]) -> np.ndarray:
    """A screenshot with the scene nodes at ``paths`` hidden, then shown again."""
    def show(shown: bool) -> None:
        for path in paths:
            browser.evaluate(f"viewer.scene_tree.find({json.dumps(path)}).object.visible = {json.dumps(shown)}; true")
        browser.evaluate("viewer.set_dirty(); true")
        browser.frames(2)

    show(False)
    image = browser.screenshot()
    show(True)
    return image


def _view_area(browser: DevTools) -> np.ndarray:
    """The 3D view's pixels: all but the legend, the camera panels and the controls."""
    area = np.ones((HEIGHT, WIDTH), dtype=bool)
    for element in ('document.getElementById("zoomvs-legend")', 'document.getElementById("zoomvs-panels")',
                    "viewer.gui.domElement"):
        x0, y0, x1, y1 = _rect(browser, element)
        area[max(y0, 0):y1, max(x0, 0):x1] = False
    return area


def test_both_controllers_in_one_page(browser, panda_log, baseline_log, panda_replay):
    """The QP run solid, its pseudo-inverse baseline as a ghost: both robots drawn, both move, each with
    its camera panel under its outcome and duration; the legends; no meshcat grid or axes."""
    summaries = {key: load_run(log)[2]["summary"] for key, log in (("qp", panda_log), ("pseudo-inverse", baseline_log))}
    early = _open_at(browser, panda_replay, 2.0)
    assert browser.evaluate("zoomvsReplay.runs") == ["qp", "pseudo-inverse"]
    poses_early = browser.evaluate(POSES)
    area = _view_area(browser)
    # drawn: hiding the run's robot changes a clear part of the 3D view; the ghost's, with the run's hidden
    # (where the two coincide, the ghost is behind)
    robot = {key: ["zoomvs", key, "robot"] for key in ("qp", "pseudo-inverse")}
    ghost_alone = _hide(browser, robot["qp"])
    for key, shown, hidden in (("qp", early, ghost_alone), ("pseudo-inverse", ghost_alone, _hide(browser, *robot.values()))):
        assert poses_early[key]["meshes"] >= 11, key
        drawn = (np.abs(shown - hidden).sum(axis=-1) > 30) & area
        assert drawn.sum() > 0.01 * area.sum(), f"{key}: its robot covers only {drawn.sum()} px"
    panels = {key: _rect(browser, f'document.getElementById("zoomvs-panel-{key}")') for key in ("qp", "pseudo-inverse")}
    texts = {key: browser.evaluate(f'document.getElementById("zoomvs-panel-{key}").innerText') for key in panels}
    legend = browser.evaluate('document.getElementById("zoomvs-legend").innerText')
    panel_legend = browser.evaluate('document.getElementById("zoomvs-panel-legend").innerText')
    hidden_meshcat = browser.evaluate('["Grid", "Axes"].map((name) => viewer.scene_tree.find([name]).object.visible)')
    floor = browser.evaluate('(() => { const box = new MeshCat.THREE.Box3().setFromObject(viewer.scene_tree.find(["zoomvs", "floor"]).object); return [box.min.y, box.max.y]; })()')
    late = _open_at(browser, panda_replay, 5.5)
    poses_late = browser.evaluate(POSES)

    # both robots and cameras move: every run's hand and camera are elsewhere at 5.5 s than at 2 s
    for key in ("qp", "pseudo-inverse"):
        early_pose, late_pose = poses_early[key], poses_late[key]
        for a, b in ((early_pose["camera"], late_pose["camera"]), (early_pose["links"]["panda_hand_0"], late_pose["links"]["panda_hand_0"])):
            assert np.abs(np.subtract(a, b)).max() > 1e-3, key
    # the two runs differ: the ghost is not the run drawn twice
    assert np.abs(np.subtract(poses_early["qp"]["camera"], poses_early["pseudo-inverse"]["camera"])).max() > 1e-3

    # each panel: its run's outcome and duration from the log's summary, its current points in its colour
    for key, summary in summaries.items():
        assert f"{summary['outcome']}, {summary['time_s']:.2f} s" in texts[key], texts[key]
        x0, y0, x1, y1 = panels[key]
        for image in (early, late):
            assert _colour_count(image[y0:y1, x0:x1], _rgb(COLORS[key])) > 12 * 15, key
        assert _colour_count(early[y0:y1, x0:x1], _rgb(COLORS["desired"])) > 12 * 10, key  # later, points cover them
    # the legends say what each frustum, robot and colour is
    for text in ("qp camera now", "pseudo-inverse camera now", "goal camera: the desired view", "robot: qp",
                 "ghost robot: pseudo-inverse", "target point in the qp camera's image", "target point outside its image",
                 "floor (z = 0.00 m)"):
        assert text in legend, (text, legend)
    for text in ("current point, in the image", "current point, outside the image", "desired point", "δ_min = 40 px margin"):
        assert text in panel_legend, (text, panel_legend)
    # meshcat's grid and axes are hidden; the floor grid lies flat at the robot's base (three.js y is up)
    assert hidden_meshcat == [False, False]
    assert floor == pytest.approx([0.0, 0.0], abs=1e-6)

    # the toggle hides the ghost run; the targets can show what the baseline's camera sees
    browser.evaluate('document.getElementById("zoomvs-show-pseudo-inverse").click(); true')
    assert browser.evaluate('viewer.scene_tree.find(["zoomvs", "pseudo-inverse"]).object.visible') is False
    browser.evaluate('document.getElementById("zoomvs-targets-pseudo-inverse").click(); true')
    assert browser.evaluate('[viewer.scene_tree.find(["zoomvs", "pseudo-inverse"]).object.visible, '
                            'viewer.scene_tree.find(["zoomvs", "pseudo-inverse", "points"]).object.visible, '
                            'viewer.scene_tree.find(["zoomvs", "qp", "points"]).object.visible]') == [True, True, False]
    _no_network(browser)


def test_a_run_alone_in_chromium(browser, single_replay):
    """A log with no compare-* folder beside it: one robot, one panel, as before."""
    early = _open_at(browser, single_replay, 0.0)
    assert browser.evaluate("zoomvsReplay.runs") == ["pseudo-inverse"]
    no_robot = _hide(browser, ["zoomvs", "pseudo-inverse", "robot"])
    area = _view_area(browser)
    panel = _rect(browser, 'document.getElementById("zoomvs-panel-pseudo-inverse")')
    legend = browser.evaluate('document.getElementById("zoomvs-legend").innerText')
    late = _open_at(browser, single_replay, 5.5)

    # (a) the robot is drawn: hiding it changes a clear part of the 3D view
    robot = (np.abs(early - no_robot).sum(axis=-1) > 60) & area
    assert robot.sum() > 0.005 * area.sum(), f"robot covers only {robot.sum()} px"
    # (b) it moves: at 5.5 s a good part of the robot's pixels have changed
    moved = (np.abs(early - late).sum(axis=-1) > 60) & robot
    assert moved.sum() > 0.05 * robot.sum(), f"only {moved.sum()} of the robot's {robot.sum()} px changed"
    # (c) the panel draws the 12 current points (the controller's colour) and the desired ones, at both times
    x0, y0, x1, y1 = panel
    for image in (early, late):
        assert _colour_count(image[y0:y1, x0:x1], _rgb(COLORS["pseudo-inverse"])) > 12 * 15
    assert _colour_count(early[y0:y1, x0:x1], _rgb(COLORS["desired"])) > 12 * 10
    assert np.abs(early[y0:y1, x0:x1] - late[y0:y1, x0:x1]).sum(axis=-1).astype(bool).sum() > 500
    assert "ghost" not in legend and "robot: pseudo-inverse" in legend
    _no_network(browser)


# --- the file -------------------------------------------------------------------------------------------

def test_replay_is_one_small_self_contained_file(panda_replay, single_replay, capsys):
    text = panda_replay.read_text(encoding="utf-8")
    assert panda_replay.stat().st_size < 15e6
    # the ghost robot is drawn with the run's meshes: they are in the page once
    assert panda_replay.stat().st_size < 1.2 * single_replay.stat().st_size
    assert sorted(p.name for p in panda_replay.parent.iterdir()) == ["replay.html"]  # no temporary left
    # the only web addresses in the page are XML namespace names, which are never fetched, and the
    # viewer never opens its websocket
    urls = set(re.findall(r"https?://[^\s\"'<>)]+", text))
    assert urls <= {"http://www.w3.org/1999/xhtml", "http://www.w3.org/2000/svg"}, urls
    assert "viewer.connect(" not in text
    assert not re.search(r"<(script|link|img|iframe)[^>]+(src|href)=", text)


def test_baselines_are_the_compare_folders_beside_the_log(panda_log, baseline_log):
    assert baseline_logs(panda_log) == [baseline_log]
    assert baseline_logs(baseline_log) == []
    recordings = record_runs([panda_log, baseline_log], 25.0)
    assert [(r.key, r.ghost) for r in recordings] == [("qp", False), ("pseudo-inverse", True)]
    meshes = [c for c in scene_commands(recordings) if c["type"] == "set_object" and c["object"]["object"]["type"] == "_meshfile_object"]
    assert len(meshes) == len(recordings[0].links) and all(c["path"].startswith("/zoomvs/qp/robot/") for c in meshes)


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


def test_a_bad_baseline_log_is_named(baseline_log, tmp_path, capsys):
    """A compare-*/log.npz beside the log that is not a run log: one line naming it, no page."""
    run = tmp_path / "run"
    (run / "compare-qp").mkdir(parents=True)
    (run / "log.npz").write_bytes(baseline_log.read_bytes())
    (run / "compare-qp" / "log.npz").write_text("not a run log\n")
    html = tmp_path / "page.html"
    assert main(["replay", str(run / "log.npz"), "--html", str(html)]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"zoomvs: error: {run / 'compare-qp' / 'log.npz'}: not a readable zoomvs run log (not an npz archive)"
    assert not html.exists()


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

"""The live meshcat view: a loopback-only server process for the duration of one command.

:class:`MeshcatServer` starts ``python -m zoomvs.meshcat_server`` in its own process group, reads its
URLs, and on exit (normal, exception, Ctrl-C, or SIGTERM turned into SystemExit by the CLI) terminates
the whole group and waits for it, so no server is left behind on its ports. If the command is killed
outright (SIGKILL), the server ends by itself: it watches its parent (``--parent``).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np

from .errors import ConfigError, ZoomvsError
from .geometry import points_in_frame
from .signals import raise_on_sigterm


class ViewerError(ZoomvsError):
    """The meshcat server could not be started."""


class MeshcatServer:
    """The server process, started from the calling thread (Linux ends the server with that thread)."""

    def __init__(self, timeout: float = 20.0) -> None:
        self.timeout = timeout
        self.process: subprocess.Popen | None = None
        self.zmq_url = self.web_url = ""

    def __enter__(self) -> MeshcatServer:
        command = [sys.executable, "-m", "zoomvs.meshcat_server", "--parent", str(os.getpid())]
        self.process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
                                        start_new_session=True)
        line = self.process.stdout.readline()
        try:
            urls = json.loads(line)
        except json.JSONDecodeError:
            self.close()
            raise ViewerError(f"the meshcat server did not start (it printed {line.strip()!r})") from None
        self.zmq_url, self.web_url = urls["zmq_url"], urls["web_url"]
        return self

    def close(self) -> None:
        if self.process is None or self.process.poll() is not None:
            return
        try:
            os.killpg(self.process.pid, signal.SIGTERM)
            self.process.wait(timeout=self.timeout)
        except subprocess.TimeoutExpired:
            os.killpg(self.process.pid, signal.SIGKILL)
            self.process.wait()
        except ProcessLookupError:
            pass

    def __exit__(self, *exc) -> None:
        self.close()


def check_speed(speed: float) -> float:
    """``speed`` if it is a pace for the live view (a finite number ≥ 0), else :class:`ConfigError`."""
    if not 0 <= speed < float("inf"):  # also refuses NaN
        raise ConfigError(f"--speed must be a finite number ≥ 0 (× real time; 0: as fast as possible), got {speed:g}")
    return speed


class LiveView:
    """Stream a run to meshcat while it is simulated, paced to ``speed`` × real time (0: as fast as it
    goes). The scene is the replay's (:mod:`zoomvs.replay`): robot, camera body and frustum, target
    points coloured inside/outside the image, the camera trail and the goal camera."""

    def __init__(self, scenario, speed: float = 1.0, fps: float = 25.0) -> None:
        self.scenario, self.speed, self.fps = scenario, check_speed(speed), fps
        self.every = max(1, int(round(1.0 / (fps * scenario.dt))))
        self.server = MeshcatServer()
        self.trail: list[np.ndarray] = []

    def __enter__(self) -> LiveView:
        import meshcat

        from .replay import Recording, link_placements, robot_visuals, scene_commands
        from .runlog import scenario_meta

        self.server.__enter__()
        try:
            self.vis = meshcat.Visualizer(zmq_url=self.server.zmq_url)
            sc = self.scenario
            plant = sc.make_plant()
            meta = scenario_meta(sc)
            self.model = self.visual = None
            links, poses = [], np.zeros((1, 0, 4, 4))
            if sc.robot is not None:
                self.model, self.visual = robot_visuals(meta["plant"], sc.robot.model.nq)
                links, poses = list(self.visual.geometryObjects), link_placements(self.model, self.visual, plant.q[None])
            p0 = sc.camera.project(points_in_frame(plant.X_WC, sc.points_W), plant.f)[:, :2]
            first = Recording(t=np.zeros(1), X_WC=plant.X_WC[None], f=np.array([plant.f]), p=p0[None],
                              p_star=sc.desired_image()[:, :2], camera=sc.camera, meta=meta, fps=self.fps,
                              links=links, link_poses=poses, controller=sc.controller.name, key=sc.controller.name)
            self.links = links
            self.key, self.colour = first.key, int(first.colour[1:], 16)
            for command in scene_commands([first]):
                self.vis.window.send(_Lowered(command))
            self.start = time.perf_counter()
            print(f"meshcat live view: {self.server.web_url} (served on 127.0.0.1 until the command ends)", flush=True)
            return self
        except BaseException:  # SIGTERM (SystemExit) may come as soon as the address is out: __exit__ will not run
            self.server.close()
            raise

    def on_step(self, k: int, plant, p: np.ndarray) -> None:
        """Draw every ``every``-th step and sleep to keep the pace."""
        if k % self.every:
            return
        import meshcat.geometry as mg
        from meshcat.commands import SetObject, SetProperty, SetTransform

        from .replay import _path, frustum_scale, link_placements

        sc, send, key = self.scenario, self.vis.window.send, self.key
        send(SetTransform(plant.X_WC, _path(key, "camera")))
        send(SetTransform(np.diag([*frustum_scale(sc.f_goal, plant.f), 1.0]), _path(key, "camera", "frustum")))
        if self.links:
            for geometry, X in zip(self.links, link_placements(self.model, self.visual, plant.q[None])[0], strict=True):
                send(SetTransform(X, _path(key, "robot", geometry.name)))
        for i, shown in enumerate(sc.camera.inside(p)):
            send(SetProperty("visible", bool(shown), _path(key, "points", i, "inside")))
            send(SetProperty("visible", not shown, _path(key, "points", i, "outside")))
        self.trail.append(plant.X_WC[:3, 3].copy())
        if len(self.trail) % max(1, int(self.fps)) == 0:
            trail = mg.PointsGeometry(np.array(self.trail).T.astype(np.float32))
            send(SetObject(mg.Line(trail, mg.LineBasicMaterial(color=self.colour)), path=_path(key, "trail")))
        if self.speed > 0:
            ahead = k * sc.dt / self.speed - (time.perf_counter() - self.start)
            if ahead > 0:
                time.sleep(ahead)

    def __exit__(self, *exc) -> None:
        self.server.close()


class _Lowered:
    """A command already lowered to its dict (meshcat's window.send wants an object with lower())."""

    def __init__(self, command: dict) -> None:
        self.command = command

    def lower(self) -> dict:
        return self.command


def serve_replay(log_path: str, fps: float = 25.0) -> None:
    """Play a run log in meshcat with its animation controls (play, pause, scrub), on a loopback-only
    server, until Ctrl-C or SIGTERM."""
    import meshcat

    from .replay import animation_command, record, scene_commands

    recording = record(log_path, fps)  # checks the log before any server starts
    raise_on_sigterm()
    with MeshcatServer() as server:
        vis = meshcat.Visualizer(zmq_url=server.zmq_url)
        for command in scene_commands([recording]):
            vis.window.send(_Lowered(command))
        vis.window.send(_Lowered(animation_command([recording])))
        print(f"meshcat replay: {server.web_url} (served on 127.0.0.1; Ctrl-C to stop)", flush=True)
        try:
            while server.process.poll() is None:
                time.sleep(0.5)
        except KeyboardInterrupt:
            pass

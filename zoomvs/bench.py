"""``zoomvs bench paper|panda``: per-step timing of the control step on the states of a recorded run,
and (paper) the wall time of whole runs. Figures are medians and p90 over many repetitions, printed;
never a test.

The states (camera pose or joint positions, focal length) of one simulation are replayed in a loop,
so every part is timed on realistic inputs: kinematics (arm), features and Jacobians, depth update,
controller (for the QP: assembly and solve separately), and the whole step. A QP controller's step
(assembly and every stage) is also timed on the same states in each form — strict and weighted
priorities, each with the fast paths and through qpsolvers only (``plain``: stage 2 through the SVD's
null space, the reference of the fast paths) — in turn at every step, so that their ratios are measured in
one process, with the share of steps whose stage 2 decoupled (closed form, :func:`.control.qp._decoupled_stage`).

The whole step is the public :meth:`Servo.step` (:class:`ServoStep`), on the run's frames, timed beside the parts.
``zoomvs bench panda --against pink`` and ``zoomvs bench paper --against corke`` (the ``bench`` extra) time
it against an anchor's step in the same process, in interleaved
rounds in a shuffled order, and print the ratio of the medians (:func:`bench_against`): pink's
differential IK on the same Panda (:class:`PinkStep`) and Corke's machinevision-toolbox IBVS on the
paper's scene (:class:`CorkeStep`). Absolute times depend on the machine and its load; the ratios are
the figures to quote.
"""

from __future__ import annotations

import dataclasses
import importlib
import importlib.metadata
import time
import warnings
from pathlib import Path

import numpy as np
import qpsolvers

from .config import load_experiment
from .control import QPError, solve
from .depth import DepthObservation
from .errors import ZoomvsError
from .sensing import Frame
from .servo import Servo
from .simulation import observe, simulate, step_input


def _stats(samples_s: np.ndarray) -> str:
    us = np.asarray(samples_s) * 1e6
    return f"median {np.median(us):8.1f} µs   p90 {np.percentile(us, 90):8.1f} µs"


def _qp_forms(controller) -> dict:
    """The QP step (assembly, then every stage) of ``controller`` in each form, by label."""
    forms = {}
    for priority in ("strict", "weighted"):
        form = dataclasses.replace(controller, priority=priority)
        forms[priority] = form.solve
        forms[f"{priority}, plain"] = lambda inp, form=form: form.solve(inp, plain=True)
    return forms


class ServoStep:
    """The public :meth:`Servo.step` — the call a user's loop makes — on the frames of a recorded run of
    ``experiment`` (simulated once here): at step k the frame the run's camera delivered (the true pixels,
    n×2 as a camera's detector gives them, NaN rows for the points outside the image; sensing without
    noise or latency), the focal length and, for an arm, the joint positions, from which the servo
    computes J_cam with Pinocchio and the motion of the step before. ``step(0)`` starts a new servo
    (untimed), as the replay wraps to the run's start."""

    def __init__(self, experiment: str):
        self.sc = sc = load_experiment(experiment).scenario
        self.log = log = simulate(sc).log
        self.q = log.q if log.q.shape[1] else [None] * len(log.t)
        self.f = [float(f) for f in log.f]
        self.J_cam = None if sc.robot is not None else sc.make_plant().camera_jacobian()
        self.frames = []
        for k in range(len(log.t)):  # n×2 pixels, as a camera's detector gives them
            p = np.array(log.p[k], dtype=float)
            p[~sc.camera.inside(p)] = np.nan
            self.frames.append(Frame(p, self.f[k], k, log.eps_true[k]))
        self.servo = None

    def __len__(self) -> int:
        return len(self.frames)

    def step(self, k: int) -> float:
        """Servo.step at frame k; its duration (s)."""
        if k == 0:
            self.servo = Servo.from_scenario(self.sc, self.J_cam)
        frame, f, q, clock = self.frames[k], self.f[k], self.q[k], time.perf_counter
        start = clock()
        self.servo.step(frame, f, q=q)
        return clock() - start


class ControlStep:
    """The parts of the control step of ``experiment`` on the recorded states of one of its runs (simulated once here).

    ``step(k)`` sets the plant to the recorded state k (camera pose or joint positions, focal length), then
    observes (features and Jacobians), updates the depth estimate and runs the controller (for the QP:
    assembly and solve), as a run's step does; the rates the depth update reads are those of the previous
    call (none at k = 0). With ``split`` the QP's stage 1 is also built on its own first, to time the
    assembly apart (the solve builds it again). Returns the clock readings (t0 before the plant, t1 after
    it, t2 after the features, t3 after the depth update, t_in after the controller's input, t4 after the
    separate build (= t_in without ``split``), t5 after the controller's command, the QP's decoded with
    its diagnostics as in a run), the controller's input and, for a QP,
    the problem of its stage 1."""

    def __init__(self, experiment: str):
        self.sc = sc = load_experiment(experiment).scenario
        self.log = simulate(sc).log
        self.space = sc.space
        self.s_star = self.space.features(sc.desired_image(), sc.desired_intrinsics())
        self.plant, self.estimator = sc.make_plant(), sc.make_estimator()
        self.is_qp = sc.controller.name == "qp"
        self.arm = self.log.q.shape[1] > 0
        self.prev = None

    def __len__(self) -> int:
        return len(self.log.t)

    def step(self, k: int, split: bool = False) -> tuple[tuple[float, ...], object, object]:
        sc, log, space, plant, clock = self.sc, self.log, self.space, self.plant, time.perf_counter
        if k == 0:
            self.prev = None
        prev = self.prev
        t0 = clock()
        plant.set_state(log.q[k] if self.arm else log.X_WC[k], float(log.f[k]))
        t1 = clock()
        obs = observe(sc, plant, self.s_star)
        s_tilde = obs.s_tilde
        t2 = clock()
        eps_true = log.eps_true[k]
        depth_obs = DepthObservation(s_tilde=s_tilde, eps_true=eps_true) if prev is None else DepthObservation(
            s_tilde=s_tilde, eps_true=eps_true, s_rate=space.error(obs.lin.s, prev[0]) / sc.dt, regressor=prev[1],
            known_rate=prev[2], dt=sc.dt)
        eps = self.estimator.update(depth_obs)
        t3 = clock()
        inp = step_input(sc, plant, obs, s_tilde, eps)
        t_in = clock()
        problem = None
        if self.is_qp:
            if split:
                sc.controller.build(inp)
            t4 = clock()
            problem, x = sc.controller.solve(inp)[:2]  # builds stage 1 (again, with split), then solves both stages
            cmd = sc.controller.decode(x, inp, problem)
        else:
            t4 = t_in
            cmd = sc.controller.command(inp)
        t5 = clock()
        twist = inp.J_cam @ cmd.qdot
        self.prev = (obs.lin.s, obs.lin.regressor(twist[:3]), obs.lin.J_R @ twist[3:] + obs.lin.s_f * cmd.f_rate)
        return (t0, t1, t2, t3, t_in, t4, t5), inp, problem


def time_control_step(experiment: str, steps: int = 5000) -> tuple[dict[str, np.ndarray], list, dict[str, np.ndarray], tuple[int, int]]:
    """Replay the recorded states of one run ``steps`` times in total and time each part of the step.
    Returns the samples per part, the QP problems met (for the per-solver comparison), for a QP
    controller the samples of its step in each form (:func:`_qp_forms`; empty otherwise) and, under strict
    priorities, (steps whose stage 2 decoupled, steps sampled) over the same sampled steps as the problems."""
    replay = ControlStep(experiment)
    sc, is_qp = replay.sc, replay.is_qp
    names = ["kinematics", "features+jacobians", "depth update"] + (["qp assembly", "qp solve"] if is_qp else ["control law"])
    parts = {name: np.empty(steps) for name in names + ["parts together", "Servo.step"]}
    servo = ServoStep(experiment)
    forms = _qp_forms(sc.controller) if is_qp else {}
    labels = list(forms)
    form_samples = {label: np.empty(steps) for label in labels}
    problems, clock = [], time.perf_counter
    decoupled = sampled = 0
    for i in range(steps):
        (t0, t1, t2, t3, t_in, t4, t5), inp, problem = replay.step(i % len(replay), split=True)
        if is_qp:
            if i % 10 == 0:
                problems.append(problem)
                if sc.controller.priority == "strict":
                    x1 = solve(problem, sc.controller.solvers)[0]
                    decoupled += sc.controller.decoupled_stage(problem, x1, inp) is not None
                    sampled += 1
            for j in range(len(labels)):  # each form in turn, starting with another one at every step
                label = labels[(i + j) % len(labels)]
                start = clock()
                forms[label](inp)
                form_samples[label][i] = clock() - start
        parts["kinematics"][i] = t1 - t0
        parts["features+jacobians"][i] = (t2 - t1) + (t_in - t3)  # with the controller's input (Ĵ, J_p, δ)
        parts["depth update"][i] = t3 - t2
        if is_qp:
            parts["qp assembly"][i] = t4 - t_in  # stage 1's build
            parts["qp solve"][i] = t5 - t4  # the controller's whole command: stage 1's build, both stages, decode
        else:
            parts["control law"][i] = t5 - t4
        parts["parts together"][i] = (t5 - t0) - (t4 - t_in)  # with one build, as in a run
        parts["Servo.step"][i] = servo.step(i % len(servo))  # the whole step as a user's loop calls it
    return parts, problems, form_samples, (decoupled, sampled)


def _print_parts(experiment: str, parts: dict[str, np.ndarray]) -> None:
    print(f"{experiment}: one control step over {len(parts['Servo.step'])} steps (states replayed from a recorded run; "
          f"the parts by a replay of the step's pieces, then the public Servo.step on the run's frames)")
    for name, samples in parts.items():
        print(f"  {name:20s} {_stats(samples)}")


def _print_forms(experiment: str, forms: dict[str, np.ndarray], decoupled: tuple[int, int]) -> None:
    print(f"{experiment}: the QP step (assembly and every stage) on the same states in each form "
          f"(plain: every solve through qpsolvers, stage 2 through the SVD's null space); stage 2 decoupled "
          f"(closed form) on {decoupled[0]} of {decoupled[1]} sampled steps")
    for label, samples in forms.items():
        print(f"  {label:20s} {_stats(samples)}")
    median = {label: np.median(samples) for label, samples in forms.items()}
    print(f"  strict ÷ weighted: {median['strict'] / median['weighted']:.2f} (medians); strict ÷ weighted, plain: "
          f"{median['strict'] / median['weighted, plain']:.2f}; strict, plain ÷ strict: "
          f"{median['strict, plain'] / median['strict']:.2f}")


def bench_solvers(problems: list, label: str) -> None:
    """Solve the same QP problems with every installed solver (and daqp through qpsolvers, plain): time,
    failures and worst violation."""
    print(f"{label}: each installed QP solver on the same {len(problems)} problems")
    runs = [(name, False) for name in sorted(qpsolvers.available_solvers)]
    if "daqp" in qpsolvers.available_solvers:
        runs.insert(1 + runs.index(("daqp", False)), ("daqp", True))
    for name, plain in runs:
        times, failures, worst = [], 0, 0.0
        for problem in problems:
            start = time.perf_counter()
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    x = solve(problem, (name,), tolerance=np.inf, plain=plain)[0]
            except QPError:
                failures += 1
                continue
            times.append(time.perf_counter() - start)
            worst = max(worst, problem.violation(x))
        timing = _stats(np.array(times)) if times else "no solution"
        print(f"  {name + (', plain' if plain else ''):12s} {timing}   failures {failures}   worst constraint violation {worst:.1e}")


def bench_paper(steps: int = 5000, repeats: int = 7) -> None:
    for experiment in ("paper-sim2", "paper-sim2-moment"):
        _print_parts(experiment, time_control_step(experiment, steps)[0])
    sc = load_experiment("paper-sim2").scenario
    walls, n_steps = [], 0
    for _ in range(repeats):
        run = simulate(sc)
        walls.append(run.wall_time)
        n_steps = len(run.log.t)
    walls = np.array(walls)
    print(f"paper-sim2: whole simulation ({n_steps} steps, plant and logging included) over {repeats} runs: "
          f"median {np.median(walls):.3f} s   p90 {np.percentile(walls, 90):.3f} s   "
          f"({np.median(walls) / n_steps * 1e6:.0f} µs per step; the paper reports 21.82 s in MATLAB)")


def bench_panda(steps: int = 5000, repeats: int = 0) -> None:
    for experiment in ("panda-qp-lens-limit", "ur5-qp-outside"):
        parts, problems, forms, decoupled = time_control_step(experiment, steps)
        _print_parts(experiment, parts)
        _print_forms(experiment, forms, decoupled)
        bench_solvers(problems, experiment)


#: The anchors of ``zoomvs bench TARGET --against ANCHOR``: (target, experiment, the package, its module)
ANCHORS = {"pink": ("panda", "panda-qp-lens-limit", "pin-pink", "pink"),
           "corke": ("paper", "paper-sim2", "machinevision-toolbox-python", "machinevisiontoolbox")}


def check_anchor(target: str, anchor: str) -> None:
    """Raise a ZoomvsError unless ``anchor`` is compared on ``target`` and its package is installed."""
    if anchor not in ANCHORS:
        raise ZoomvsError(f"--against takes one of {', '.join(ANCHORS)} (got {anchor!r})")
    expected, _, package, module = ANCHORS[anchor]
    if target != expected:
        raise ZoomvsError(f"--against {anchor} is compared on 'zoomvs bench {expected}', not on 'zoomvs bench {target}'")
    try:
        importlib.import_module(module)
    except ImportError:
        raise ZoomvsError(f"--against {anchor} needs the package {package}: pip install 'zoomvs[bench]'") from None


class PinkStep:
    """pink's differential IK step on the same Panda (a copy of the model zoomvs's plant uses): a
    FrameTask on ``panda_hand`` towards the hand's pose at the end of the recorded run,
    ``solve_ik(configuration, [task], dt, solver="daqp", damping=1e-8)`` with pink's default limits
    (configuration and velocity), then ``configuration.integrate_inplace``. ``reset()`` returns to the
    run's start configuration. The Tikhonov damping is raised from pink's default 1e-12: with one 6-D task
    on the 7-joint arm the Hessian JᵀJ has rank 6, and at 1e-12 daqp fails on some steps (16 of the first
    600 from this start); at 1e-8, on none."""

    def __init__(self, replay: ServoStep):
        import pink
        import pinocchio as pin

        self.pink, self.dt = pink, replay.sc.dt
        self.model = pin.Model(replay.sc.robot.model)
        self.q0 = np.array(replay.log.q[0], dtype=float)
        goal = self.model.createData()
        pin.framesForwardKinematics(self.model, goal, np.array(replay.log.q[-1], dtype=float))
        self.task = pink.FrameTask("panda_hand", position_cost=1.0, orientation_cost=1.0)
        self.task.set_target(pin.SE3(goal.oMf[self.model.getFrameId("panda_hand")]))
        self.tasks = [self.task]
        self.label = f"pink {_version('pin-pink')} solve_ik (FrameTask, daqp) + integrate_inplace"
        self.reset()

    def reset(self) -> None:
        self.configuration = self.pink.Configuration(self.model, self.model.createData(), self.q0)

    def step(self) -> None:
        v = self.pink.solve_ik(self.configuration, self.tasks, self.dt, solver="daqp", damping=1e-8)
        self.configuration.integrate_inplace(v, self.dt)


class CorkeStep:
    """Corke's machinevision-toolbox ``IBVS.step`` (graphics off) on the paper's scene: its points, a
    CentralCamera with zoomvs's pixel size, principal point, image size and the start focal length, from
    the start pose to the desired image at the goal pose seen by that camera, exact depths (``depth=None``),
    gain λ = the run's gain × dt per step. ``reset()`` returns to the start pose (and empties the history
    that ``step`` appends to)."""

    def __init__(self, replay: ServoStep):
        from machinevisiontoolbox import IBVS, CentralCamera
        from spatialmath import SE3

        sc = replay.sc
        cam = sc.camera
        camera = CentralCamera(f=sc.f_start, rho=(1.0 / cam.ku, 1.0 / cam.kv), pp=(cam.u0, cam.v0),
                               imagesize=(int(cam.width), int(cam.height)), pose=SE3(sc.X_start))
        gain = sc.controller.gain.value  # paper-sim2: a fixed gain
        self.ibvs = IBVS(camera, P=np.asarray(sc.points_W, dtype=float).T, pose_0=SE3(sc.X_start),
                         pose_d=SE3(sc.X_goal).inv(), lmbda=gain * sc.dt, eterm=0.0, graphics=False)
        self.t = 0
        self.label = (f"machinevision-toolbox {_version('machinevision-toolbox-python')} IBVS.step "
                      f"({len(sc.points_W)} points, graphics off)")
        self.reset()

    def reset(self) -> None:
        self.ibvs.init()
        self.t = 0

    def step(self) -> None:
        self.ibvs.step(self.t)
        self.t += 1


def bench_against(target: str, anchor: str, steps: int = 5000, rounds: int = 30, seed: int = 0) -> dict:
    """The zoomvs control step of the target's experiment against the anchor's step, in one process:
    ``rounds`` rounds, each a block of about steps/rounds zoomvs steps and a block of as many anchor steps
    in an order shuffled by a seeded numpy Generator; every step timed. The zoomvs step is the public
    :meth:`Servo.step` (:class:`ServoStep`: kinematics, features and Jacobians, depth update, the controller's
    input, assembly and solve, the servo's bookkeeping), on the run's frames in turn; the anchor steps its own
    servo from the same start, both going back to the start when the replay wraps. Prints and returns
    the medians, p90s, the ratio of the medians and the 10–90 % range of the per-round ratios."""
    check_anchor(target, anchor)
    experiment = ANCHORS[anchor][1]
    replay = ServoStep(experiment)
    other = PinkStep(replay) if anchor == "pink" else CorkeStep(replay)
    block = max(1, -(-steps // rounds))
    clock, n = time.perf_counter, len(replay)
    position = {"zoomvs": 0, anchor: 0}  # the step of each in its period of n steps

    zoomvs_step = replay.step

    def anchor_step(k: int) -> float:
        if k == 0:
            other.reset()  # untimed
        start = clock()
        other.step()
        return clock() - start

    steppers = {"zoomvs": zoomvs_step, anchor: anchor_step}

    def run(name: str, out: np.ndarray) -> None:
        for i in range(len(out)):
            out[i] = steppers[name](position[name])
            position[name] = (position[name] + 1) % n

    for name in steppers:  # first calls (caches, lazy imports) untimed, then both start again
        run(name, np.empty(min(block, 200)))
        position[name] = 0
    rng = np.random.default_rng(seed)
    samples = {name: np.empty((rounds, block)) for name in steppers}
    for r in range(rounds):
        for name in rng.permutation(list(steppers)):
            run(str(name), samples[str(name)][r])
    ours, theirs = samples["zoomvs"], samples[anchor]
    per_round = np.median(ours, axis=1) / np.median(theirs, axis=1)
    ratio = float(np.median(ours) / np.median(theirs))
    lo, hi = np.percentile(per_round, [10, 90])
    ours_label = f"zoomvs Servo.step ({replay.sc.controller.name}, {experiment})"
    print(f"{experiment} against {anchor}: {rounds} rounds of {block} zoomvs steps and {block} {anchor} steps each, "
          f"in an order shuffled per round (seed {seed}), in one process")
    print(f"  {ours_label:64s} {_stats(ours)}")
    print(f"  {other.label:64s} {_stats(theirs)}")
    print(f"  zoomvs ÷ {anchor}: {ratio:.2f} (ratio of the medians); per-round ratios of the medians, 10–90 %: {lo:.2f}–{hi:.2f}")
    return {"zoomvs": ours.ravel(), anchor: theirs.ravel(), "ratio": ratio, "per_round": per_round}


def _version(package: str) -> str:
    try:
        return importlib.metadata.version(package)
    except importlib.metadata.PackageNotFoundError:
        return "?"


def bench_sweep(name: str = "ablation-visibility", starts: int = 4, workers: int = 0) -> None:
    """Runs per second of a fixed sweep (its first ``starts`` starts) inline (1 process) and on ``workers``
    local processes (default: all cores), the parallel efficiency (runs/s on k ÷ (k × runs/s on 1)),
    measured in one call, and the time the whole sweep would take at the measured rate."""
    import os
    import tempfile
    from concurrent.futures import ProcessPoolExecutor

    from .sweep import InlineExecutor, load_sweep, run_sweep, same_runs

    k = workers or os.cpu_count() or 1
    full = load_sweep(name)
    sweep = load_sweep(name, count=starts)
    distinct = sum(1 for variant, first in same_runs(sweep).items() if variant == first)
    runs = distinct * starts  # variants that give the same runs run once
    rates = {}
    for label, make in (("1 process", InlineExecutor), (f"{k} processes", lambda: ProcessPoolExecutor(k))):
        with tempfile.TemporaryDirectory() as out, make() as executor:
            start = time.perf_counter()
            run_sweep(sweep, executor, Path(out), progress=False)
            rates[label] = runs / (time.perf_counter() - start)
        print(f"{name} ({runs} runs): {label}: {rates[label]:.2f} runs/s")
    efficiency = rates[f"{k} processes"] / (k * rates["1 process"])
    print(f"parallel efficiency on {k} processes: {efficiency:.2f}")
    total = distinct * len(full.starts)
    print(f"projected: the whole {name} ({len(full.starts)} starts, {total} runs) in "
          f"{total / rates[f'{k} processes'] / 60:.1f} min on {k} processes")

"""The ``zoomvs`` command: run experiments, list them, benchmark the control step.

Every error that bad input can cause is printed as one line ``zoomvs: error: …`` with exit status 2.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path
from typing import Any

from . import catalog
from .errors import ZoomvsError
from .signals import raise_on_sigterm

Settings = dict[str, dict[str, Any]]  #: experiment keys set from the command line: section -> key -> value
GROUPS = {"paper": "the paper's simulations 1–3 in every feature space, and the f0 = 20 mm stress start"}


def _run_one(name: str, out_dir: Path, figures: bool, quiet: bool, view: float | None = None,
             replay: str | None = None, overrides: Settings | None = None) -> tuple[dict, dict | None]:
    """Run an experiment (and the controllers it compares with), write logs, report and figures; with
    ``view`` (a speed) show it live in meshcat, with ``replay`` write a standalone replay page (of every
    controller run); ``overrides`` (section -> key -> value) replace keys of every run's experiment."""
    from .config import load_experiment
    from .metrics import summarize
    from .report import side_by_side, summary_lines, write_figures, write_run_report
    from .runlog import save_run
    from .simulation import simulate

    experiment = load_experiment(name, overrides=overrides)
    _make_folder(out_dir)
    if view is None:
        run = simulate(experiment.scenario)
    else:
        from .live import LiveView

        with LiveView(experiment.scenario, speed=view) as live:
            run = simulate(experiment.scenario, on_step=live.on_step)
    summary = summarize(run)
    save_run(out_dir / "log.npz", run, summary)
    comparisons = []
    for other in experiment.compare:
        other_run = simulate(load_experiment(name, controller=other, overrides=overrides).scenario)
        other_summary = summarize(other_run)
        folder = f"compare-{other}"
        save_run(out_dir / folder / "log.npz", other_run, other_summary)
        if figures:
            write_figures(other_run, out_dir / folder / "figures")
        comparisons.append((other_summary, folder))
    if replay is not None:  # after the compare-*/log.npz logs are saved: the page shows them beside the run
        from .replay import write_replay

        page = write_replay(out_dir / "log.npz", replay)
        if not quiet:
            print(f"replay        {page.path} ({page.size / 1e6:.1f} MB): open it in a browser; add #t=SECONDS to start paused there")
    set_keys = set_text(overrides)
    if figures:
        write_run_report(run, summary, experiment.paper, out_dir, comparisons=comparisons, set_keys=set_keys)
    if not quiet:
        print("\n".join(summary_lines(summary, experiment.paper)))
        if set_keys:
            print(f"keys set      {set_keys} (over the experiment file's)")
        if comparisons:
            print("\n" + side_by_side([summary] + [s for s, _ in comparisons]))
        print(f"wrote         {out_dir / 'log.npz'}" + (f", {out_dir / 'report.md'}, {out_dir / 'figures'}/" if figures else ""))
        print()
    return summary, experiment.paper


def set_text(overrides: Settings | None) -> str:
    """The keys set from the command line, as the options that set them (``--set run.t_max=5 …``)."""
    return " ".join(f"--set {section}.{key}={json.dumps(value)}" for section, values in (overrides or {}).items()
                    for key, value in values.items())


def _make_folder(path: Path) -> None:
    """Create an output folder before any work, or raise a ZoomvsError naming it."""
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ZoomvsError(f"cannot create the output folder {path}: {exc.strerror}") from None


def cmd_run(args: argparse.Namespace) -> int:
    from .live import check_speed

    out = Path(args.out)
    check_speed(args.speed)
    _check_name(args.experiment, "experiment")
    from .config import SCHEMA
    from .schema import check_settings

    overrides = check_settings(_overrides(args.set), SCHEMA, "--set")  # messages name --set, not the file
    if args.experiment in GROUPS and (args.view or args.replay):
        raise ZoomvsError(f"--view and --replay take one experiment, not the group {args.experiment!r}")
    if args.experiment in GROUPS:
        from .files import write_text
        from .report import comparison_table

        rows = [_run_one(n, out / args.experiment / n, not args.no_figures, args.quiet, overrides=overrides)
                for n in _group(args.experiment)]
        table = comparison_table(rows)
        path = out / args.experiment / "comparison.md"
        write_text(path, f"# zoomvs: {GROUPS[args.experiment]}\n\n{table}\n")
        print(table)
        print(f"\nwrote {path}")
        return 0
    if args.replay is not None:
        from .replay import check_page_path

        check_page_path(args.replay, "--replay")  # before the run, not after it
    name = Path(args.experiment).stem
    _run_one(args.experiment, out / name, not args.no_figures, args.quiet, view=args.speed if args.view else None,
             replay=args.replay, overrides=overrides)
    return 0


def _group(group: str) -> list[str]:
    """The shipped experiments of a group (their ``group`` key, inherited through ``extends``)."""
    return [name for name in catalog.names(catalog.EXPERIMENTS)
            if catalog.read_experiment(catalog.folder(catalog.EXPERIMENTS) / f"{name}.toml").get("group") == group]


def _check_name(name: str, kind: str) -> None:
    """A ZoomvsError if ``name`` is neither a file path nor a shipped ``kind`` ("experiment": an experiment or
    a group; "sweep"), listing what there is (and which command runs it, if it is the other kind)."""
    if catalog.is_path(name):
        return
    experiments, sweeps = catalog.names(catalog.EXPERIMENTS), catalog.names(catalog.EXPERIMENTS, "sweeps")
    runnable = [*experiments, *GROUPS] if kind == "experiment" else sweeps
    if name in runnable:
        return
    if kind == "experiment" and name in sweeps:
        raise ZoomvsError(f"{name!r} is a sweep, not an experiment: run it with zoomvs sweep {name}")
    if kind == "sweep" and name in [*experiments, *GROUPS]:
        what = "a group of experiments" if name in GROUPS else "an experiment"
        raise ZoomvsError(f"{name!r} is {what}, not a sweep: run it with zoomvs run {name}")
    if kind == "sweep":
        raise ZoomvsError(f"unknown sweep {name!r}; sweeps: {', '.join(sweeps)}")
    raise ZoomvsError(f"unknown experiment {name!r}; experiments: {', '.join(experiments)}; groups: {', '.join(GROUPS)}; "
                      f"sweeps (zoomvs sweep NAME): {', '.join(sweeps)}")


def _overrides(settings: list[tuple[str, str, Any]]) -> Settings:
    """The ``--set SECTION.KEY=VALUE`` options as section -> key -> value (a later one wins)."""
    overrides: Settings = {}
    for section, key, value in settings:
        overrides.setdefault(section, {})[key] = value
    return overrides


def cmd_list(args: argparse.Namespace) -> int:
    """The shipped experiments, groups and sweeps, read from their TOML files (no model is built)."""
    shipped = catalog.folder(catalog.EXPERIMENTS)
    experiments, sweeps = catalog.names(catalog.EXPERIMENTS), catalog.names(catalog.EXPERIMENTS, "sweeps")
    width = max(map(len, [*GROUPS, *experiments, *sweeps]))
    for group, text in GROUPS.items():
        print(f"{group:{width}s}  (group) {text}")
    for name in experiments:
        print(f"{name:{width}s}  {catalog.read_experiment(shipped / f'{name}.toml').get('description', '')}")
    for name in sweeps:
        variants, starts, bases = catalog.sweep_outline(shipped / "sweeps" / f"{name}.toml")
        print(f"{name:{width}s}  (sweep) {variants} variants × {starts} starts on {', '.join(bases)}")
    return 0


def cmd_bench(args: argparse.Namespace) -> int:
    from .bench import bench_against, bench_panda, bench_paper, bench_sweep, check_anchor

    if args.against is not None:
        check_anchor(args.target, args.against)  # before any work: the target it compares on, its package
        bench_against(args.target, args.against, steps=args.steps, rounds=args.rounds)
    elif args.target == "sweep":
        bench_sweep()
    else:
        (bench_paper if args.target == "paper" else bench_panda)(steps=args.steps, repeats=args.repeats)
    return 0


def cmd_replay(args: argparse.Namespace) -> int:
    from .replay import write_replay

    if args.html is None:
        from .live import serve_replay

        serve_replay(args.log, fps=args.fps)
        return 0
    replay = write_replay(args.log, args.html, fps=args.fps)
    print(f"wrote {replay.path} ({replay.size / 1e6:.1f} MB, {replay.frames} frames at {replay.fps:g} fps); "
          f"open it in a browser, add #t=SECONDS to the address to start paused there")
    return 0


def cmd_sweep(args: argparse.Namespace) -> int:
    if args.workers < 0:
        raise ZoomvsError(f"--workers must be 0 (all cores) or a number of processes (got {args.workers})")
    _check_name(args.sweep, "sweep")
    from .sweep import InlineExecutor, dask_executor, load_sweep, run_sweep, summary_table, write_outputs

    sweep = load_sweep(args.sweep, count=args.starts, overrides=_overrides(args.set))  # checks them
    out = Path(args.out) / sweep.name
    if args.scheduler:
        executor = dask_executor(args.scheduler)
    elif args.workers == 1:
        executor = InlineExecutor()
    else:
        from concurrent.futures import ProcessPoolExecutor

        executor = ProcessPoolExecutor(max_workers=args.workers or os.cpu_count())
    print(f"sweep {sweep.name}: {len(sweep.variants)} variants × {len(sweep.starts)} starts → {out}", flush=True)
    with executor:
        rows = run_sweep(sweep, executor, out, progress=not args.quiet)
    written = write_outputs(sweep, rows, out)
    print(summary_table(rows))
    print(f"wrote {', '.join(map(str, written))}")
    if args.replay_failures:
        from .sweep import write_failure_replays

        pages = write_failure_replays(out, args.replay_failures)
        print(f"replay pages of {len(pages)} failed runs:" + "".join(f"\n  {page}" for page in pages) if pages
              else "replay pages: none (no failed run to replay)")
    return 0


class _Parser(argparse.ArgumentParser):
    """argparse with its errors as every other error: one line ``zoomvs: error: …``, exit status 2."""

    def error(self, message: str):
        self.exit(2, f"zoomvs: error: {message} (see {self.prog} --help)\n")


def _count(text: str) -> int:
    """A whole number ≥ 1 (an argparse type)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a whole number (got {text!r})") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1 (got {value})")
    return value


def _setting(text: str) -> tuple[str, str, Any]:
    """``SECTION.KEY=VALUE`` as (section, key, value), the value read as TOML (a bare word: a string)."""
    name, equals, value = text.partition("=")
    section, dot, key = name.strip().partition(".")
    if not (equals and dot and section and key) or "." in key:
        raise argparse.ArgumentTypeError(f"must be SECTION.KEY=VALUE, such as run.t_max=5 (got {text!r})")
    return section, key, catalog.parse_value(value.strip())


SET_HELP = ("set an experiment key as a TOML file would: SECTION.KEY=VALUE, the value a TOML value (5, 0.5, "
            "'\"moment\"', [640, 480], true) or a bare word (a string), e.g. --set run.t_max=5 --set "
            "features.space=moment; repeatable (a later one wins), checked like the file's keys")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="zoomvs", description="Depth-adaptive zooming visual servoing.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND",
                                help="one of these (zoomvs COMMAND --help: its options)")
    run = sub.add_parser("run", help="run an experiment (a shipped name, a TOML path, or the group 'paper')")
    run.add_argument("experiment", help="a shipped experiment's name (see zoomvs list), an experiment TOML file's path, "
                                        "or the group 'paper' (its experiments one after the other, and a comparison table)")
    run.add_argument("--out", default="runs", metavar="DIR", help="output folder (default: runs/)")
    run.add_argument("--no-figures", action="store_true", help="write the log only, no report or figures")
    run.add_argument("--quiet", action="store_true", help="do not print the run summaries")
    run.add_argument("--view", action="store_true", help="show the run live in meshcat (served on 127.0.0.1)")
    run.add_argument("--speed", type=float, default=1.0,
                     help="live view pace, × real time: a finite number ≥ 0 (0: as fast as possible; default 1)")
    run.add_argument("--replay", metavar="FILE", help="also write a standalone replay page (HTML) of the run and of the controllers it compares with")
    run.add_argument("--set", action="append", type=_setting, default=[], metavar="SECTION.KEY=VALUE",
                     help=SET_HELP + "; applies to every run: the compared controllers' and a group's too")
    run.set_defaults(func=cmd_run)
    lst = sub.add_parser("list", help="list the shipped experiments, groups and sweeps")
    lst.set_defaults(func=cmd_list)
    bench = sub.add_parser("bench", help="benchmark the control step")
    bench.add_argument("target", choices=["paper", "panda", "sweep"],
                       help="paper: the free-camera simulations; panda: the QP on Panda and UR5; sweep: runs/s and parallel efficiency")
    bench.add_argument("--steps", type=_count, default=5000, help="control steps timed (default 5000; with --against, of each)")
    bench.add_argument("--repeats", type=_count, default=7, help="whole simulations timed (paper; default 7)")
    bench.add_argument("--against", choices=["pink", "corke"],
                       help="time the step against an anchor in one process, in interleaved shuffled rounds, and "
                            "print the ratio: pink (with panda: pink's solve_ik on the Panda) or corke (with paper: "
                            "machinevision-toolbox's IBVS.step); needs pip install 'zoomvs[bench]'")
    bench.add_argument("--rounds", type=_count, default=30,
                       help="with --against: rounds, each a block of steps/rounds steps of each (default 30)")
    bench.set_defaults(func=cmd_bench)
    sweep = sub.add_parser("sweep", help="run an ablation sweep on all cores or on a Dask cluster (resumable)")
    sweep.add_argument("sweep", help="a shipped sweep's name (see zoomvs list) or a sweep TOML file's path")
    sweep.add_argument("--workers", type=int, default=0, metavar="N", help="local processes (default: all cores; 1 runs inline)")
    sweep.add_argument("--scheduler", metavar="ADDRESS", help="run on the Dask distributed scheduler at ADDRESS")
    sweep.add_argument("--starts", type=_count, metavar="N", help="override the number of starts per variant")
    sweep.add_argument("--out", default="runs/sweeps", metavar="DIR", help="output folder (default runs/sweeps/)")
    sweep.add_argument("--quiet", action="store_true", help="no progress bar")
    sweep.add_argument("--set", action="append", type=_setting, default=[], metavar="SECTION.KEY=VALUE",
                       help=SET_HELP + "; applies to every run of the sweep, over the keys of its base experiments and "
                                       "of the sweep file; the sweep's factors win over it (a variant's factor "
                                       "sets its own keys)")
    sweep.add_argument("--replay-failures", type=_count, metavar="N",
                       help="after the sweep, write replay pages (HTML) of up to N failed runs and print their paths")
    sweep.set_defaults(func=cmd_sweep)
    replay = sub.add_parser("replay", help="replay a run log in meshcat (served on 127.0.0.1), or as one HTML file that opens offline")
    replay.add_argument("log", help="a run log (log.npz written by 'zoomvs run')")
    replay.add_argument("--html", metavar="FILE", help="write the replay to this standalone HTML file")
    replay.add_argument("--fps", type=float, default=25.0,
                        help="animation frames per second of simulated time, in (0, 200] (default 25); "
                             "at most 50,000 frames in all")
    replay.set_defaults(func=cmd_replay)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    raise_on_sigterm()  # SIGTERM exits 143 through the cleanup of open files and servers
    if args.func in (cmd_run, cmd_sweep, cmd_bench):  # the commands that run kernels (and import numba anyway)
        from .compile_notice import announce_compilation

        announce_compilation()
    try:
        return args.func(args)
    except ZoomvsError as exc:
        print(f"zoomvs: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # Ctrl-C: files already written stay whole (they are written atomically)
        return _interrupted()
    except SystemError as exc:  # a signal's exception raised inside a compiled kernel's call: CPython
        cause = exc  # reports it as a SystemError caused by it (by another such SystemError, nested calls)
        while isinstance(cause, SystemError) and cause.__cause__ is not None:
            cause = cause.__cause__
        if isinstance(cause, KeyboardInterrupt):
            return _interrupted()
        if isinstance(cause, SystemExit):
            raise cause from None
        raise


def _interrupted() -> int:
    print("zoomvs: interrupted", file=sys.stderr)
    return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

"""Command line: `./wetdem run|demo|plot|movie|study|report|bench ...` (see --help of each).

  run SCENE      one scene (compression, impact, column) on one engine
  demo           one small run of each scene, with pictures (runs/demo/)
  plot, movie    a run directory's figures again; an animation of its snapshots
  study ACTION   a study file: plan, run, status, figure, submit (docs/studies.md)
  report         results/REPORT.md from the committed study rows
  bench          throughput of every engine and its peers

Every parameter has its unit and default in --help. Bad input stops with one
line naming the parameter and its allowed range (exit status 2) before any
simulation starts or any file is written.
"""
from __future__ import annotations

import argparse
import os
import sys

from .engines import backends
from .errors import BlowUp, ParameterError
from .physics import law
from .physics.params import Liquid, Material, Numerics, Params
from .run.runner import N_SNAPSHOTS

# (flag, dataclass, field, type, unit, help)
PARAM_FLAGS = [
    ("--rho", Material, "rho", float, "kg/m3", "particle density"),
    ("--gamma-s", Liquid, "gamma_s", float, "N/m", "surface tension (0 with --eta 0: dry)"),
    ("--theta", Liquid, "theta", float, "rad", "contact angle"),
    ("--w", Liquid, "w", float, "-", "liquid content V_liquid/V_solid (when --V-b is not given)"),
    ("--V-b", Liquid, "V_b", float, "m3", "liquid volume per bridge (overrides --w)"),
    ("--dt", Numerics, "dt", float, "s", "time step"),
    ("--dt-safety", Numerics, "dt_safety", float, "-", "refuse dt above this x critical dt"),
    ("--bridge-every", Numerics, "bridge_every", int, "steps", "YADE: liquid forces every k steps"),
    ("--coulomb", Numerics, "coulomb", str, "-", "Coulomb cap on the 'trial' (SPEC; reference) or "
     "'elastic' (YADE's law; every engine) force; default: the engine's own"),
    ("--skin-rel", Numerics, "skin_rel", float, "-", "Verlet skin / mean diameter"),
] + [(q.flag, {"material": Material, "liquid": Liquid, "numerics": Numerics}[q.group], q.name,
      str if q.choices else float, q.unit, q.help) for q in law.parameters()]     # the law's parts' own

# (flag, argument, type, unit, help); the defaults are the scene functions' own
SCENE_FLAGS = {
    "compression": [("--wall-speed", "wall_speed", float, "m/s", "top plate speed"),
                    ("--strain", "strain", float, "-", "final strain of the aggregate"),
                    ("--gravity", "gravity", float, "m/s2", "gravity (off: Bond number ~17)"),
                    ("--ramp", "ramp", float, "-", "fraction of the run over which the plate accelerates")],
    "impact": [("--speed", "speed", float, "m/s", "initial downward speed"),
               ("--duration", "duration", float, "s", "simulated time (default: until the fragments settle, at most fall + 8 D/v)")],
    "column": [("--aspect", "aspect", float, "-", "column aspect ratio H0/L0 aimed at"),
               ("--width-y", "width_y", float, "m", "periodic width along y"),
               ("--duration", "duration", float, "s", "simulated time (default: until at rest, "
                "at most --duration-factor sqrt(H0/g))"),
               ("--duration-factor", "duration_factor", float, "-", "longest run, in sqrt(H0/g)"),
               ("--rest-threshold", "rest_threshold", float, "-",
                "stop once E_k/E_p0 of the deposit stays below this (0: never)"),
               ("--preparation", "preparation", str, "-", "wet column: 'settled' in its box "
                "before release, or 'wetted_at_release'")],
}


def scene_default(scene, name):
    """A scene argument's default, read from the scene function (written there only)."""
    import inspect
    from . import scenes
    return inspect.signature(scenes.SCENES[scene]).parameters[name].default


def _defaults(cls):
    return cls()


def add_param_flags(ap):
    g = ap.add_argument_group("physical and numerical parameters (SI units)")
    for flag, cls, name, typ, unit, text in PARAM_FLAGS:
        default = getattr(_defaults(cls), name)
        g.add_argument(flag, dest=f"p_{name}", type=typ, default=None, metavar=_metavar(unit, typ),
                       help=f"{text} [{unit}] (default {default})")
    g.add_argument("--allow-unsafe-dt", action="store_true",
                   help="run even when dt exceeds the safety fraction of the critical step (experts)")
    g.add_argument("--no-clip-normal", action="store_true",
                   help="let the normal dashpot pull (default: clipped at 0, as YADE)")
    g.add_argument("--wet-walls", action="store_true", help="walls form liquid bridges too")


def params_from_args(args) -> Params:
    vals = {Material: {}, Liquid: {}, Numerics: {}}
    for _, cls, name, _, _, _ in PARAM_FLAGS:
        v = getattr(args, f"p_{name}")
        if v is not None:
            vals[cls][name] = v
    if args.allow_unsafe_dt:
        vals[Numerics]["allow_unsafe_dt"] = True
    if args.no_clip_normal:
        vals[Numerics]["clip_normal"] = False
    if args.wet_walls:
        vals[Liquid]["wet_walls"] = True
    return Params(Material(**vals[Material]), Liquid(**vals[Liquid]), Numerics(**vals[Numerics]))


SNAPSHOTS = (2, 1000)       # the range of --snapshots
FPS = (1, 60)               # the range of movie --fps


def _check_range(name, value, allowed):
    if not allowed[0] <= value <= allowed[1]:
        raise ParameterError(f"{name} = {value} is outside the allowed range "
                             f"[{allowed[0]}, {allowed[1]}]")


def _metavar(unit, typ):
    """What a flag takes, in its help line: its unit (`--gamma-s N/m`), else its kind."""
    return unit.replace(" ", "_") if unit not in ("-", "") else ("NAME" if typ is str else "X")


def build_parser():
    ap = argparse.ArgumentParser(prog="python3 -m wetlib", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    run = sub.add_parser("run", help="run one scene on one backend")
    rsub = run.add_subparsers(dest="scene", required=True)
    for scene, flags in SCENE_FLAGS.items():
        sp = rsub.add_parser(scene, help=f"{scene} scene")
        sp.add_argument("--backend", choices=backends.names(), default=backends.default(),
                        help=f"engine (default {backends.default()}: the fastest validated one here)")
        sp.add_argument("--out", required=True, help="run directory (written atomically)")
        n_default = scene_default(scene, "n")
        sp.add_argument("--n", type=int, default=n_default,
                        help=f"number of primary particles (default {n_default})")
        sp.add_argument("--seed", type=int, default=0, help="packing seed (default 0)")
        sp.add_argument("--output-dt", type=float, default=None,
                        help="time between output rows [s] (default: the scene's)")
        sp.add_argument("--snapshots", type=int, default=N_SNAPSHOTS,
                        help=f"grain snapshots kept, evenly in time ({SNAPSHOTS[0]}-{SNAPSHOTS[1]}; "
                             f"default {N_SNAPSHOTS}; more for a movie)")
        sp.add_argument("--no-plot", action="store_true", help="do not draw the run's figures")
        sp.add_argument("--quiet", action="store_true", help="no progress lines")
        sp.add_argument("--threads", type=int, default=1,
                        help="fast engine: threads of its compiled loops; the result is bitwise "
                             "the same for every count (default 1)")
        g = sp.add_argument_group("scene")
        for flag, name, typ, unit, text in flags:
            default = scene_default(scene, name)
            g.add_argument(flag, dest=f"s_{name}", type=typ, default=default,
                           metavar=_metavar(unit, typ), help=f"{text} [{unit}] (default {default})")
        add_param_flags(sp)
    demo = sub.add_parser("demo", help="one small run of each scene, with pictures")
    demo.add_argument("--out", default="runs/demo", help="where (default runs/demo: not tracked)")
    demo.add_argument("--backend", choices=backends.names(), default=backends.default(),
                      help=f"engine (default {backends.default()}: the fastest validated one here)")
    plot = sub.add_parser("plot", help="draw the figures of a run directory")
    plot.add_argument("run_dir")
    movie = sub.add_parser("movie", help="animate a run's snapshots (MP4, or GIF without ffmpeg)")
    movie.add_argument("run_dir")
    movie.add_argument("--fps", type=int, default=8, help=f"frames a second ({FPS[0]}-{FPS[1]}, default 8)")
    st = sub.add_parser("study", help="a study file (TOML): plan, run, status, figure, submit",
                        description="A study is one TOML file: the scene, its defaults, a sweep, the "
                        "seeds (see docs/studies.md). plan: rows, states, estimated time; run -j N: "
                        "the rows not done, N at a time; status; figure: the generic figures; "
                        "submit: the same rows to Slurm.")
    st.add_argument("action", choices=["plan", "run", "status", "figure", "submit"])
    st.add_argument("file", help="the study file (.toml)")
    st.add_argument("--quick", action="store_true", help="the smoke size: the file's [quick] section")
    st.add_argument("-j", "--jobs", type=int, default=1, help="run, plan: rows at a time (default 1)")
    st.add_argument("--results", help="where the rows go (default: the file's results = ..., else "
                                      "results/NAME beside the file)")
    st.add_argument("--backend", choices=backends.names(), help="engine of rows that pin none "
                                                                "(default: the file's, else fast)")
    st.add_argument("--threads", type=int, default=1, help="fast engine threads a row (default 1)")
    st.add_argument("--stale", action="store_true", help="plan, run: stale rows run again too")
    st.add_argument("--cached-only", action="store_true",
                    help="plan: build no packing (a packing not in the cache is a simulation, "
                    "hours for 12 000 grains): estimate its row at its nominal size, with a bound "
                    "on the build")
    st.add_argument("--row", help="run: this row alone, in this process")
    st.add_argument("--again", action="store_true", help="run --row: a done row too, and a row "
                    "that is the same run as a done row is run, not copied")
    st.add_argument("--partition", help="submit: the Slurm partition")
    st.add_argument("--account", help="submit: the Slurm account")
    st.add_argument("--dry-run", action="store_true", help="submit: print the scripts only")
    report = sub.add_parser("report", help="results/REPORT.md from the committed study rows")
    report.add_argument("--out", default=None, help="where (default results/REPORT.md)")
    bench = sub.add_parser("bench", help="throughput of every engine and its peers, side by side")
    bench.add_argument("--out", default="results/bench")
    bench.add_argument("--repeats", type=int, default=3, help="runs per row (the median is kept)")
    return ap


def scene_from_args(args, params=None):
    from . import scenes
    params = params or params_from_args(args)
    kw = {name: getattr(args, f"s_{name}") for _, name, *_ in SCENE_FLAGS[args.scene]}
    if args.output_dt is not None:
        kw["output_dt"] = args.output_dt
    return scenes.SCENES[args.scene](params, n=args.n, seed=args.seed, **kw)


def set_threads(backend, threads):
    """--threads: what the engine's registry entry says its threads are (backends.set_threads).
    More threads than free cores: one warning line with what that cost when measured (the
    threads wait for each other at every pass; the result stays the same bits)."""
    backends.set_threads(backend, threads)
    if threads > 1:
        from .drivers.speedup import busy_cost, free_cores
        free = free_cores()
        if free is not None and threads > round(free):
            cost = busy_cost()
            said = (f"measured: {cost[0]} threads with {cost[1]} core(s) busy ran {cost[2]:.2f}x "
                    f"one thread (results/bench/speedup.csv)" if cost else
                    "make bench-speedup measures what that costs")
            print(f"warning: --threads {threads} with about {free:.1f} of {os.cpu_count()} cores "
                  f"free: {said}", file=sys.stderr)


def cmd_run(args):
    from .run import rundir
    from .run.runner import run_scene
    # everything that needs no packing is checked before one is built (minutes at study size)
    rundir.check_out_dir(args.out)
    _check_range("--snapshots", args.snapshots, SNAPSHOTS)
    params = params_from_args(args)
    backends.check_supported(params, args.backend, wet=not params.liquid.is_dry)
    from .run.resources import check_memory
    check_memory(args.n, args.backend)
    set_threads(args.backend, args.threads)
    spec = scene_from_args(args, params)
    summary = run_scene(spec, args.backend, args.out, progress=not args.quiet,
                        n_snapshots=args.snapshots)
    if not args.no_plot:
        from .run.plots import plot_run
        plot_run(args.out)
    from .run.rundir import summary_unit
    print(f"{spec.name}/{args.backend}: {args.out}  " + ", ".join(
        f"{k} = {v:.4g}{summary_unit(k)}" for k, v in summary.items() if isinstance(v, float)))
    return 0


def cmd_study(args):
    from .drivers import slurm, study_commands as sc, study_file
    st = study_file.read(args.file, args.quick, args.results)
    backend = args.backend or st.backend
    if args.action == "plan":
        sc.plan(st, backend, args.jobs, args.stale, cached_only=args.cached_only)
    elif args.action == "run" and args.row:
        set_threads(st.rows.get(args.row, {}).get("backend") or backend, args.threads)
        sc.run_one(st, args.row, backend, again=args.again)
    elif args.action == "run":
        if args.threads != 1:
            set_threads(backend, args.threads)          # refused here, before any row runs
        return sc.run(st, backend, args.jobs, args.threads, args.stale)
    elif args.action == "status":
        slurm.status(st, backend)
    elif args.action == "figure":
        sc.figure(st, backend)
    else:
        slurm.submit(st, backend, args.threads, args.partition, args.account, args.dry_run)
    return 0


def exit_status(command, kept="nothing was written (an earlier result is kept)"):
    """Run command(); the package's errors become one line on stderr and an exit status: 2 bad
    input (ParameterError, UnsafeTimeStep, Unsupported), 3 diverged, 130 interrupted,
    143 terminated (129 hung up). SIGTERM stops a run at its next output row (its temporary folder removed)."""
    from .run.rundir import Terminated, stop_status, terminate_cleanly
    terminate_cleanly()
    try:
        return command()
    except ParameterError as exc:          # includes UnsafeTimeStep and Unsupported
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except BlowUp as exc:
        print(f"error: simulation diverged: {exc}", file=sys.stderr)
        return 3
    except KeyboardInterrupt:
        print(f"interrupted: {kept}", file=sys.stderr)
        return 130
    except Terminated:
        print(f"terminated: {kept}", file=sys.stderr)
        return stop_status()


def main(argv=None):
    args = build_parser().parse_args(argv)
    return exit_status(lambda: _command(args))


def _command(args):
    if args.cmd == "run":
        return cmd_run(args)
    if args.cmd == "demo":
        from .drivers.demo import demo
        return demo(args.out, args.backend)
    if args.cmd == "plot":
        from .run.plots import plot_run
        from .run.rundir import is_run_dir
        if not is_run_dir(args.run_dir):
            raise ParameterError(f"run_dir = {args.run_dir!r} is not a run directory "
                                 "(no params.json of a wetlib run there)")
        plot_run(args.run_dir)
        return 0
    if args.cmd == "movie":
        from .run.plots import grain_movie
        from .run.rundir import is_run_dir
        if not is_run_dir(args.run_dir):
            raise ParameterError(f"run_dir = {args.run_dir!r} is not a run directory "
                                 "(no params.json of a wetlib run there)")
        _check_range("--fps", args.fps, FPS)
        print(grain_movie(args.run_dir, args.fps))
        return 0
    if args.cmd == "study":
        return cmd_study(args)
    if args.cmd == "report":
        from .drivers import report
        print(report.write(args.out or report.REPORT))
        return 0
    if args.cmd == "bench":
        from .drivers.bench import bench
        return bench(args.out, repeats=args.repeats)
    return 1


if __name__ == "__main__":
    sys.exit(main())

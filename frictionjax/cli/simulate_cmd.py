"""`frictionjax simulate`: one trajectory to CSV and PNG."""

import argparse
import math
import time

import numpy as np

from .common import UserError, prepare_out_dir, save_figure_atomic, write_text_atomic


def add_parser(subparsers) -> None:
    """Register the `simulate` command."""
    parser = subparsers.add_parser(
        "simulate",
        help="simulate one trajectory of the drag system or the linkage",
        description="Simulate one trajectory; writes trajectory.csv (t s, x m, "
        "v m/s, z m, F N, Ff N) and trajectory.png in --out.",
    )
    parser.add_argument("system", choices=["drag", "linkage"], help="which system")
    parser.add_argument(
        "--model",
        default="lugre",
        help="friction model by name: lugre, dahl, elastoplastic, gms, coulomb, "
        "coulomb_viscous, coulomb_viscous_asymmetric, viscous (default lugre)",
    )
    parser.add_argument(
        "--release-time",
        type=float,
        default=0.5,
        help="linkage pedal release time tr, s (default 0.5)",
    )
    parser.add_argument(
        "--profile",
        default="linear",
        help="linkage release profile: linear, smooth, exponential (default linear)",
    )
    parser.add_argument(
        "--zeta",
        type=float,
        default=0.5,
        help="LuGre damping ratio: sigma1 = 2*zeta*sqrt(sigma0*m) (default 0.5)",
    )
    parser.add_argument(
        "--u", type=float, default=0.1, help="drag wall speed u, m/s (default 0.1)"
    )
    parser.add_argument(
        "--x0",
        type=float,
        default=None,
        help="initial displacement, m (linkage -0.04, needs |x0| < l2; drag 0)",
    )
    parser.add_argument(
        "--duration",
        type=float,
        default=None,
        help="horizon, s (default 8 for the linkage, 20 for the drag system)",
    )
    parser.add_argument(
        "--dt",
        type=float,
        default=1e-3,
        help="output sample spacing, s (default 0.001)",
    )
    parser.add_argument(
        "--rtol",
        type=float,
        default=1e-8,
        help="solver relative tolerance (default 1e-8)",
    )
    parser.add_argument(
        "--out", default="results", help="output folder (default results/)"
    )
    parser.set_defaults(run=run)


def _check_number(name: str, value: float | None, positive: bool = False) -> None:
    if value is None:
        return
    if not math.isfinite(value):
        raise UserError(f"{name} must be finite, got {value}")
    if positive and value <= 0:
        raise UserError(f"{name} must be > 0, got {value}")


def build_system(args: argparse.Namespace):
    """The system the arguments describe (raises `UserError` naming a field)."""
    from ..models import make_forcing, make_friction
    from ..systems import DragSystem, Linkage

    _check_number("--release-time", args.release_time, positive=True)
    _check_number("--zeta", args.zeta)
    _check_number("--u", args.u)
    _check_number("--x0", args.x0)
    _check_number("--duration", args.duration, positive=True)
    _check_number("--dt", args.dt, positive=True)
    _check_number("--rtol", args.rtol, positive=True)
    if args.zeta < 0:
        raise UserError(f"--zeta must be >= 0, got {args.zeta}")
    try:
        if args.system == "linkage":
            friction = make_friction(args.model, zeta=args.zeta, mass=1.0)
            kwargs = {} if args.x0 is None else {"x0": args.x0}
            return Linkage(
                friction=friction,
                forcing=make_forcing(args.profile, args.release_time),
                **kwargs,
            )
        friction = make_friction(args.model, zeta=args.zeta, mass=1.0)
        return DragSystem(
            friction=friction, speed=args.u, x0=0.0 if args.x0 is None else args.x0
        )
    except ValueError as error:
        message = str(error)
        for field in ("x0", "release_time", "model", "profile", "speed"):
            if message.startswith(field) or message.startswith(f"{field}:"):
                flag = {"release_time": "release-time", "speed": "u"}.get(field, field)
                raise UserError(f"--{flag}: {message}") from None
        raise UserError(message) from None


def run(args: argparse.Namespace) -> int:
    """Simulate and write trajectory.csv and trajectory.png."""
    from .common import enable_compilation_cache

    system = build_system(args)
    if not (0 < args.rtol < 1):
        raise UserError(f"--rtol must be in (0, 1), got {args.rtol}")
    out = prepare_out_dir(args.out)
    enable_compilation_cache()

    from ..plotting.chapter import trajectory_figure
    from ..simulate import simulate
    from ..solver import default_solver

    start = time.perf_counter()
    traj = simulate(
        system, duration=args.duration, dt=args.dt, solver=default_solver(args.rtol)
    )
    traj.ys.block_until_ready()
    wall = time.perf_counter() - start
    if not bool(traj.success):
        raise UserError(
            f"solver failed (diffrax result code {int(traj.result)}) after "
            f"{int(traj.steps)} steps; try a looser --rtol"
        )
    table = np.column_stack(
        [traj.ts, traj.x, traj.v, traj.z, traj.input_force, traj.friction_force]
    )
    lines = ["t,x,v,z,F,Ff"] + [
        ",".join(f"{value:.17g}" for value in row) for row in table
    ]
    write_text_atomic(out / "trajectory.csv", "\n".join(lines) + "\n")
    title = f"{args.system}, {args.model}"
    if args.system == "linkage":
        title += f", tr = {args.release_time:g} s"
    if args.model == "lugre":
        title += f", zeta = {args.zeta:g}"
    save_figure_atomic(trajectory_figure(traj, title), out / "trajectory.png", dpi=120)
    print(
        f"{out / 'trajectory.csv'}: {len(table)} samples, {int(traj.steps)} steps "
        f"({int(traj.rejected_steps)} rejected), {wall:.2f} s"
    )
    return 0

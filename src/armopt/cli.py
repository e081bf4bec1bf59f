"""The ``armopt`` command line. It parses arguments and calls the library."""

from __future__ import annotations

import argparse
import sys

from . import __version__
from .errors import ArmoptError

EXIT_OK, EXIT_FAILED, EXIT_INPUT = 0, 1, 2


def _cmd_model(args) -> int:
    from .arm import Arm
    from .report import describe_model

    arm = Arm(lengths=tuple(args.lengths), masses=tuple(args.masses), gravity=args.gravity, actuation=args.actuation)
    print(describe_model(arm, args.point, args.elbow))
    return EXIT_OK


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="armopt",
        description="Plan minimum-torque motions for planar two-link arms and check that they can be followed.",
    )
    parser.add_argument("--version", action="version", version=f"armopt {__version__}")
    commands = parser.add_subparsers(dest="command", metavar="COMMAND")

    model = commands.add_parser("model", help="print kinematics, statics and dynamics of an arm at a point")
    model.add_argument("--lengths", type=float, nargs=2, default=[1.0, 1.0], metavar=("L1", "L2"), help="[m]")
    model.add_argument("--masses", type=float, nargs=2, default=[1.0, 1.0], metavar=("M1", "M2"), help="[kg]")
    model.add_argument("--gravity", type=float, default=9.81, help="[m/s^2] along -y (default 9.81)")
    model.add_argument("--actuation", choices=["absolute", "relative"], default="absolute")
    model.add_argument("--point", type=float, nargs=2, default=[1.2, -0.6], metavar=("X", "Y"), help="[m]")
    model.add_argument("--elbow", choices=["positive", "negative"], default="positive")
    model.set_defaults(func=_cmd_model)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return EXIT_OK
    try:
        return args.func(args)
    except ArmoptError as error:
        print(f"armopt: error: {error}", file=sys.stderr)
        return EXIT_INPUT
    except ValueError as error:
        print(f"armopt: error: {error}", file=sys.stderr)
        return EXIT_INPUT


if __name__ == "__main__":
    sys.exit(main())

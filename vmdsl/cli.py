"""The ``vmdsl`` command. Each subcommand parses its arguments and calls pipeline functions;
no pipeline logic lives here. Exit codes: 0 success, 1 bad input or a failed run, 2 usage."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

EXIT_OK, EXIT_INPUT, EXIT_USAGE, EXIT_INTERNAL = 0, 1, 2, 3


class UsageError(Exception):
    pass


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # usage errors: exit 2 with the usage line, never a traceback
        self.print_usage(sys.stderr)
        print(f"{self.prog}: error: {message}", file=sys.stderr)
        raise SystemExit(EXIT_USAGE)


def _color(stream) -> bool:
    return stream.isatty() and os.environ.get("NO_COLOR") is None


def cmd_check(args) -> int:
    from .checker import check
    from .diagnostics import render_all
    from .overrides import resolve_params

    diagnostics = []
    for f in args.files:
        result = check(f, robot=args.robot)
        diagnostics += result.diagnostics
        if result.mechanism is not None and (args.params or args.set) and result.ok:
            _, extra = resolve_params(result.mechanism, args.params, args.set)
            diagnostics += extra
    if not args.warnings:
        diagnostics = [d for d in diagnostics if d.severity == "error"]
    errors = sum(d.severity == "error" for d in diagnostics)
    warnings = len(diagnostics) - errors
    if args.format == "json":
        print(render_all(diagnostics, "json"))
    else:
        if diagnostics:
            print(render_all(diagnostics, "text", color=_color(sys.stdout)))
            print()
        files = len(args.files)
        status = "ok" if not errors else "failed"
        print(f"{status}: {files} file{'s' * (files != 1)} checked, {errors} error{'s' * (errors != 1)}, "
              f"{warnings} warning{'s' * (warnings != 1)}")
    return EXIT_INPUT if errors else EXIT_OK


def compile_or_report(args):
    """Compile the mechanism of a command, or print its diagnostics; None on failure."""
    import vmdsl
    from .diagnostics import render_all

    try:
        return vmdsl.compile(args.file, robot=getattr(args, "robot", None), params=getattr(args, "params", None),
                             overrides=getattr(args, "set", None) or None)
    except vmdsl.CompileError as exc:
        if exc.diagnostics:
            print(render_all(exc.diagnostics, "text", color=_color(sys.stderr)), file=sys.stderr)
        else:
            print(f"error: {exc}", file=sys.stderr)
        return None


def cmd_graph(args) -> int:
    from .graph import to_dot, to_text

    mech = compile_or_report(args)
    if mech is None:
        return EXIT_INPUT
    print(to_dot(mech.program) if args.format == "dot" else to_text(mech.program), end="")
    return EXIT_OK


def _add_mechanism_args(p) -> None:
    p.add_argument("file", metavar="FILE", help="a .vm mechanism")
    p.add_argument("--robot", help="another robot profile than the file's (e.g. panda)")
    p.add_argument("--params", help="a named parameter set of the file")
    p.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                   help="override a parameter, e.g. --set k2=150N/m (repeatable)")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="vmdsl", description="Virtual-model controllers from .vm files.")
    parser.add_argument("--version", action="version", version=f"vmdsl {_version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)

    p = sub.add_parser("check", help="check .vm files and report every problem")
    p.add_argument("files", nargs="+", metavar="FILE")
    p.add_argument("--format", choices=("text", "json"), default="text")
    p.add_argument("--robot", help="check against another robot profile (e.g. panda)")
    p.add_argument("--params", help="also check a named parameter set")
    p.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                   help="also check a parameter override, e.g. --set k2=150N/m")
    p.add_argument("--no-warnings", dest="warnings", action="store_false", help="report errors only")
    p.set_defaults(func=cmd_check)

    p = sub.add_parser("graph", help="show the evaluation graph of a compiled mechanism")
    _add_mechanism_args(p)
    p.add_argument("--format", choices=("text", "dot"), default="text")
    p.set_defaults(func=cmd_graph)
    return parser


def _version() -> str:
    from . import __version__

    return __version__


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help(sys.stderr)
        return EXIT_USAGE
    try:
        return args.func(args)
    except UsageError as exc:
        print(f"vmdsl {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return EXIT_OK
    except Exception as exc:  # a bug in vmdsl: say so in one line, no traceback for users
        if os.environ.get("VMDSL_DEBUG"):
            raise
        print(f"vmdsl: internal error ({type(exc).__name__}: {exc}); this is a bug in vmdsl. "
              f"Run again with VMDSL_DEBUG=1 for the traceback and please report it.", file=sys.stderr)
        return EXIT_INTERNAL


if __name__ == "__main__":
    sys.exit(main())

"""The `kappa` command line: one module per subcommand under host/commands.

Each command module defines `register(subparsers)`, which adds its parser and sets
`func=run`; `run(args) -> int` returns the exit code. A KappaError becomes one line on stderr
and exit code 2; `--debug` shows the traceback instead.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from kappa.codegen.errors import KappaError

#: Subcommands in the order `kappa --help` lists them; a module that does not exist yet is skipped.
COMMANDS = ("sim", "generate", "sil", "build", "flash", "pil", "telemetry", "param", "serve", "bench", "demo")


class _Parser(argparse.ArgumentParser):
    """argparse, but a usage error is one line naming what is allowed (no usage dump)."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message}\n")


def package_version() -> str:
    """The installed distribution's version (pyproject.toml), for `kappa --version`."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("kappa")
    except PackageNotFoundError:  # run from a checkout that was never installed
        return "unknown (not installed)"


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="kappa", description=__doc__.splitlines()[0])
    parser.add_argument("--debug", action="store_true", help="show tracebacks")
    parser.add_argument("--version", action="version", version=f"kappa {package_version()}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND", parser_class=_Parser)
    for name in COMMANDS:
        try:
            module = importlib.import_module(f"kappa.host.commands.{name}")
        except ModuleNotFoundError as exc:
            if exc.name == f"kappa.host.commands.{name}":
                continue
            raise
        module.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except KappaError as exc:
        if args.debug:
            raise
        print(f"kappa {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"kappa {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())

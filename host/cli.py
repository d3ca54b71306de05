"""The `kappa` command line: one module per subcommand under host/commands.

Each command module defines `register(subparsers)`, which adds its parser and sets
`func=run`; `run(args) -> int` returns the exit code. The edge here turns every error kappa
raises on purpose, and every OS or value error, into one line on stderr naming what was wrong
(`--debug` shows the traceback instead), with the exit status of its class (EXIT_STATUS_HELP).
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

from kappa.codegen.errors import KappaError

#: Subcommands in the order `kappa --help` lists them; a module that does not exist yet is skipped.
COMMANDS = ("sim", "generate", "sil", "build", "flash", "pil", "telemetry", "param", "serve", "dashboard", "bench",
            "demo", "tune")

EXIT_OK, EXIT_RUNTIME, EXIT_USAGE, EXIT_BOARD_FAULT = 0, 1, 2, 3
EXIT_INTERRUPTED = 130      # Ctrl-C (128 + SIGINT), as a shell reports it
EXIT_BROKEN_PIPE = 141      # stdout closed early (128 + SIGPIPE), as `kappa ... | head` in a shell

#: Board statuses that say the board's state refused the request (not the request's value): exit 1.
#: "fault" is exit 3; every other status (out_of_range, not_finite, unknown_param, a whole number
#: wanted, ...) says the request itself was wrong: exit 2.
_RUNTIME_STATUSES = {"armed", "eeprom_invalid", "no_gyro", "position_out_of_range"}

EXIT_STATUS_HELP = f"""\
exit status:
  {EXIT_OK}    done
  {EXIT_RUNTIME}    a runtime failure: the link, the board's answers, a build or a tool, a file
       that cannot be read or written while working
  {EXIT_USAGE}    a usage error: an unknown command, option or name, a number that is not finite or
       out of range, an output path that cannot be written (refused before any work), a
       value the board refuses
  {EXIT_BOARD_FAULT}    the board raised a fault or rebooted (a capture names it; the files are kept)
  {EXIT_INTERRUPTED}  interrupted (Ctrl-C); {EXIT_BROKEN_PIPE}: stdout was closed early (a pipe into head)

board commands take their port from --port, then $KAPPA_PORT, then port = "..." in the
config file ($KAPPA_CONFIG, default ~/.config/kappa/config.toml; it may also set baud = ...).
Progress lines for steps over a second: on a terminal, or with KAPPA_PROGRESS=1.
"""


class _Parser(argparse.ArgumentParser):
    """argparse, but a usage error is one line naming what is allowed (no usage dump)."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message}\n")


def package_version() -> str:
    """The installed distribution's version (pyproject.toml), for `kappa --version`."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("kappa")
    except PackageNotFoundError:  # run from a checkout that was never installed
        return "unknown (not installed)"


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="kappa", description=__doc__.splitlines()[0], epilog=EXIT_STATUS_HELP,
                     formatter_class=argparse.RawDescriptionHelpFormatter)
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


def exit_status(exc: BaseException) -> int:
    """The documented exit status of an error (EXIT_STATUS_HELP)."""
    explicit = getattr(exc, "exit_status", None)
    if isinstance(explicit, int):
        return explicit
    status = getattr(exc, "status", None)          # host.board.BoardRefused: the board's status name
    if isinstance(status, str):
        if status == "fault":
            return EXIT_BOARD_FAULT
        return EXIT_RUNTIME if status in _RUNTIME_STATUSES else EXIT_USAGE
    if isinstance(exc, OSError):                   # before ValueError: TransportError is both
        return EXIT_RUNTIME
    if isinstance(exc, (ValueError, LookupError)):
        return EXIT_USAGE
    return EXIT_RUNTIME


def error_line(exc: BaseException) -> str:
    """One line for an error: its message, or for a bare OSError the file and the reason."""
    if isinstance(exc, OSError) and not isinstance(exc, KappaError):
        names = " -> ".join(str(n) for n in (exc.filename, exc.filename2) if n is not None)
        reason = exc.strerror or str(exc) or type(exc).__name__
        text = f"{names}: {reason}" if names else reason
    else:
        text = str(exc) or type(exc).__name__
    return " ".join(text.split("\n")[0].split()) if "\n" in text else text


def _silence_stdout() -> None:
    """After a broken pipe: point stdout at /dev/null so the interpreter's final flush is quiet."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError):
        pass


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    name = f"kappa {args.command}" + (f" {args.action}" if isinstance(getattr(args, "action", None), str)
                                      and args.command == "telemetry" else "")
    try:
        status = int(args.func(args) or 0)
        sys.stdout.flush()           # a closed pipe shows here, inside the handler
        return status
    except BrokenPipeError:
        _silence_stdout()
        return EXIT_BROKEN_PIPE
    except KeyboardInterrupt:
        print(f"{name}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except (KappaError, OSError, ValueError) as exc:
        if args.debug:
            raise
        print(f"{name}: error: {error_line(exc)}", file=sys.stderr)
        return exit_status(exc)


if __name__ == "__main__":
    sys.exit(main())

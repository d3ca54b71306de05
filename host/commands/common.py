"""Argument helpers shared by several subcommands: specs, numbers, ports, JSON and tables.

Numbers on the command line go through `number(...)` (finite, in range, named in the error);
output paths through `host.outputs`; board commands open their board with `open_board`, which
also prints the one warning line of a board that booted from its defaults."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from kappa.codegen.errors import KappaError
from kappa.codegen.specs import DEFAULT_SPEC
from kappa.host.commands.emulated import add_emulated_board_arguments, check_plant_options, emulated_firmware, pin_plant_for

DEFAULT_BAUD = 115200


class UsageError(KappaError, ValueError):
    """A command line that cannot work as given (exit status 2)."""


def add_spec_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--spec", default=DEFAULT_SPEC, help="built-in spec name or path to a spec .py file")


def add_params_argument(parser: argparse.ArgumentParser) -> None:
    """--params FILE: a parameter file (codegen.params_file; `kappa identify` writes one) whose
    values become the spec's nominal physical values."""
    parser.add_argument("--params", type=Path, default=None, metavar="FILE",
                        help="parameter file (.toml or .json, e.g. from kappa identify): its values as the"
                             " spec's nominal physical values (a new spec hash)")


def spec_with_params(spec_source: str, params: "Path | None"):
    """The spec of --spec, with --params applied when given (a ParameterFileError names the file)."""
    from kappa.codegen import params_file
    from kappa.codegen.specs import load_spec

    spec = load_spec(spec_source)
    if params is None:
        return spec
    return params_file.read(params).apply(spec, where=f"--params {params}")


def add_numeric_argument(parser: argparse.ArgumentParser, help_text: str) -> None:
    """--numeric float|fixed: the float32 controller (default) or the fixed-point one."""
    from kappa.codegen.backends import DEFAULT_NUMERIC, NUMERICS

    parser.add_argument("--numeric", default=DEFAULT_NUMERIC, choices=NUMERICS, help=help_text)


class number:
    """An argparse `type=` for a number that must be finite and in range: the error names the
    argument (argparse adds it) and what is allowed, e.g. `argument --duration: -1: allowed
    0 < x <= 86400 s`.

    minimum/maximum bound the value (inclusive unless `open_min`/`open_max`); integer: a whole
    number; unit: printed after the bounds."""

    def __init__(self, minimum: float | None = None, maximum: float | None = None, *, open_min: bool = False,
                 open_max: bool = False, integer: bool = False, unit: str = "") -> None:
        self.minimum, self.maximum, self.open_min, self.open_max = minimum, maximum, open_min, open_max
        self.integer, self.unit = integer, unit
        self.__name__ = "integer" if integer else "number"   # argparse's fallback message uses it

    def allowed(self) -> str:
        lo = "" if self.minimum is None else f"{_plain(self.minimum)} {'<' if self.open_min else '<='} "
        hi = "" if self.maximum is None else f" {'<' if self.open_max else '<='} {_plain(self.maximum)}"
        if not lo and not hi:
            return "a whole number" if self.integer else "a finite number"
        kind = "a whole number " if self.integer else ""
        return f"{kind}{lo}x{hi}{' ' + self.unit if self.unit else ''}"

    def __call__(self, text: str) -> float | int:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a number (allowed: {self.allowed()})") from None
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"{text} is not a finite number (allowed: {self.allowed()})")
        if self.integer and value != int(value):
            raise argparse.ArgumentTypeError(f"{text} is not a whole number (allowed: {self.allowed()})")
        low = self.minimum is not None and (value <= self.minimum if self.open_min else value < self.minimum)
        high = self.maximum is not None and (value >= self.maximum if self.open_max else value > self.maximum)
        if low or high:
            raise argparse.ArgumentTypeError(f"{text} is out of range (allowed: {self.allowed()})")
        return int(value) if self.integer else value


def _plain(x: float) -> str:
    return str(int(x)) if float(x).is_integer() and abs(x) < 1e15 else f"{x:g}"


#: A serial baud rate: what pyserial and a USB serial adapter can take.
baud_rate = number(50, 4_000_000, integer=True, unit="baud")
finite = number()


def print_json(obj: object) -> None:
    """Exactly one JSON object on stdout; numbers stay numbers (numpy's too) and a NaN or an
    infinity, which JSON cannot carry, becomes null."""
    json.dump(_jsonable(obj), sys.stdout, indent=None, sort_keys=False, allow_nan=False)
    sys.stdout.write("\n")
    sys.stdout.flush()


def _jsonable(obj: object) -> object:
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, bool) or obj is None or isinstance(obj, str):
        return obj
    if getattr(obj, "ndim", 0) and hasattr(obj, "tolist"):     # a numpy array
        return _jsonable(obj.tolist())
    if hasattr(obj, "item") and callable(obj.item) and not isinstance(obj, (int, float)):
        try:
            obj = obj.item()          # a numpy scalar
        except (TypeError, ValueError):
            return str(obj)
        return _jsonable(obj)
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, int):
        return obj
    if hasattr(obj, "tolist"):
        return _jsonable(obj.tolist())
    return str(obj)


def print_table(title: str, columns: list[str], rows: list[list[str]], right: tuple[str, ...] = ()) -> None:
    """A table on stdout: drawn by rich on a terminal; plain aligned text, never cut, in a pipe
    or a file (a title line, a header line, one line per row, columns two spaces apart)."""
    if sys.stdout.isatty():
        from rich.console import Console
        from rich.markup import escape
        from rich.table import Table

        table = Table(title=escape(title))   # names and units are text, never markup ("[m]")
        for col in columns:
            table.add_column(escape(col), justify="right" if col in right else "left", overflow="fold")
        for row in rows:
            table.add_row(*(escape(str(c)) for c in row))
        Console().print(table)
        return
    widths = [max(len(str(c)) for c in [col, *(r[i] for r in rows)]) for i, col in enumerate(columns)]

    def line(cells) -> str:
        return "  ".join(str(c).rjust(w) if col in right else str(c).ljust(w)
                         for c, w, col in zip(cells, widths, columns)).rstrip()

    if title:
        print(title)
    print(line(columns))
    for row in rows:
        print(line(row))


def add_port_arguments(parser: argparse.ArgumentParser) -> None:
    """The transport flags every board command shares."""
    parser.add_argument("--port", default=None,
                        help="serial device, pyserial URL (socket://, loop://), can:INTERFACE:CHANNEL,"
                             " or 'sim' for the emulated board (default: $KAPPA_PORT, else port = ... in"
                             " $KAPPA_CONFIG or ~/.config/kappa/config.toml)")
    parser.add_argument("--baud", type=baud_rate, default=None,
                        help=f"serial baud rate (default: baud = ... in the config file, else {DEFAULT_BAUD})")
    parser.add_argument("--manifest", help="kappa_manifest.json of the firmware, for a board built elsewhere"
                                           " (default: the one kappa registered when it built the board's"
                                           " firmware, found by the spec hash in HELLO; see host/manifest_store.py)")
    add_emulated_board_arguments(parser, "with --port sim: ")


def manifest_for_hello(hello) -> dict:
    """The manifest of the firmware that sent `hello`: the store's (host.manifest_store), else the
    committed default if it matches; else a UsageError that says how to get it."""
    from kappa.host import manifest_store
    from kappa.host.board import load_manifest

    found = manifest_store.find(hello)
    if found is not None:
        return found
    default = load_manifest(None)
    if default["spec"]["hash32"] == hello.spec_hash:
        return default
    raise UsageError(manifest_store.missing_hint(hello))


def read_manifest(path) -> dict:
    from kappa.host.board import load_manifest

    try:
        return load_manifest(path)
    except (OSError, ValueError) as exc:
        reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else exc
        raise UsageError(f"cannot read the manifest {path}: {reason}") from None


def resolve_port(args: argparse.Namespace) -> str:
    """--port, else $KAPPA_PORT, else the config file's port (host.config); sets args.port."""
    from kappa.host import config

    if args.port is None:
        found = config.default_port()
        if found is None:
            raise UsageError("no port: give --port (a serial device, socket://HOST:PORT, can:..., or sim),"
                             f" or set ${config.PORT_ENV}, or port = \"...\" in {config.config_path()}")
        args.port = found[0]
    if getattr(args, "baud", None) is None:
        args.baud = config.default_baud() or DEFAULT_BAUD
    return args.port


def check_eeprom(path) -> None:
    """--eeprom: the emulated board's EEPROM image is written back when it stops, so a path that
    cannot be written would lose every saved parameter; refuse it before the board starts."""
    from pathlib import Path

    from kappa.host.outputs import check_destination

    path = Path(path)
    check_destination(path, "--eeprom", "file")
    if path.exists() and not path.is_file():
        raise UsageError(f"--eeprom {path}: not a regular file")
    path.parent.mkdir(parents=True, exist_ok=True)


def with_progress(backend, prefix: str, what: str):
    """A scenario's KappaBackend whose every call (it builds and loads the C, or the firmware,
    for one run's options) is a progress step (host.progress): `what` for the run's label."""
    from kappa.host.progress import step

    def call(spec, tunables, options, label):
        with step(prefix, f"{what} for {label}"):
            return backend(spec, tunables, options, label)

    return call


def warn(args: argparse.Namespace, text: str) -> None:
    print(f"kappa {getattr(args, 'command', '')}".strip() + f": warning: {text}", file=sys.stderr, flush=True)


def open_board(args: argparse.Namespace, realtime: bool = False):
    """Open the link, say HELLO and refuse a board built for another spec than the manifest's;
    a board that booted from its defaults because its EEPROM image was corrupt or another
    firmware's gets one warning line on stderr.

    With --port sim, --numeric, --spec and --plant choose the emulated board: its firmware (built
    first when it is not the default) and what is on its pins."""
    from kappa.host.board import Board

    port = resolve_port(args)
    numeric, spec_name = args.numeric, args.spec  # add_port_arguments gives every board command both
    check_plant_options(args)
    if port != "sim":
        if numeric != "float":
            raise UsageError(f"--numeric {numeric} chooses the emulated board's firmware: it takes --port sim"
                             " (a real board runs what was flashed: kappa flash --numeric fixed)")
        if spec_name != DEFAULT_SPEC:
            raise UsageError(f"--spec {spec_name} chooses the emulated board's firmware: it takes --port sim"
                             " (a real board runs what was flashed: kappa flash --spec; give its --manifest)")
        if args.plant:
            raise UsageError("--plant puts a simulated plant on the emulated board's pins: it takes --port sim")
    kwargs, manifest_path, plant = {}, args.manifest, None
    if port == "sim":
        check_eeprom(args.eeprom)
        kwargs = {"eeprom": args.eeprom, "realtime": realtime}
        elf, manifest_path = emulated_firmware(args)
        if elf is not None:
            kwargs["elf"] = elf
    elif port.startswith("can:sim"):
        check_eeprom(args.eeprom)
        kwargs = {"eeprom": args.eeprom}
    # a board with no manifest named: ask it who it is, then take its manifest from the store
    by_hello = manifest_path is None and port != "sim" and not port.startswith("can:sim")
    manifest = None if by_hello else read_manifest(manifest_path)
    if args.plant:
        plant = pin_plant_for(spec_name, manifest, args)
        kwargs["extra_args"] = plant.harness_args
    try:
        board = Board.open(port, manifest, baudrate=args.baud, **kwargs)
    except BaseException:
        if plant is not None:
            plant.close()
        raise
    if plant is not None:
        board.transport.attached.append(plant.start())
    try:
        if by_hello:
            manifest = manifest_for_hello(board.hello())
            board.use_manifest(manifest)
        hello = board.check(manifest)
    except BaseException:
        board.close()
        raise
    if hello.defaults_warning:
        warn(args, hello.defaults_warning)
    return board

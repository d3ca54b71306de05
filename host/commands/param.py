"""`kappa param list|get|set|save|load|reset [--port P]`: the board's parameters, by name.

Names, units and bounds come from the manifest; the board answers every set with the value it
applied, or refuses with the reason and keeps the old value. Every `--json` answer carries the
parameter's unit. The port comes from --port, then $KAPPA_PORT, then `port = "..."` in the
config file ($KAPPA_CONFIG, default ~/.config/kappa/config.toml).
"""

from __future__ import annotations

import argparse

from kappa.codegen.errors import ParameterError
from kappa.host.commands.common import add_port_arguments, open_board, print_json, print_table

ACTIONS = ("list", "get", "set", "save", "load", "reset")


def register(sub) -> None:
    parser = sub.add_parser("param", help="list, get, set, save, load or reset the board's parameters",
                            description=__doc__.splitlines()[0])
    parser.add_argument("action", choices=ACTIONS)
    parser.add_argument("name", nargs="?", help="parameter name (get, set)")
    parser.add_argument("value", nargs="?", type=float,
                        help="new value (set; the board refuses a value outside the parameter's range, and NaN)")
    parser.add_argument("--save", action="store_true",
                        help="with set or reset: also save to EEPROM (with --port sim each command boots a fresh"
                             " emulated board: only what is saved carries over)")
    parser.add_argument("--json", action="store_true", help="machine-readable output")
    add_port_arguments(parser)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.action in ("get", "set") and not args.name:
        raise ParameterError(f"kappa param {args.action} needs a parameter name")
    if args.action == "set" and args.value is None:
        raise ParameterError("kappa param set needs a value")
    if args.action not in ("get", "set") and args.name:
        raise ParameterError(f"kappa param {args.action} takes no parameter name (got {args.name!r})")
    with open_board(args) as board:
        if args.action == "list":
            return _list(board, args.json)
        if args.action == "get":
            value = board.param_get(args.name)
            unit = board.param_unit(args.name)
            _show(args, {"name": args.name, "value": value, "unit": unit}, f"{args.name} = {value:g} {unit}".rstrip())
        elif args.action == "set":
            board.param_id(args.name)  # raises with the list of known names
            unit = board.param_unit(args.name)
            try:
                applied = board.param_set(args.name, args.value)
            except Exception as exc:
                status = getattr(exc, "status", None)
                if status is None:
                    raise
                raise _Refused(f"{exc}{_bounds_hint(board, args.name)}", status) from None
            if args.save:
                board.save()
            if args.name == "torque_limit" or args.name.startswith("motor_"):
                motor_limit_warning(args, board)
            _show(args, {"name": args.name, "requested": args.value, "applied": applied, "unit": unit,
                         "saved": args.save},
                  f"{args.name} = {applied:g} {unit} (applied{', saved' if args.save else ''})".replace("  ", " "))
        else:
            {"save": board.save, "load": board.load, "reset": board.reset_params}[args.action]()
            if args.action == "reset" and args.save:
                board.save()
            done = {"save": "saved to EEPROM", "load": "loaded from EEPROM",
                    "reset": "reset to defaults" + (" and saved" if args.save else "")}
            _show(args, {"action": args.action, "ok": True}, f"parameters {done[args.action]}")
    return 0


def motor_limit_warning(args: argparse.Namespace, board) -> None:
    """One warning line when the torque bound in force (torque_limit within the spec's input
    bounds) exceeds what the board's motor parameters can produce."""
    from kappa.host.commands.common import warn
    from kappa.sim.motor import DCMotor, limit_warning

    values = {r.name: r.value for r in board.param_list()}
    manifest = board.manifest or {}
    bounds = manifest.get("input_bounds")
    declared = values.get("torque_limit")
    if bounds:
        widest = max(abs(bounds["min"]), abs(bounds["max"]))
        declared = widest if declared is None else min(declared, widest)
    if declared is None:
        return
    unit = (manifest.get("units") or {}).get("torque", "N m")
    line = limit_warning(declared, DCMotor.from_board_params(values), unit=unit)
    if line:
        warn(args, line)


class _Refused(ParameterError):
    """The board's refusal, with the parameter's bounds added; `status` keeps the exit status."""

    def __init__(self, message: str, status: str) -> None:
        super().__init__(message)
        self.status = status


def _show(args, obj: dict, text: str) -> None:
    if args.json:
        print_json(obj)
    else:
        print(text)


def _manifest_row(board, name: str) -> dict | None:
    from kappa.codegen import protocol

    for p in (board.manifest or {}).get("parameters", []):
        if p["name"] == name:
            return p
    for p in protocol.BOARD_PARAMS:
        if p.name == name:
            return {"name": p.name, "min": p.min, "max": p.max, "unit": p.unit}
    return None


def _bounds_hint(board, name: str) -> str:
    row = _manifest_row(board, name)
    return f"; allowed [{row['min']:g}, {row['max']:g}] {row['unit']}".rstrip() if row else ""


def _list(board, as_json: bool) -> int:
    rows = board.param_list()
    if as_json:
        print_json({"parameters": [r.__dict__ for r in rows]})
        return 0
    print_table("board parameters", ["id", "name", "value", "unit", "min", "max", "default"],
                [[f"0x{r.id:02X}", r.name, f"{r.value:g}", r.unit, f"{r.min:g}", f"{r.max:g}", f"{r.default:g}"]
                 for r in rows], right=("value", "min", "max", "default"))
    return 0

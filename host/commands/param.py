"""`kappa param list|get|set|save|load|reset --port P`: the board's parameters, by name.

Names, units and bounds come from the manifest; the board answers every set with the value it
applied, or refuses with the reason and keeps the old value.
"""

from __future__ import annotations

import argparse

from kappa.codegen.errors import ParameterError
from kappa.host.commands.common import add_port_arguments, open_board, print_json

ACTIONS = ("list", "get", "set", "save", "load", "reset")


def register(sub) -> None:
    parser = sub.add_parser("param", help="list, get, set, save, load or reset the board's parameters")
    parser.add_argument("action", choices=ACTIONS)
    parser.add_argument("name", nargs="?", help="parameter name (get, set)")
    parser.add_argument("value", nargs="?", type=float, help="new value (set)")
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
    with open_board(args) as board:
        if args.action == "list":
            return _list(board, args.json)
        if args.action == "get":
            value = board.param_get(args.name)
            _show(args, {"name": args.name, "value": value}, f"{args.name} = {value:g} {_unit(board, args.name)}")
        elif args.action == "set":
            _check_known(board, args.name)
            try:
                applied = board.param_set(args.name, args.value)
            except Exception as exc:
                raise ParameterError(f"{exc}{_bounds_hint(board, args.name)}") from None
            if args.save:
                board.save()
            _show(args, {"name": args.name, "requested": args.value, "applied": applied, "saved": args.save},
                  f"{args.name} = {applied:g} {_unit(board, args.name)} (applied{', saved' if args.save else ''})")
        else:
            {"save": board.save, "load": board.load, "reset": board.reset_params}[args.action]()
            if args.action == "reset" and args.save:
                board.save()
            done = {"save": "saved to EEPROM", "load": "loaded from EEPROM",
                    "reset": "reset to defaults" + (" and saved" if args.save else "")}
            _show(args, {"action": args.action, "ok": True}, f"parameters {done[args.action]}")
    return 0


def _show(args, obj: dict, text: str) -> None:
    if args.json:
        print_json(obj)
    else:
        print(text)


def _manifest_row(board, name: str) -> dict | None:
    for p in (board.manifest or {}).get("parameters", []):
        if p["name"] == name:
            return p
    return None


def _unit(board, name: str) -> str:
    row = _manifest_row(board, name)
    return row["unit"] if row else ""


def _check_known(board, name: str) -> None:
    board.param_id(name)  # raises with the list of known names


def _bounds_hint(board, name: str) -> str:
    row = _manifest_row(board, name)
    return f"; allowed [{row['min']:g}, {row['max']:g}] {row['unit']}" if row else ""


def _list(board, as_json: bool) -> int:
    rows = board.param_list()
    if as_json:
        print_json({"parameters": [r.__dict__ for r in rows]})
        return 0
    from rich.console import Console
    from rich.table import Table

    table = Table(title="board parameters")
    for col in ("id", "name", "value", "unit", "min", "max", "default"):
        table.add_column(col)
    for r in rows:
        table.add_row(f"0x{r.id:02X}", r.name, f"{r.value:g}", r.unit, f"{r.min:g}", f"{r.max:g}", f"{r.default:g}")
    Console().print(table)
    return 0

"""Argument helpers shared by several subcommands."""

from __future__ import annotations

import argparse
import json
import sys

from codegen.specs import DEFAULT_SPEC


def add_spec_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--spec", default=DEFAULT_SPEC, help="built-in spec name or path to a spec .py file")


def print_json(obj: object) -> None:
    """Exactly one JSON object on stdout."""
    json.dump(obj, sys.stdout, indent=None, sort_keys=False)
    sys.stdout.write("\n")
    sys.stdout.flush()

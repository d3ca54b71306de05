"""Helpers the tests share (not tests themselves): paths, the firmware boards, fixed-point cases."""

from pathlib import Path

from kappa.codegen import paths

#: the repository root (the folder holding codegen/, firmware/, tests/)
REPO = paths.PACKAGE_ROOT
#: specs written for the tests, not among the built-in examples
SPECS = Path(__file__).resolve().parents[1] / "specs"

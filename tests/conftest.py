"""Shared fixtures: the default spec and its controller, built once per test session."""

import pytest

from kappa.codegen.controller import Controller
from kappa.codegen.specs import load_spec


@pytest.fixture(scope="session")
def spec():
    return load_spec()


@pytest.fixture(scope="session")
def controller(spec):
    return Controller(spec)

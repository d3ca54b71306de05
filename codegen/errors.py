"""The project's error hierarchy: one base class, subclasses of the matching built-ins.

The CLI catches `KappaError` and prints its message as one line; anything else is a bug and
gets a traceback.
"""


class KappaError(Exception):
    """Base class of every error kappa raises on purpose."""


class SpecError(KappaError, ValueError):
    """A plant spec that is not of the supported form, or lacks what the generator needs."""


class ParameterError(KappaError, ValueError):
    """A tunable parameter that does not exist or a value outside its declared range."""


class ScenarioError(KappaError, ValueError):
    """An unknown scenario or an override a scenario cannot take."""

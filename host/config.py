"""The user's defaults for board commands: which port, when `--port` is not given.

Where the port comes from, first found wins:

1. `--port` on the command line,
2. the environment variable `KAPPA_PORT`,
3. `port = "..."` in the config file: `$KAPPA_CONFIG` if set, else
   `$XDG_CONFIG_HOME/kappa/config.toml` (`~/.config/kappa/config.toml` without XDG_CONFIG_HOME).

The config file is TOML (standard library `tomllib`); it may also set `baud`:

    port = "/dev/ttyACM0"
    baud = 115200

A config file that cannot be read or parsed is an error naming the file, never ignored.
"""

from __future__ import annotations

import os
import tomllib
from pathlib import Path

from kappa.codegen.errors import KappaError

__all__ = ["ConfigError", "config_path", "load_config", "default_port", "default_baud", "PORT_ENV",
           "CONFIG_ENV", "PORT_SOURCES"]

PORT_ENV = "KAPPA_PORT"
CONFIG_ENV = "KAPPA_CONFIG"
#: How `kappa --help` and the errors name the order (keep in step with the module doc).
PORT_SOURCES = (f"--port, then ${PORT_ENV}, then port = \"...\" in ${CONFIG_ENV} or"
                " ~/.config/kappa/config.toml")
_KEYS = {"port": str, "baud": int}


class ConfigError(KappaError, ValueError):
    """A config file that cannot be read, or holds a key or value kappa does not take."""


def config_path() -> Path:
    explicit = os.environ.get(CONFIG_ENV)
    if explicit:
        return Path(explicit).expanduser()
    base = os.environ.get("XDG_CONFIG_HOME") or Path.home() / ".config"
    return Path(base) / "kappa" / "config.toml"


def load_config() -> dict:
    """The config file's settings ({} if there is none)."""
    path = config_path()
    if not path.exists():
        if os.environ.get(CONFIG_ENV):
            raise ConfigError(f"${CONFIG_ENV} names {path}, which does not exist")
        return {}
    try:
        data = tomllib.loads(path.read_text())
    except OSError as exc:
        raise ConfigError(f"cannot read the config file {path}: {exc.strerror}") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(f"the config file {path} is not valid TOML: {exc}") from None
    for key, value in data.items():
        if key not in _KEYS:
            raise ConfigError(f"the config file {path}: unknown key {key!r} (known: {', '.join(_KEYS)})")
        if not isinstance(value, _KEYS[key]) or isinstance(value, bool):
            raise ConfigError(f"the config file {path}: {key} must be a {_KEYS[key].__name__}")
    return data


def default_port() -> tuple[str, str] | None:
    """(port, where it came from) from the environment or the config file, or None."""
    env = os.environ.get(PORT_ENV, "").strip()
    if env:
        return env, f"${PORT_ENV}"
    port = load_config().get("port", "").strip()
    if port:
        return port, str(config_path())
    return None


def default_baud() -> int | None:
    return load_config().get("baud")

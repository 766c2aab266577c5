"""TOML configs validated before any work (docs/design.md §9).

A bad value raises `ConfigError` naming the field, the value and what is allowed;
`cli_main` turns it into a one-line message and exit status 2.
"""

from __future__ import annotations

import copy
import hashlib
import json
import math
import os
import sys
import tomllib
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any

EXIT_CONFIG = 2


class ConfigError(ValueError):
    """An invalid input: `field` is the dotted config path, `value` the offending value."""

    def __init__(self, field: str, value: Any, allowed: str):
        self.field, self.value, self.allowed = field, value, allowed
        super().__init__(f"invalid config: {field} = {value!r}; allowed: {allowed}")


def load_toml(path: str | Path) -> dict:
    path = Path(path)
    if not path.is_file():
        raise ConfigError("config", str(path), "an existing TOML file")
    try:
        with path.open("rb") as f:
            return tomllib.load(f)
    except tomllib.TOMLDecodeError as err:
        raise ConfigError("config", str(path), f"valid TOML ({err})") from err


def deep_merge(base: Mapping, override: Mapping, _prefix: str = "") -> dict:
    """`base` updated by `override`; keys unknown to `base` are rejected (catches typos)."""
    out = copy.deepcopy(dict(base))
    for key, val in override.items():
        field = f"{_prefix}{key}"
        if key not in base:
            raise ConfigError(field, val, "one of " + ", ".join(sorted(map(str, base))))
        if isinstance(base[key], Mapping) and isinstance(val, Mapping):
            out[key] = deep_merge(base[key], val, field + ".")
        else:
            out[key] = copy.deepcopy(val)
    return out


def get(cfg: Mapping, field: str) -> Any:
    node: Any = cfg
    for part in field.split("."):
        if not isinstance(node, Mapping) or part not in node:
            raise ConfigError(field, None, "a value (the field is missing)")
        node = node[part]
    return node


def check_number(cfg: Mapping, field: str, *, lo: float | None = None, hi: float | None = None,
                 lo_open: bool = False, hi_open: bool = False, integer: bool = False) -> float:
    """Check a numeric field against [lo, hi] (open ends with lo_open / hi_open)."""
    val = get(cfg, field)
    kind = "an integer" if integer else "a number"
    ok_type = isinstance(val, int) if integer else isinstance(val, int | float)
    if isinstance(val, bool) or not ok_type or not math.isfinite(val):
        raise ConfigError(field, val, f"{kind} in {_range(lo, hi, lo_open, hi_open)}")
    if (lo is not None and (val < lo or (lo_open and val == lo))) or (
        hi is not None and (val > hi or (hi_open and val == hi))
    ):
        raise ConfigError(field, val, f"{kind} in {_range(lo, hi, lo_open, hi_open)}")
    return val


def check_choice(cfg: Mapping, field: str, choices: Iterable[Any]) -> Any:
    val = get(cfg, field)
    choices = list(choices)
    if val not in choices:
        raise ConfigError(field, val, "one of " + ", ".join(map(repr, choices)))
    return val


def _range(lo, hi, lo_open, hi_open) -> str:
    left = "(" if lo_open or lo is None else "["
    right = ")" if hi_open or hi is None else "]"
    return f"{left}{'-inf' if lo is None else lo}, {'inf' if hi is None else hi}{right}"


def config_hash(*parts: Any) -> str:
    """Stable short hash of JSON-serialisable parts (configs, input hashes) for caching."""
    blob = json.dumps(parts, sort_keys=True, default=str).encode()
    return hashlib.sha256(blob).hexdigest()[:16]


def launcher_rank() -> int:
    """This process's rank as the MPI launcher set it (MPICH/Hydra, Open MPI, PMIx); 0
    when not started by one. Read from the environment: no MPI import for a message."""
    for key in ("PMI_RANK", "OMPI_COMM_WORLD_RANK", "PMIX_RANK"):
        try:
            return int(os.environ[key])
        except (KeyError, ValueError):
            continue
    return 0


def _interrupt(signum, _frame):
    import signal

    raise KeyboardInterrupt(signal.Signals(signum).name)


def cli_main(main: Callable[[list[str] | None], int | None]) -> Callable[[list[str] | None], int]:
    """Wrap a CLI entry point: ConfigError -> one line on stderr and exit status 2. A tool
    started by a workflow (common.lifeline.spawn) also ends when the workflow dies. SIGTERM
    (a batch system, `kill`) interrupts as Ctrl-C does, so that the tools this one started
    are ended first and keep their checkpoints (the DEM and the FEM install their own
    handler, which stops them after a checkpoint)."""

    def wrapped(argv: list[str] | None = None) -> int:
        import signal

        from common.lifeline import watch_parent

        watch_parent()
        old = signal.getsignal(signal.SIGTERM)
        if old == signal.SIG_DFL:
            signal.signal(signal.SIGTERM, _interrupt)
        try:
            return int(main(argv) or 0)
        except ConfigError as err:
            if launcher_rank() == 0:    # under mpirun every rank refuses; one says why
                print(f"error: {err}", file=sys.stderr)
            return EXIT_CONFIG
        except KeyboardInterrupt:
            print("interrupted", file=sys.stderr)
            return 130
        finally:
            if old == signal.SIG_DFL:
                signal.signal(signal.SIGTERM, old)

    wrapped.__doc__ = main.__doc__
    return wrapped

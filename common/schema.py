"""One schema per CLI: every config key or option with its default, unit, allowed values and
help, in one place that the validation, the `--help` text and the reference pages all read.

A `Param` is one key (a dotted TOML path such as ``material.E_n``, or an argparse `dest` such
as ``n_points`` with its ``flag`` ``--n-points``). `Schema.defaults()` builds the nested
default dict, `Schema.check(cfg, key)` validates a value against the key's range or choices
(raising `common.config.ConfigError`; a range that depends on other keys is passed in as an
override, and `allowed` says it in words for the docs), `Schema.add_arguments` declares CLI
options with their defaults and `choices=`, and `Schema.markdown()` is the reference table
that `python -m tools.gen_docs` writes into docs/*.md.
"""

from __future__ import annotations

import argparse
import copy
import textwrap
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, replace
from typing import Any

from common.config import ConfigError, _range, check_choice, check_number, get

MISSING = object()


@dataclass(frozen=True)
class Param:
    key: str
    default: Any
    unit: str = ""
    help: str = ""
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False
    integer: bool = False
    choices: tuple | None = None
    allowed: str = ""         # the allowed values in words (ranges that depend on other keys)
    flag: str = ""            # CLI option string ("--n-points"); "" for a TOML key/positional
    metavar: str | None = None

    @property
    def dest(self) -> str:
        """The argparse attribute (the last part of the key: "run.n_points" -> n_points)."""
        return self.key.rsplit(".", 1)[-1]

    # -- validation ---------------------------------------------------------------------
    def check(self, cfg: Mapping, **override) -> Any:
        """Validate cfg[key] (ConfigError(field, value, allowed) on failure); return it."""
        field = override.pop("field", self.key)
        return self.check_value(get(cfg, self.key), field, **override)

    def check_value(self, val: Any, field: str | None = None, **override) -> Any:
        """Validate one value; `override` replaces bounds or choices that depend on other
        keys (lo=..., hi=..., choices=...)."""
        field = field or self.key
        cfg = _nest(field, val)
        choices = override.pop("choices", self.choices)
        if choices is not None:
            return check_choice(cfg, field, choices)
        if isinstance(self.default, bool):
            if not isinstance(val, bool):
                raise ConfigError(field, val, "true or false")
            return val
        b = {k: getattr(self, k) for k in ("lo", "hi", "lo_open", "hi_open", "integer")}
        b.update(override)
        return check_number(cfg, field, **b)

    # -- documentation ------------------------------------------------------------------
    def allowed_text(self) -> str:
        if self.allowed:
            return self.allowed
        if self.choices is not None:
            return ", ".join(_fmt(c) for c in self.choices)
        if isinstance(self.default, bool):
            return "true, false"
        if self.lo is None and self.hi is None:
            if self.integer:
                return "an integer"
            return "a number" if isinstance(self.default, int | float) else ""
        kind = "integer" if self.integer else "number"
        return f"{kind} in {_range(self.lo, self.hi, self.lo_open, self.hi_open)}"

    def help_text(self) -> str:
        """The --help line: the help, then the allowed values and the default."""
        bits = [self.help] if self.help else []
        if self.unit:
            bits.append(f"[{self.unit}]")
        allowed = self.allowed_text()
        if (self.choices is None and allowed and allowed not in self.help
                and allowed not in ("a number", "an integer") and not isinstance(self.default, bool)):
            bits.append(f"({allowed})")
        if self.choices is not None and self.metavar:       # choices hidden by the metavar
            bits.append("(" + ", ".join(map(str, self.choices)) + ")")
        if self.default not in (None, MISSING, [], {}) and not isinstance(self.default, bool):
            bits.append(f"(default: {self.default})")
        return " ".join(bits).replace("%", "%%")


def _nest(field: str, val: Any) -> dict:
    """{"a": {"b": val}} for field "a.b" (check_number / check_choice read dotted fields)."""
    out: dict = {}
    node = out
    parts = field.split(".")
    for p in parts[:-1]:
        node = node.setdefault(p, {})
    node[parts[-1]] = val
    return out


def _fmt(v: Any) -> str:
    """A value as the user writes it in TOML."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return f'"{v}"'
    if isinstance(v, float):
        if v != 0 and (abs(v) >= 1e4 or abs(v) < 1e-3):
            return f"{v:.4g}".replace("e-0", "e-").replace("e+0", "e").replace("e+", "e")
        return repr(v)
    if isinstance(v, int):
        return f"{v:_}" if abs(v) >= 100_000 else str(v)
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_fmt(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{}" if not v else "{" + ", ".join(f"{k} = {_fmt(x)}" for k, x in v.items()) + "}"
    return str(v)


class Schema:
    """An ordered set of Params (the order of the docs and of the default dict)."""

    def __init__(self, name: str, params: Iterable[Param], title: str = "", prog: str = ""):
        self.name, self.title, self.prog = name, title, prog
        self.params = list(params)
        self._by_key = {p.key: p for p in self.params}
        if len(self._by_key) != len(self.params):
            raise ValueError(f"schema {name}: duplicate keys")

    def __getitem__(self, key: str) -> Param:
        return self._by_key[key]

    def __contains__(self, key: str) -> bool:
        return key in self._by_key

    def keys(self) -> list[str]:
        return [p.key for p in self.params]

    def defaults(self) -> dict:
        """The nested default dict (dotted keys become tables)."""
        out: dict = {}
        for p in self.params:
            if p.default is MISSING:
                continue
            node = out
            parts = p.key.split(".")
            for part in parts[:-1]:
                node = node.setdefault(part, {})
            node[parts[-1]] = copy.deepcopy(p.default)
        return out

    def check(self, cfg: Mapping, key: str, **override) -> Any:
        return self._by_key[key].check(cfg, **override)

    def with_defaults(self, **defaults) -> Schema:
        """The same schema with some defaults replaced (e.g. a stage's own values)."""
        return Schema(self.name, [replace(p, default=defaults[p.key]) if p.key in defaults
                                  else p for p in self.params], self.title, self.prog)

    # -- argparse -----------------------------------------------------------------------
    def add_arguments(self, parser: argparse.ArgumentParser, keys: Iterable[str], **extra):
        """Declare the CLI options `keys` on `parser` (defaults, choices and help from here).

        `extra` maps a key to further add_argument keywords (e.g. required=True)."""
        for key in keys:
            p = self._by_key[key]
            kw: dict = {"help": p.help_text()}
            if p.metavar:
                kw["metavar"] = p.metavar
            if isinstance(p.default, bool):
                kw["action"] = "store_true"
            else:
                if p.default is not MISSING:
                    kw["default"] = p.default
                if p.choices is not None:
                    kw["choices"] = p.choices
                typ = _type_of(p)
                if typ is not None:
                    kw["type"] = typ
            kw.update(extra.get(key, {}))
            if p.flag:
                parser.add_argument(*p.flag.split(","), dest=p.dest, **kw)
            else:
                parser.add_argument(p.dest, **kw)

    def parser(self, summary: str, examples: Iterable[str], exits: str, doc: str,
               commands: Mapping[str, str], extra: Mapping[str, dict] | None = None) -> Parser:
        """The CLI's parser: one subcommand per `commands` item (name -> one-line summary,
        also the first line of its --help), each with the schema's keys "NAME.*" as its
        arguments; `extra` as in add_arguments."""
        p, sub = _top_parser(self.prog, summary, examples, exits, doc)
        for name, text in commands.items():
            c = sub.add_parser(name, help=text, description=text)
            self.add_arguments(c, [k for k in self.keys() if k.startswith(name + ".")],
                               **(extra or {}))
        return p

    # -- docs ---------------------------------------------------------------------------
    def markdown(self, keys: Iterable[str] | None = None, sections: bool = True) -> str:
        """Reference table(s): key, default, unit, allowed values, meaning. With `sections`,
        one table per TOML table (`[material]`, ...), top-level keys first."""
        params = [self._by_key[k] for k in keys] if keys is not None else self.params
        groups: dict[str, list[Param]] = {}
        for p in params:
            sec = p.key.rsplit(".", 1)[0] if (sections and "." in p.key) else ""
            groups.setdefault(sec, []).append(p)
        parts = []
        for sec, ps in groups.items():
            if sec:
                parts.append(f"**`{self.prog} {sec}`**\n" if self.prog else f"**`[{sec}]`**\n")
            parts.append(_table(ps, strip=sec))
        return "\n".join(parts)


def _type_of(p: Param):
    if p.choices is not None:
        return type(p.choices[0]) if not isinstance(p.choices[0], str) else None
    if p.integer:
        return int
    if isinstance(p.default, float) or (p.default is None and p.unit):
        return float
    return None


def _table(params: list[Param], strip: str = "") -> str:
    head = "argument" if any(p.flag or p.default is MISSING for p in params) else "key"
    rows = [f"| {head} | default | unit | allowed | meaning |", "|---|---|---|---|---|"]
    for p in params:
        name = p.flag.split(",")[-1] if p.flag else p.key
        if strip and name.startswith(strip + "."):
            name = name[len(strip) + 1:]
        if not p.flag and p.default is MISSING:        # a positional argument
            name = p.metavar or p.dest.upper()
        default = "(required)" if p.default is MISSING else (
            "none" if p.default is None else _fmt(p.default))
        allowed = p.allowed_text()
        if p.flag and isinstance(p.default, bool):          # a switch
            default, allowed = "off", ""
        cells = [f"`{name}`", f"`{default}`" if default not in ("none", "off", "(required)")
                 else default, p.unit, allowed, p.help]
        rows.append("| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |")
    return "\n".join(rows) + "\n"


class Parser(argparse.ArgumentParser):
    """argparse with the project's error convention: a value outside `choices=` is a
    ConfigError (one line `invalid config: --FLAG = VALUE; allowed: ...`, exit status 2 via
    common.config.cli_main) instead of argparse's usage dump."""

    def _check_value(self, action, value):
        if action.choices is not None and value not in action.choices:
            field = action.option_strings[-1] if action.option_strings else action.dest
            raise ConfigError(field, value, "one of " + ", ".join(map(repr, action.choices)))


def _top_parser(prog: str, summary: str, examples: Iterable[str], exits: str,
                doc: str) -> tuple[Parser, argparse._SubParsersAction]:
    """The top-level parser of a CLI in the style all five share: one summary, usage examples,
    the exit statuses and the reference page; returns (parser, subcommands)."""
    text = (textwrap.fill(summary, 88) + "\n\nexamples:\n" + "".join(f"  {e}\n" for e in examples)
            + "\n" + textwrap.fill(f"exit status: {exits}", 88, subsequent_indent="  ")
            + f"\nreference: {doc}")
    p = Parser(prog=prog, description=text, formatter_class=argparse.RawDescriptionHelpFormatter)
    return p, p.add_subparsers(dest="cmd", required=True, metavar="COMMAND")

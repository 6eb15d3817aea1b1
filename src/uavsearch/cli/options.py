"""The `--set NAME=VALUE` option every command with search parameters shares: one parser, one rule.

`add_set_argument(parser)` adds the repeatable option; each item is checked as argparse reads it
(form `NAME=VALUE`, a known `SearchParams` field not in `forbidden`, a valid value for that field),
so a bad item is an argparse error (exit code 2, usage and a message naming the field and value).
`parse_set(items)` turns the items into validated values, checking them together (some rules of
`SearchParams` join two fields, e.g. `p_min < p_peak`); it raises `SetError`, which `set_values`
turns into exit code 2 and an argparse-style message.

`grid_size` is written `MxN` or `M,N` (e.g. `60x60`, `60,60`); every other value is the field's text
as pydantic reads it (`1.5`, `3`, `true`).
"""

from __future__ import annotations

import argparse
import math
import re
import sys
from collections.abc import Iterable, Mapping
from typing import Any, NoReturn

from pydantic import ValidationError

from uavsearch.model.params import SearchParams

_GRID = re.compile(r"^\s*(\d+)\s*[xX,]\s*(\d+)\s*$")

SCENE_FIELDS: Mapping[str, str] = {
    "grid_size": "the grid comes from the scene",
    "n_uavs": "the UAV count comes from the scene",
}
"""The fields a mission process may not set: its scene fixes them."""


class SetError(ValueError):
    """A bad `--set` item or combination; the message starts with the item(s) and names the field."""


def split_item(item: str, *, forbidden: Mapping[str, str] | None = None) -> tuple[str, Any]:
    """`NAME=VALUE` as (name, value): the name a settable `SearchParams` field, `grid_size` a pair of ints."""
    name, sep, raw = item.partition("=")
    name = name.strip()
    if not sep or not name:
        raise SetError(f"{item!r}: expected NAME=VALUE")
    if name not in SearchParams.model_fields:
        raise SetError(f"{item}: unknown parameter {name!r}; see `uavsearch params`")
    if forbidden and name in forbidden:
        raise SetError(f"{item}: {name} is not settable here ({forbidden[name]})")
    if name != "grid_size":
        return name, raw
    m = _GRID.match(raw)
    if m is None:
        raise SetError(f"{item}: expected grid_size=MxN or M,N, e.g. 60x60")
    return name, (int(m.group(1)), int(m.group(2)))


def parse_set(
    items: Iterable[str] | None,
    *,
    forbidden: Mapping[str, str] | None = None,
    base: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """The validated values of `items` (later items win), on top of `base` (values not checked
    against `forbidden`); only the names given appear. Raises `SetError`."""
    values: dict[str, Any] = dict(base or {})
    given: dict[str, str] = {}
    for item in items or ():
        name, value = split_item(item, forbidden=forbidden)
        values[name] = value
        given[name] = item
    try:
        params = SearchParams(**values)
    except ValidationError as exc:
        raise SetError(_describe(exc, given)) from None
    return {name: getattr(params, name) for name in values}


def _describe(exc: ValidationError, given: Mapping[str, str]) -> str:
    """One line per pydantic error, naming the `--set` item (or the field) it is about."""
    lines = []
    for err in exc.errors():
        loc = err.get("loc") or ()
        name = str(loc[0]) if loc else ""
        if name in given:
            where = given[name]
        elif name:
            where = f"{name}={err.get('input')!r}"
        else:
            where = " ".join(given.values()) or "parameters"
        lines.append(f"{where}: {str(err['msg']).removeprefix('Value error, ')}")
    return "; ".join(lines)


class _SetItem:
    """argparse `type=` of `--set`: checks one item, returns it unchanged."""

    __name__ = "NAME=VALUE"  # argparse names the type in some messages

    def __init__(self, forbidden: Mapping[str, str] | None) -> None:
        self.forbidden = forbidden

    def __call__(self, item: str) -> str:
        try:
            name, value = split_item(item, forbidden=self.forbidden)
            SearchParams(**{name: value})
        except SetError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None
        except ValidationError as exc:
            # only this field's own errors: a rule joining two fields waits for parse_set
            errors = [e for e in exc.errors() if tuple(e.get("loc") or ())[:1] == (name,)]
            if errors:
                raise argparse.ArgumentTypeError(f"{item}: {errors[0]['msg']}") from None
        return item


def add_set_argument(
    parser: argparse.ArgumentParser | argparse._ArgumentGroup,
    *,
    forbidden: Mapping[str, str] | None = None,
    help: str = "override a SearchParams field (repeatable), e.g. --set eta=1.5",
) -> argparse.Action:
    """The repeatable `--set NAME=VALUE` option (dest `set`, a list of the items as given)."""
    return parser.add_argument(
        "--set",
        action="append",
        metavar="NAME=VALUE",
        type=_SetItem(forbidden),
        help=help,
    )


def params_from_args(args: argparse.Namespace) -> SearchParams:
    """SearchParams from --set NAME=VALUE overrides (and --early-balance)."""
    values = set_values(args)
    if getattr(args, "early_balance", False):
        values["early_balance"] = True
    return SearchParams(**values)


def set_values(
    args: argparse.Namespace,
    *,
    forbidden: Mapping[str, str] | None = None,
    base: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """`parse_set` of `args.set`; a bad combination exits with code 2, as argparse does."""
    try:
        return parse_set(getattr(args, "set", None), forbidden=forbidden, base=base)
    except SetError as exc:
        usage_error(f"argument --set: {exc}")


def usage_error(message: str, *, prog: str = "uavsearch") -> NoReturn:
    """What `parser.error` does where the parser is out of reach: the message on stderr, exit code 2."""
    print(f"{prog}: error: {message}", file=sys.stderr)
    raise SystemExit(2)


def _int_at_least(text: str, minimum: int) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < minimum:
        raise argparse.ArgumentTypeError(f"{value} must be >= {minimum}")
    return value


def non_negative_int(text: str) -> int:
    """An argparse type: an integer >= 0 (a seed; a bad value is argparse's error, exit code 2)."""
    return _int_at_least(text, 0)


def positive_int(text: str) -> int:
    """An argparse type: an integer >= 1 (a bad value is argparse's error, exit code 2)."""
    return _int_at_least(text, 1)


def positive_float(text: str) -> float:
    """An argparse type: a finite number > 0 (a bad value is argparse's error, exit code 2)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(value) or value <= 0:
        raise argparse.ArgumentTypeError(f"{text} must be a positive finite number")
    return value


def add_sweep_arguments(p: argparse.ArgumentParser, zenoh: bool = False) -> None:
    """--workers and --cluster, which exclude each other: where the trials run (never what they
    return: every trial is a pure function of its scene, method and parameters)."""
    title = "where the trials run (the results are the same either way)"
    g = p.add_argument_group(title).add_mutually_exclusive_group()
    g.add_argument(
        "--workers",
        type=positive_int,
        default=None,
        help="worker processes on this machine (default: every core; 1: in this process, one trial "
        "after the other)",
    )
    local = "; zenoh missions still fly here, one at a time" if zenoh else ""
    g.add_argument(
        "--cluster",
        metavar="ADDRESS",
        help="send the trials to the Dask scheduler at ADDRESS (tcp://HOST:PORT, started with `dask "
        "scheduler`; its `dask worker`s need uavsearch installed, and a profile given as a TOML path at "
        f"the same path){local}",
    )


class Parser(argparse.ArgumentParser):
    """An ArgumentParser whose usage errors are one line (`PROG: error: MESSAGE (see PROG --help)`)
    and exit code 2, for every subcommand (`add_subparsers` makes its parsers of the same class)."""

    def error(self, message: str) -> NoReturn:
        print(f"{self.prog}: error: {message} (see {self.prog} --help)", file=sys.stderr)
        raise SystemExit(2)

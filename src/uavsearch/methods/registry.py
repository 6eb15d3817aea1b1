"""The registry of search methods: every `MethodSpec` published under the Python entry-point group
`uavsearch.methods`, this package's eight (its `pyproject.toml`) and any other installed package's.

An outside method is a package of its own whose `pyproject.toml` names its spec, e.g.
`[project.entry-points."uavsearch.methods"] spiral = "spiral_method:METHOD"`; after
`pip install` it is found by `make_brain`, `--method` and `uavsearch methods` like the paper's.
The order is the paper's (Tables 5 and 6) for its methods, then by name. An entry point that fails
to load, or names something that is not a `MethodSpec` of its own name, is left out and kept in
`broken()` with the reason, so one broken package does not take the others down.
"""

from __future__ import annotations

import functools
from importlib.metadata import EntryPoint, entry_points

from uavsearch.methods.spec import MethodSpec

ENTRY_POINT_GROUP = "uavsearch.methods"


@functools.cache
def _scan() -> tuple[dict[str, MethodSpec], dict[str, str]]:
    found: dict[str, MethodSpec] = {}
    broken: dict[str, str] = {}
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        spec, why = _load(ep)
        if spec is None:
            broken[ep.name] = why
        elif ep.name in found:
            broken[ep.name] = f"{ep.value} registers a second method named {ep.name!r}"
        else:
            found[ep.name] = spec
    order = sorted(found.values(), key=lambda s: (s.paper_rank is None, s.paper_rank or 0, s.name))
    return {s.name: s for s in order}, broken


def _load(ep: EntryPoint) -> tuple[MethodSpec | None, str]:
    try:
        spec = ep.load()
    except Exception as exc:  # an outside package's import error must not break the others
        return None, f"{ep.value} does not load: {type(exc).__name__}: {exc}"
    if not isinstance(spec, MethodSpec):
        return None, f"{ep.value} is a {type(spec).__name__}, not a uavsearch.methods.MethodSpec"
    if spec.name != ep.name:
        return None, f"{ep.value} is method {spec.name!r}, registered as {ep.name!r}"
    return spec, ""


def available() -> dict[str, MethodSpec]:
    """Every method that loads, by name, in the paper's order then by name."""
    methods, _ = _scan()
    if not methods:
        raise RuntimeError(
            f"no search method is registered under the entry-point group {ENTRY_POINT_GROUP!r}: "
            "is uavsearch installed (pip install -e .)?"
        )
    return methods


def broken() -> dict[str, str]:
    """Entry points of the group that could not be used, with the reason."""
    return dict(_scan()[1])


def method_names() -> list[str]:
    return list(available())


def paper_methods() -> list[str]:
    """The eight methods of the paper's section 7.2, in the order of its tables."""
    return [n for n, s in available().items() if s.paper_rank is not None]


def get_method(name: str) -> MethodSpec:
    """The method registered as `name`; ValueError naming the choices otherwise."""
    methods = available()
    if name in methods:
        return methods[name]
    why = broken().get(name)
    if why is not None:
        raise ValueError(f"method {name!r} is installed but cannot be used: {why}")
    raise ValueError(f"unknown method {name!r}; choose one of {', '.join(methods)}")


def refresh() -> None:
    """Scan the entry points again (after installing a package in this process)."""
    _scan.cache_clear()

"""Output helpers every command shares: one JSON writer, one text-table formatter, one progress printer.

JSON is always valid: NaN and infinities become `null` (Python's `json` would write the invalid
tokens `NaN`/`Infinity`; its `default=` hook never sees floats), numpy scalars and arrays become
numbers and lists, tuples and sets become lists, pydantic models their `model_dump()`, paths
strings, bytes hex strings.

This module imports nothing of the project, so every room (`uavsearch`, `transport/`, `agents/`)
may use it.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, TextIO


def jsonable(obj: Any) -> Any:
    """`obj` as plain JSON values (see the module docstring for the conversions)."""
    if obj is None or isinstance(obj, (bool, str, int)):
        return obj
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, Mapping):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, (set, frozenset)):
        return [jsonable(v) for v in sorted(obj, key=repr)]
    if isinstance(obj, Path):
        return str(obj)
    if isinstance(obj, (bytes, bytearray)):
        return bytes(obj).hex()
    dump = getattr(obj, "model_dump", None)
    if callable(dump):
        return jsonable(dump(mode="json"))
    tolist = getattr(obj, "tolist", None)  # numpy scalars and arrays
    if callable(tolist):
        return jsonable(tolist())
    return str(obj)


def dumps(doc: Any, *, indent: int | None = 1) -> str:
    """Valid JSON text of `doc` (never `NaN`)."""
    return json.dumps(jsonable(doc), indent=indent, allow_nan=False)


def write_json(doc: Any, dest: str | Path, *, indent: int | None = 1) -> None:
    """Write `doc` as JSON to `dest`, or to stdout when `dest` is `"-"`; parent folders are made."""
    text = dumps(doc, indent=indent) + "\n"
    if str(dest) == "-":
        sys.stdout.write(text)
        sys.stdout.flush()
        return
    path = Path(dest)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text, encoding="utf-8")


def format_table(
    header: Sequence[str] | None,
    rows: Sequence[Sequence[Any]],
    *,
    widths: Sequence[int] | None = None,
    align: str | None = None,
    rule: bool = False,
    sep: str = " ",
) -> str:
    """Rows of cells under a header (none when `header` is None), one line each.

    `widths` default to the widest cell of each column; `align` is one character per column,
    `<` or `>` (default: first column left, the others right); `rule` adds a line of dashes under the
    header. Cells are `str()`-ed, floats first rounded to 4 significant digits (format a float
    yourself for another precision); a cell wider than its column widens its line only.
    """
    cells = [[_cell(v) for v in row] for row in rows]
    if header is not None:
        n = len(header)
    else:
        n = len(widths) if widths is not None else len(cells[0]) if cells else 0
    if any(len(r) != n for r in cells):
        raise ValueError(f"every row needs {n} cells")
    if widths is None:
        heads = [len(h) for h in header] if header is not None else [0] * n
        widths = [max([heads[i], *(len(r[i]) for r in cells)]) for i in range(n)]
    if align is None:
        align = "<" + ">" * (n - 1)
    if len(widths) != n or len(align) != n:
        raise ValueError(f"widths and align need {n} entries")

    def line(values: Sequence[str]) -> str:
        return sep.join(f"{v:{a}{w}}" for v, a, w in zip(values, align, widths, strict=True))

    out = []
    if header is not None:
        head = line(list(header))
        out.append(head)
        if rule:
            out.append("-" * len(head))
    out.extend(line(r) for r in cells)
    return "\n".join(out)


def format_pairs(pairs: Sequence[tuple[str, Any]]) -> str:
    """A two-column `name  value` listing (the metrics tables of a single run)."""
    if not pairs:
        return ""
    w = max(len(k) for k, _ in pairs)
    return "\n".join(f"{k:<{w}}  {_cell(v)}" for k, v in pairs)


def _cell(v: Any) -> str:
    if isinstance(v, float):
        return "nan" if math.isnan(v) else f"{v:.4g}"
    return str(v)


class Progress:
    """Progress lines on stderr, `[label  12.3s] text`, or nothing when disabled.

    `clock` is injectable so that a run under a virtual clock reports its own time."""

    def __init__(
        self,
        label: str,
        *,
        enabled: bool = True,
        stream: TextIO | None = None,
        clock: Any = time.monotonic,
    ) -> None:
        self.label = label
        self.enabled = enabled
        self.stream = stream
        self.clock = clock
        self.t0 = clock()

    def restart(self) -> None:
        self.t0 = self.clock()

    @property
    def elapsed(self) -> float:
        return float(self.clock() - self.t0)

    def __call__(self, text: str) -> None:
        if self.enabled:
            stream = self.stream or sys.stderr
            print(f"[{self.label} {self.elapsed:6.1f}s] {text}", file=stream, flush=True)


def one_line(exc: BaseException) -> str:
    """An exception as one line: a pydantic validation error as its first field and message."""
    errors = getattr(exc, "errors", None)
    if callable(errors):
        try:
            first = errors()[0]
            msg = str(first.get("msg", exc)).removeprefix("Value error, ")
            where = ".".join(str(x) for x in first.get("loc", ()))
            return f"{where}: {msg}" if where else msg  # a whole-model check names its fields itself
        except (TypeError, IndexError, KeyError):
            pass
    return str(exc).splitlines()[0] if str(exc) else type(exc).__name__


def check_writable(out: str | Path | None, json_path: str | None) -> None:
    """Refuse an --out folder or a --json file that cannot be written (ValueError naming it), so that a
    command checks them before hours of trials, not after. Both are judged before either folder is
    made, so that a refusal of one leaves no empty folder of the other behind."""
    json_file = Path(json_path) if json_path and json_path != "-" else None
    if out:
        _refuse_unmakeable(f"--out {out}: cannot write there", Path(out))
    if json_file is not None:
        parent = json_file.resolve().parent
        _refuse_unmakeable(f"--json {json_path}: cannot write in {parent}", parent)
    made = None if not out or os.path.exists(out) else Path(out).absolute()
    if out:
        try:
            Path(out).mkdir(parents=True, exist_ok=True)
            probe = Path(out) / ".write-test"
            probe.write_bytes(b"")
            probe.unlink()
        except OSError as exc:
            raise ValueError(f"--out {out}: cannot write there ({exc.strerror or exc})") from None
    if json_file is not None:
        try:
            _check_json_target(json_path, json_file, parent)
        except ValueError:
            if made is not None:  # (what the pre-check could not foresee: a full disk, a quota)
                with contextlib.suppress(OSError):
                    made.rmdir()  # the folder this call made, if it is still empty
            raise


def _check_json_target(json_path: str | None, json_file: Path, parent: Path) -> None:
    try:
        parent.mkdir(parents=True, exist_ok=True)  # as `write_json` would, but before the work
    except OSError as exc:
        why = exc.strerror or exc
        raise ValueError(f"--json {json_path}: cannot write in {parent} ({why})") from None
    if not os.access(json_file if json_file.exists() else parent, os.W_OK):  # a file of ours may be
        raise ValueError(f"--json {json_path}: cannot write in {parent}")


def refused_output(command: str, out: str | Path | None, json_path: str | None) -> bool:
    """`check_writable`, with its refusal printed on stderr as `uavsearch COMMAND: ...`; True when
    refused (the command then exits 2)."""
    try:
        check_writable(out, json_path)
    except ValueError as exc:
        print(f"uavsearch {command}: {exc}", file=sys.stderr)
        return True
    return False


def _refuse_unmakeable(refusal: str, folder: Path) -> None:
    """ValueError(`refusal` and why) when `folder` cannot be made or written: an existing part of
    it is a file, or its deepest existing folder refuses this user (nothing is created here)."""
    existing = folder.absolute()
    # (`os.path` answers False where `Path.exists` raises: a folder this user may not search)
    while not os.path.exists(existing) and existing != existing.parent:
        existing = existing.parent
    if not os.path.isdir(existing):
        raise ValueError(f"{refusal} ({existing} is not a folder)")
    if not os.access(existing, os.W_OK | os.X_OK):
        raise ValueError(f"{refusal} (permission denied in {existing})")

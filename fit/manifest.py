"""The drawings of a batch (``diffhair fit-batch MANIFEST``): a CSV file with a header row, a JSON
Lines file, or a folder of drawings.

Each row names one drawing (``path``, relative to the manifest's folder) and, optionally, what
``diffhair fit`` would be told of it: ``head_box`` (``X0,Y0,X1,Y1``, quoted in CSV), ``mode``,
``hair_mask``, ``template``, ``seed``; an empty field takes the batch's default. A manifest that
cannot be read at all is refused (one line, exit 2); a row whose values are wrong is a failed
drawing of the batch, reported in its summary, and the others go on.
"""

from __future__ import annotations

import csv
import io
import json
import re
from dataclasses import dataclass
from pathlib import Path

from diffhair.errors import DiffhairError

from .layered import SUFFIXES as LAYERED_SUFFIXES

FIELDS = ("path", "head_box", "mode", "hair_mask", "template", "seed")
#: What a folder given as the manifest contributes: its drawings, not masks (``NAME.hair.png``)
#: or line-art versions (``NAME.lines.png``) beside them.
DRAWING_SUFFIXES = (".png", ".jpg", ".jpeg", ".webp") + LAYERED_SUFFIXES


@dataclass(frozen=True)
class Job:
    """One drawing of a batch: where it is, what its row says, and its output folder's name."""

    row: int  # the manifest's line (CSV: counting the header), or the folder's listing order from 1
    path: str  # absolute, or the row's text where it has none (a failed job)
    name: str  # its output folder under the batch's --out
    head_box: str | None = None  # as written; parsed against the drawing's size when it is fitted
    mode: str | None = None
    hair_mask: str | None = None
    template: str | None = None
    seed: str | None = None
    problem: str | None = None  # what is wrong with the row itself: the job fails with this

    def describe(self) -> str:
        return f"row {self.row} ({self.path})"


def read_manifest(source: str | Path) -> list[Job]:
    """The jobs of a manifest (``.csv``, ``.jsonl``/``.ndjson``) or of a folder of drawings."""
    source = Path(source)
    if source.is_dir():
        return _named([(i + 1, {"path": str(p)}) for i, p in enumerate(_drawings_in(source))], source)
    try:
        text = source.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise DiffhairError(f"{source}: no such manifest or folder") from None
    except UnicodeDecodeError:
        raise DiffhairError(f"{source}: not a text file (a manifest is CSV or JSON Lines, UTF-8)") from None
    except OSError as e:
        raise DiffhairError(f"{source}: cannot read the manifest ({e.strerror or e})") from None
    suffix = source.suffix.lower()
    if suffix == ".csv":
        rows = _csv_rows(text, source)
    elif suffix in (".jsonl", ".ndjson"):
        rows = _jsonl_rows(text, source)
    else:
        raise DiffhairError(f"{source}: expected a .csv or .jsonl manifest, or a folder of drawings")
    if not rows:
        raise DiffhairError(f"{source}: the manifest lists no drawings")
    return _named(rows, source.parent)


def _drawings_in(folder: Path) -> list[Path]:
    found = [p for p in sorted(folder.iterdir()) if p.is_file() and not p.name.startswith(".")
             and p.suffix.lower() in DRAWING_SUFFIXES and p.stem.count(".") == 0]
    if not found:
        raise DiffhairError(f"{folder}: no drawings in the folder ({', '.join(DRAWING_SUFFIXES)})")
    return found


def _csv_rows(text: str, source: Path) -> list[tuple[int, dict]]:
    reader = csv.DictReader(io.StringIO(text))
    header = [h.strip() for h in (reader.fieldnames or [])]
    if "path" not in header:
        raise DiffhairError(f"{source}: the header row has no 'path' column (columns: {', '.join(FIELDS)})")
    _check_columns(header, source)
    rows = []
    try:
        for values in reader:
            if not any((v or "").strip() for k, v in values.items() if k is not None):
                continue  # a blank line
            rows.append((reader.line_num, {(k or "").strip(): v for k, v in values.items()}))
    except csv.Error as e:
        raise DiffhairError(f"{source}: line {reader.line_num}: not CSV ({e})") from None
    return rows


def _jsonl_rows(text: str, source: Path) -> list[tuple[int, dict]]:
    rows, columns = [], set()
    for n, line in enumerate(text.splitlines(), start=1):
        if not line.strip():
            continue
        try:
            values = json.loads(line)
        except json.JSONDecodeError as e:
            raise DiffhairError(f"{source}: line {n}: not JSON ({e.msg})") from None
        if not isinstance(values, dict):
            raise DiffhairError(f"{source}: line {n}: expected a JSON object, got a {type(values).__name__}")
        columns |= set(values)
        rows.append((n, values))
    _check_columns(sorted(columns), source)
    return rows


def _check_columns(columns, source: Path) -> None:
    unknown = [c for c in columns if c not in FIELDS]
    if unknown:  # a misspelt column would be dropped unseen: every fit would run with the default
        raise DiffhairError(f"{source}: unknown column {', '.join(map(repr, unknown))} "
                            f"(a manifest has {', '.join(FIELDS)})")


def _named(rows: list[tuple[int, dict]], base: Path) -> list[Job]:
    """Jobs with their paths made absolute and output folders named after the drawings (a name
    met again in manifest order gets -2, -3, ...: the same manifest always names them alike)."""
    jobs, taken = [], set()
    for row, values in rows:
        fields, problem = {}, None
        for key in FIELDS:
            v = values.get(key)
            if v is None or (isinstance(v, str) and not v.strip()):
                continue
            if key == "head_box" and isinstance(v, list) and all(isinstance(x, (int, float)) for x in v):
                v = ",".join(map(str, v))  # JSON Lines may give the box as a list of numbers
            if key == "seed" and isinstance(v, int) and not isinstance(v, bool):
                v = str(v)
            if not isinstance(v, str):
                problem = problem or f"{key}: expected text, got {json.dumps(v)}"
                continue
            fields[key] = v.strip()
        path = fields.pop("path", None)
        if path is None:
            problem = problem or "no path"
            path = ""
        else:
            path = str((base / path).resolve()) if not Path(path).is_absolute() else path
        if fields.get("hair_mask") and not Path(fields["hair_mask"]).is_absolute():
            fields["hair_mask"] = str((base / fields["hair_mask"]).resolve())
        stem = re.sub(r"[^\w.-]+", "_", Path(path).stem).strip("._") or f"row{row}"
        name, k = stem, 2
        while name in taken:
            name, k = f"{stem}-{k}", k + 1
        taken.add(name)
        jobs.append(Job(row=row, path=path, name=name, problem=problem, **fields))
    return jobs

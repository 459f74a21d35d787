"""The registry of shipped models: ``agents/shipped/models.json``, one record per file (name, kind, what taught it,
the command that trains it, its held-out results, sha256). ``agents.load(NAME, kind=...)`` resolves its names;
``"default"`` is an alias of the record marked default for a kind; ``segarm models`` prints it."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

SHIPPED = Path(__file__).parent / "shipped"  # (read at each call: a test may point it at a scratch copy)
FIELDS = ("name", "file", "kind", "default", "description", "teacher", "command", "seed", "arm_steps", "wall_time_s",
          "results", "sha256")  # every record has these; a hierarchy also names its local policy's teacher
KINDS = {"coordinator": "hierarchical"}  # (the loader's kinds that read a hierarchical record)


def manifest() -> Path:
    return SHIPPED / "models.json"


def records() -> list[dict]:
    """Every model's record, in the manifest's order."""
    return json.loads(manifest().read_text())["models"]


def find(name: str, kind: str | None = None, num_segments: int | None = None) -> dict | None:
    """The record called ``name`` or aliased so (``"default"``: the default of ``kind``, a per-N one first for
    ``num_segments``), or ``None``; a name of another kind than ``kind`` is a ``ValueError``."""
    want = KINDS.get(kind, kind)
    all_ = records()
    if name == "default":
        found = [r for r in all_ if r["default"] and r["kind"] == want]
        per_n = [r for r in found if r.get("num_segments") == num_segments]
        return (per_n or [r for r in found if "num_segments" not in r] or [None])[0]
    record = next((r for r in all_ if name == r["name"] or name in r.get("aliases", ())), None)
    # (kind "local" takes a hierarchy too: the local policy it embeds)
    if record is not None and want is not None and record["kind"] != want and want != "local":
        raise ValueError(f"checkpoint {name!r}: a shipped {record['kind']} model, not {want}")
    return record


def path(record: dict) -> Path:
    return SHIPPED / record["file"]


def sha256(file: Path) -> str:
    return hashlib.sha256(Path(file).read_bytes()).hexdigest()


def register(record: dict) -> None:
    """Add ``record`` to the manifest (replacing one of its name); ``record["default"]`` takes the default of its
    kind (and N) from the others."""
    data = json.loads(manifest().read_text())
    others = [r for r in data["models"] if r["name"] != record["name"]]
    if record["default"]:
        for r in others:
            if r["kind"] == record["kind"] and r.get("num_segments") == record.get("num_segments"):
                r["default"] = False
    data["models"] = [*others, record]
    manifest().write_text(json.dumps(data, indent=1) + "\n")


def table() -> str:
    """The manifest as a markdown table: name, kind, teacher, arm-steps, file."""
    rows = ["| name | kind | teacher (goal-setter; local policy) | arm-steps | file |", "|---|---|---|---|---|"]
    for r in records():
        also = [*(["default"] if r["default"] else []), *r.get("aliases", ())]
        name = f"`{r['name']}`" + (f" ({', '.join(also)})" if also else "")
        teacher = r["teacher"] + (f"; {r['local_teacher']}" if "local_teacher" in r else "")
        steps = "-" if r["arm_steps"] is None else f"{r['arm_steps']:,}"  # (unknown for a model shipped by --ship)
        rows.append(f"| {name} | {r['kind']} | {teacher} | {steps} | {r['file']} |")
    return "\n".join(rows)


def problems() -> list[str]:
    """What is wrong between the manifest and the shipped files: a file with no record, a record with no file, a
    checksum that is not its file's."""
    files = {p.name for p in SHIPPED.glob("*.pt")}
    listed = {r["file"]: r for r in records()}
    out = [f"{f}: shipped, not in models.json" for f in sorted(files - set(listed))]
    out += [f"{r['name']}: no file {f}" for f, r in listed.items() if f not in files]
    out += [f"{r['name']}: sha256 is not {f}'s (update models.json)" for f, r in listed.items()
            if f in files and r["sha256"] != sha256(SHIPPED / f)]
    return out

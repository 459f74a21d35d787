"""The docs follow the code: the README's Python blocks and every script in examples/ run as they are (in a
scratch folder), the reference's option table (docs/reference.md) lists every ``EnvConfig`` field, its observation
and state tables follow the declarations in ``record``, the README stays a short guide, and no doc points outside
the repository."""

import dataclasses
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

import segmented_arm_env
from segmented_arm_env.engine import record

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()
REFERENCE = (ROOT / "docs" / "reference.md").read_text()  # the option, observation and CLI tables
BLOCKS = re.findall(r"```python\n(.*?)```", README, flags=re.S)
EXAMPLES = sorted((ROOT / "examples").glob("*.py"))
DOCS = [ROOT / "README.md", ROOT / "benchmarks" / "RESULTS.md", *sorted((ROOT / "docs").glob("**/*.md"))]
MAX_PROSE_WORDS = 1500
MAX_WORDS = 2500  # in all, tables and code included (`wc -w README.md`)


def _run(args: list[str], cwd: Path) -> None:
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"), "PYTHONPATH": str(ROOT)}
    out = subprocess.run([sys.executable, *args], cwd=cwd, env=env, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]


def _section(text: str, heading: str) -> str:
    """The body of the markdown section whose heading line is ``heading`` (up to the next heading of any level)."""
    lines = text.splitlines()
    start = next((i for i, line in enumerate(lines) if line.strip() == heading), None)
    assert start is not None, f"no section {heading!r}"
    body = []
    for line in lines[start + 1 :]:
        if line.startswith("#"):
            break
        body.append(line)
    return "\n".join(body)


def _table_names(section: str) -> list[str]:
    """The backticked names in the first column of the section's table rows, in order (``| `name` | ...``)."""
    names = []
    for line in section.splitlines():
        m = re.match(r"\|\s*`([^`]+)`\s*\|", line.strip())
        if m:
            names.append(m.group(1))
    return names


def _table_rows(section: str) -> list[list[str]]:
    return [[c.strip() for c in line.strip().strip("|").split("|")] for line in section.splitlines()
            if line.strip().startswith("|")]


def prose_words(text: str) -> int:
    """Words outside fenced code blocks and tables."""
    text = re.sub(r"```.*?```", "", text, flags=re.S)
    return sum(len(line.split()) for line in text.splitlines() if not line.lstrip().startswith("|"))


@pytest.mark.parametrize("code", BLOCKS, ids=[f"block{i}" for i in range(len(BLOCKS))])
def test_readme_python_block_runs(code, tmp_path):
    _run(["-c", code], tmp_path)


@pytest.mark.parametrize("script", EXAMPLES, ids=[p.stem for p in EXAMPLES])
def test_example_runs(script, tmp_path):
    _run([str(script)], tmp_path)


def test_readme_blocks_use_public_api_only():
    """Python blocks import only the packages' top level (deep modules are free to move)."""
    for code in BLOCKS:
        for line in code.splitlines():
            assert not re.match(r"\s*(from|import)\s+(segmented_arm_env|agents)\.", line), line
        assert not re.search(r"\b(segmented_arm_env|sae|agents)\.[a-z_]+\.", code.replace("agents.load(", "")), code


def test_options_table_lists_every_config_field():
    documented = _table_names(_section(REFERENCE, "## Options"))
    fields = [f.name for f in dataclasses.fields(segmented_arm_env.EnvConfig)]
    missing = [name for name in fields if name not in documented]
    assert not missing, f"EnvConfig fields missing from the option table of docs/reference.md: {missing}"
    stale = [name for name in documented if name not in fields]
    assert not stale, f"docs/reference.md option table rows that are not EnvConfig fields: {stale}"
    assert len(documented) == len(set(documented)), "an option is listed twice"


def test_options_table_defaults_match_the_code():
    defaults = {f.name: f.default for f in dataclasses.fields(segmented_arm_env.EnvConfig)
                if f.default is not dataclasses.MISSING}
    for row in _table_rows(_section(REFERENCE, "## Options")):
        name = row[0].strip("`")
        if name in defaults:
            assert row[1] == f"`{defaults[name]!r}`".replace("'", '"'), (name, row[1], defaults[name])


def _declared_rows(section: str) -> list[tuple[str, str]]:
    """(name, size) of the section's table rows whose first cell is a backticked name."""
    return [(r[0].strip("`"), r[1]) for r in _table_rows(section) if r[0].startswith("`")]


def _size(field) -> str:
    return f"{field.size}N" if field.per_segment else str(field.size)


def test_segment_observation_table_is_the_declaration():
    section = _section(REFERENCE, "### Segment observation")
    rows = _declared_rows(section)
    assert rows[:-3] == [(f.name, _size(f)) for f in record.SEGMENT], "segment fields as record.SEGMENT declares"
    (name, size), obstacle, health = rows[-3:]
    assert name == "neighbour" and size.startswith(str(record.SLOT_SIZE)), rows[-3]
    assert obstacle == ("obstacle", f"{record.size(record.OBSTACLE_SLOT, 1)} per slot") and health == ("health", "6")
    line = next(line for line in section.splitlines() if line.startswith("| `obstacle`"))
    assert re.findall(r"`(\w+)` \((\d+)", line) == [(f.name, str(f.size)) for f in record.OBSTACLE_SLOT], line
    slot = next(line for line in section.splitlines() if line.startswith("| `neighbour`"))
    assert re.findall(r"`(\w+)` \((\d+)", slot) == [(f.name, str(f.size)) for f in record.SLOT], slot
    assert f"{record.SEGMENT_CORE} + {2 * record.SLOT_SIZE} * neighbor_depth" in section
    assert list(record.SEGMENT_FIELDS) == [f.name for f in record.SEGMENT]


def test_goal_setter_and_state_tables_are_the_declarations():
    section = _section(REFERENCE, "### Goal-setter observation (`coordinator_0`) and `state()`")
    tables = [[]]
    for line in section.splitlines():
        if line.strip().startswith("|"):
            tables[-1].append(line)
        elif tables[-1]:
            tables.append([])
    coordinator, state = (_declared_rows("\n".join(t)) for t in tables if t)
    assert coordinator[:-1] == [(f.name, _size(f)) for f in record.COORDINATOR]
    assert coordinator[-1] == ("obstacle", f"{record.size(record.COORDINATOR_OBSTACLE, 1)} per slot")
    assert state[:-2] == [(f.name, _size(f)) for f in record.STATE]
    assert state[-2:] == [("obstacle", f"{record.size(record.STATE_OBSTACLE, 1)} per slot"), ("health", "6N")]
    for n in (1, 4, 7):
        assert record.coordinator_obs_size(n) == 6 * n + 8 and record.state_size(n) == 12 * n + 4
    for doc in (README, REFERENCE):
        assert "`6N + 8`" in doc and "`12N + 4`" in doc


def test_readme_prose_is_short():
    words = prose_words(README)
    assert words <= MAX_PROSE_WORDS, f"README prose is {words} words (limit {MAX_PROSE_WORDS}); move details out"


def test_readme_is_short_in_all():
    words = len(README.split())
    assert words <= MAX_WORDS, f"README is {words} words in all (limit {MAX_WORDS}); move details to docs/"


def test_quickstart_is_make_demo_then_make_test():
    commands = [line.split("#")[0].strip() for line in _section(README, "## Quickstart").splitlines()
                if line.startswith("make ")]
    assert commands == ["make demo", "make test"]


@pytest.mark.parametrize("doc", DOCS, ids=[str(p.relative_to(ROOT)) for p in DOCS])
def test_docs_stay_inside_the_repository(doc):
    text = doc.read_text()
    for pattern in (r"DESIGN\.md", r"\.\./", r"shared/", r"seeds/\d", r"(?<![\w.])/tmp/", r"(?<![\w.])/work/"):
        assert not re.search(pattern, text), f"{doc.name} refers outside the repository: {pattern}"
    for target in re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", text):  # relative markdown links must exist
        if not re.match(r"[a-z]+://", target):
            assert (doc.parent / target).exists(), f"{doc.name}: broken link {target}"


def test_readme_lists_every_shipped_model_and_its_teacher():
    """The README's model table has a row for every record of agents/shipped/models.json, and says what taught it."""
    from agents import registry

    rows = {r[0].split("`")[1]: r for r in _table_rows(_section(README, "## Shipped models"))[2:]}
    for model in registry.records():
        assert model["name"] in rows, model["name"]
        assert rows[model["name"]][1] == model["kind"] and rows[model["name"]][2], model["name"]

"""The repository speaks of itself: what was found, and a date where time matters; not of the sittings of work that
found it (the word is spelt in pieces here so that this file passes its own check)."""

import re
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_no_file_speaks_of_its_work_sittings():
    files = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True).stdout.split()
    word = re.compile(r"\b" + "sess" + r"ions?\b", re.I)
    hits = []
    for name in files:
        path = ROOT / name
        if path.suffix in (".pt", ".npz", ".png", ".gif") or not path.is_file():
            continue
        text = path.read_text(errors="ignore")
        hits += [f"{name}:{i + 1}" for i, line in enumerate(text.splitlines()) if word.search(line)]
    assert not hits, hits

"""What ``segarm evaluate`` writes beside its JSON: the episodes as CSV, the summary as markdown, a PNG plot."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from segmented_arm_env.bench import markdown_table

from ..curves import write_rows


def _cell(value) -> str:
    if isinstance(value, float):
        return f"{value:.4g}"
    if isinstance(value, list | dict):
        return json.dumps(value)
    return str(value)


def write_report(result: dict, records: list[dict], out: str | Path) -> dict[str, str]:
    """``out``/evaluate.csv (one row per record: episode, or episode and segment for the local task),
    evaluate.md (the result as a table) and evaluate.png (the final errors of successes and failures).
    Returns the three paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths = {kind: out / f"evaluate.{kind}" for kind in ("csv", "md", "png")}
    write_rows(paths["csv"], records)
    title = (f"segarm evaluate {result.get('checkpoint', '')}: task {result.get('task')}, "
             f"{result.get('num_segments')} segments, {result.get('episodes')} episodes from seed {result.get('seed')}")
    paths["md"].write_text(f"{title}\n\n" + markdown_table(["key", "value"], [[k, _cell(v)] for k, v in result.items()])
                           + "\n")
    errors = np.array([r["final_error"] for r in records], dtype=float)
    success = np.array([bool(r["success"]) for r in records])
    fig, ax = plt.subplots(figsize=(5.5, 3.5))
    positive = errors[errors > 0]
    lo, hi = (positive.min(), positive.max()) if positive.size else (1e-3, 1.0)
    bins = np.geomspace(min(lo, 1e-3), max(hi, 1e-2), 41)  # (log bins: errors span mm to m)
    ax.hist([errors[success], errors[~success]], bins=bins, stacked=True, label=["success", "failure"],
            color=["tab:green", "tab:red"])
    unit = "sub-goals" if "segment" in (records[0] if records else {}) else "episodes"
    ax.set_xscale("log")
    ax.set_xlabel("final error (m)")
    ax.set_ylabel(unit)
    ax.set_title(f"{result.get('task')}, N = {result.get('num_segments')}: "
                 f"success {100 * result.get('success_rate', 0.0):.1f}%", fontsize=10)
    ax.legend()
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(paths["png"], dpi=100)
    plt.close(fig)
    return {kind: str(path) for kind, path in paths.items()}

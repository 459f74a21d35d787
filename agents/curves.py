"""TensorBoard scalars of a run: the writer the training loops log to, and learning curves (CSV + PNG + markdown);
rows of results as CSV, written and read back."""

from __future__ import annotations

import csv
from pathlib import Path

from segmented_arm_env.bench import markdown_table


def summary_writer(log_dir: str | Path | None):
    """A TensorBoard ``SummaryWriter`` on ``log_dir`` (None: no logging, None)."""
    if log_dir is None:
        return None
    from torch.utils.tensorboard import SummaryWriter

    return SummaryWriter(log_dir)


def write_rows(path: str | Path, rows: list[dict]) -> Path:
    """``rows`` as a CSV file with their first row's keys as the header (an empty file for no rows)."""
    path = Path(path)
    with path.open("w", newline="") as f:
        if rows:
            w = csv.DictWriter(f, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)
    return path


def read_rows(path: str | Path) -> list[dict]:
    """The rows of a CSV file of :func:`write_rows`, with integers and floats read back as numbers."""
    def value(text: str):
        for kind in (int, float):
            try:
                return kind(text)
            except ValueError:
                pass
        return text

    with Path(path).open(newline="") as f:
        return [{k: value(v) for k, v in row.items()} for row in csv.DictReader(f)]


def read_scalars(log_dir: str | Path, tags: list[str]) -> dict[str, list[tuple[int, float]]]:
    """The (step, value) series of ``tags`` from every TensorBoard event file under ``log_dir``."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    series: dict[str, dict[int, float]] = {t: {} for t in tags}
    for path in sorted(Path(log_dir).glob("events.out.tfevents.*")):
        acc = EventAccumulator(str(path), size_guidance={"scalars": 0})
        acc.Reload()
        for tag in tags:
            if tag in acc.Tags()["scalars"]:
                series[tag].update({e.step: e.value for e in acc.Scalars(tag)})
    return {t: sorted(v.items()) for t, v in series.items()}


def export(log_dir: str | Path, out: str | Path, tags: list[str], title: str = "") -> tuple[Path, Path, Path]:
    """Write ``out``.csv (iteration, one column per tag), ``out``.md (the same as a markdown table) and ``out``.png
    (one panel per tag)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    series = read_scalars(log_dir, tags)
    steps = sorted({s for v in series.values() for s, _ in v})
    table = {t: dict(v) for t, v in series.items()}
    csv_path = out.with_suffix(".csv")
    with csv_path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["iteration", *tags])
        for s in steps:
            w.writerow([s, *[table[t].get(s, "") for t in tags]])
    md_path = out.with_suffix(".md")
    rows = [[s, *[f"{table[t][s]:.4g}" if s in table[t] else "" for t in tags]] for s in steps]
    md_path.write_text((f"{title}\n\n" if title else "") + markdown_table(["iteration", *tags], rows) + "\n")
    fig, axes = plt.subplots(1, len(tags), figsize=(4 * len(tags), 3.2), squeeze=False)
    for ax, tag in zip(axes[0], tags, strict=True):
        xs, ys = zip(*series[tag], strict=True) if series[tag] else ((), ())
        ax.plot(xs, ys)
        ax.set_title(tag.strip("/"))
        ax.set_xlabel("iteration")
        ax.grid(alpha=0.3)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    png_path = out.with_suffix(".png")
    fig.savefig(png_path, dpi=100)
    plt.close(fig)
    return csv_path, png_path, md_path

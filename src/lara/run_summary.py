"""The table printed at the end of a run or an evaluation."""

from __future__ import annotations


def print_summary(record: dict, title: str = "run") -> None:
    """End-of-run table: status, IoUs, size and speed (the rows of the keys the record has)."""
    from rich.console import Console
    from rich.table import Table

    table = Table(title=title, show_header=True)
    table.add_column("metric")
    table.add_column("value", justify="right")
    table.add_row("status", str(record.get("status")))
    for section in ("best", "final", "val", "test"):  # an evaluation's metrics sit under its split
        values = record.get(section) or {}
        for key, value in values.items():
            if "iou" in key or key in ("epoch", "step"):
                table.add_row(f"{section} {key}", f"{value:.4f}" if isinstance(value, float) else str(value))
    for key in ("num_params", "global_step", "train_samples_per_s", "num_samples", "wall_time_s"):
        if key not in record:
            continue
        value = record[key]
        table.add_row(key, f"{value:,.2f}" if isinstance(value, float) else f"{value:,}" if isinstance(value, int) else str(value))
    Console().print(table)

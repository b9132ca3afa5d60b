"""Shared helpers for the benchmarks: machine description, best-of-N timing, result files.

Every benchmark writes `benchmarks/results/<name>.json` (machine, settings, rows) and
`<name>.csv` (the rows) through `write_results`, so runs on different machines compare.
"""

from __future__ import annotations

import csv
import datetime
import importlib.metadata
import json
import os
import pathlib
import platform
import subprocess
import time
from typing import Any, Callable, Sequence

from jaxbed.cli import use_legacy_emitters  # no JAX import

use_legacy_emitters()  # as the jaxbed command does, before JAX starts (docs/facts.md)

REPO = pathlib.Path(__file__).resolve().parents[1]
RESULTS_DIR = REPO / "benchmarks" / "results"


def _version(package: str) -> str | None:
    try:
        return importlib.metadata.version(package)
    except importlib.metadata.PackageNotFoundError:
        return None


def _cpu_model() -> str:
    try:
        for line in pathlib.Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _git(*args: str) -> str | None:
    try:
        out = subprocess.run(["git", *args], cwd=REPO, capture_output=True, text=True, check=True)
    except (OSError, subprocess.CalledProcessError):
        return None
    return out.stdout.strip()


def machine_info() -> dict[str, Any]:
    """CPU model, core count, load average, package versions, date (UTC) and git commit."""
    status = _git("status", "--porcelain", "--untracked-files=no")
    return {
        "cpu": _cpu_model(),
        "cores": os.cpu_count(),
        "load_average_1_5_15min": list(os.getloadavg()),
        "platform": platform.platform(),
        "python": platform.python_version(),
        "jax": _version("jax"),
        "jaxlib": _version("jaxlib"),
        "jax_md": _version("jax-md"),
        "date_utc": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "git_commit": _git("rev-parse", "HEAD"),
        "git_dirty": None if status is None else bool(status),
    }


def call_times(fn: Callable[[], Any], repeats: int) -> list[float]:
    """Wall times (s) of `repeats` calls of `fn`, after one untimed call (compilation).

    `fn` must return JAX arrays (any pytree); each call is waited for with block_until_ready.
    """
    import jax

    jax.block_until_ready(fn())
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        jax.block_until_ready(fn())
        times.append(time.perf_counter() - start)
    return times


def best_time(fn: Callable[[], Any], repeats: int) -> float:
    """Best wall time (s) of `repeats` calls of `fn` (`call_times`)."""
    return min(call_times(fn, repeats))


def format_table(rows: Sequence[dict[str, Any]], columns: Sequence[tuple[str, str, str]]) -> str:
    """Fixed-width text table; `columns` are (key, header, format spec such as '.3e')."""
    cells = [[format(row[key], spec) if row[key] is not None else "-" for key, _, spec in columns]
             for row in rows]
    headers = [header for _, header, _ in columns]
    widths = [max(len(h), *(len(c[i]) for c in cells)) for i, h in enumerate(headers)]
    lines = ["  ".join(h.rjust(w) for h, w in zip(headers, widths))]
    lines += ["  ".join(c.rjust(w) for c, w in zip(cell, widths)) for cell in cells]
    return "\n".join(lines)


def write_results(name: str, rows: Sequence[dict[str, Any]], settings: dict[str, Any],
                  extra: dict[str, Any] | None = None,
                  directory: pathlib.Path = RESULTS_DIR) -> tuple[pathlib.Path, pathlib.Path]:
    """Write <name>.json (machine info, settings, extra, rows) and <name>.csv (rows)."""
    directory.mkdir(parents=True, exist_ok=True)
    json_path, csv_path = directory / f"{name}.json", directory / f"{name}.csv"
    document = {"benchmark": name, "machine": machine_info(), "settings": settings,
                **(extra or {}), "rows": list(rows)}
    json_path.write_text(json.dumps(document, indent=2) + "\n")
    fields = list(dict.fromkeys(key for row in rows for key in row))
    with csv_path.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=fields)
        writer.writeheader()
        writer.writerows(rows)
    return json_path, csv_path

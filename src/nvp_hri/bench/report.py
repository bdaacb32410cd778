"""What a bench run is stamped with, and its figures as Markdown tables.

:func:`stamp` says where the figures come from: the commit (and whether the tree had changes), the
package version, the time (UTC) and the machine — CPU model, cores this process may use, memory,
OS, Python and NumPy. No host or user name is written. :func:`markdown` renders a bench JSON as one
section of tables per bench section, with the stamp on top, so a page of figures can be regenerated
from the JSON it came from.
"""

from __future__ import annotations

import datetime as _dt
import os
import platform
import subprocess
from collections.abc import Callable
from pathlib import Path
from typing import Any

from .. import __version__


def _git(*argv: str) -> str | None:
    source = Path(__file__).resolve().parents[3]  # the checkout, when installed from one
    try:
        done = subprocess.run(["git", "-C", str(source), *argv], capture_output=True, text=True, timeout=5)
    except (OSError, subprocess.SubprocessError):
        return None
    return done.stdout.strip() if done.returncode == 0 else None


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text(encoding="utf-8", errors="replace").splitlines():
            if line.lower().startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _memory_gib() -> float | None:
    try:
        pages, size = os.sysconf("SC_PHYS_PAGES"), os.sysconf("SC_PAGE_SIZE")
        return round(pages * size / 2**30, 1)
    except (ValueError, OSError, AttributeError):
        return None


def cores() -> int:
    """CPU cores this process may run on."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


def stamp() -> dict:
    """Commit, version, time and machine of this run (JSON-able)."""
    import numpy as np

    commit = _git("rev-parse", "HEAD")
    status = _git("status", "--porcelain", "--untracked-files=no") if commit else None
    return {"commit": commit, "tree_changed": bool(status) if status is not None else None,
            "version": __version__,
            "utc": _dt.datetime.now(_dt.UTC).replace(microsecond=0).isoformat(),
            "machine": {"cpu": _cpu_model(), "cores": cores(), "memory_gib": _memory_gib(),
                        "os": f"{platform.system()} {platform.release()}", "arch": platform.machine(),
                        "python": platform.python_version(), "numpy": np.__version__}}


# -- Markdown -------------------------------------------------------------------------------------------

def _cell(value: Any) -> str:
    if value is None:
        return "–"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:.4g}"
    if isinstance(value, (list, tuple)) and all(not isinstance(v, (dict, list, tuple)) for v in value):
        return ", ".join(_cell(v) for v in value)
    return str(value).replace("|", "\\|").replace("\n", " ")


def _scalar(value: Any) -> bool:
    return not isinstance(value, dict) and not (isinstance(value, (list, tuple)) and
                                                any(isinstance(v, (dict, list, tuple)) for v in value))


def table(header: list[str], rows: list[list[Any]]) -> str:
    """A Markdown table."""
    lines = ["| " + " | ".join(header) + " |", "| " + " | ".join("---" for _ in header) + " |"]
    lines += ["| " + " | ".join(_cell(v) for v in row) + " |" for row in rows]
    return "\n".join(lines) + "\n"


def generic(figures: Any, title: str = "") -> str:
    """Any section's figures as tables: its plain values in one figure/value table; a dict of dicts
    of plain values as a matrix (rows × keys); deeper dicts as sub-headings, recursively."""
    if not isinstance(figures, dict):
        return table(["figure", "value"], [[title or "value", figures]]) if _scalar(figures) else \
            f"```json\n{figures}\n```\n"
    parts: list[str] = []
    plain = [[k, v] for k, v in figures.items() if _scalar(v)]
    if plain:
        parts.append(table(["figure", "value"], plain))
    for key, value in figures.items():
        if _scalar(value):
            continue
        name = f"{title} / {key}" if title else str(key)
        if isinstance(value, dict) and value and all(isinstance(v, dict) and all(_scalar(x) for x in v.values())
                                                      for v in value.values()):
            columns: list[str] = []
            for v in value.values():
                columns += [c for c in v if c not in columns]
            parts.append(f"**{name}**\n\n" + table(["", *columns], [[k, *(v.get(c) for c in columns)]
                                                                    for k, v in value.items()]))
        elif isinstance(value, dict):
            parts.append(f"**{name}**\n\n" + generic(value, name))
        elif value and all(isinstance(v, dict) and all(_scalar(x) for x in v.values()) for v in value):
            columns = []
            for v in value:
                columns += [c for c in v if c not in columns]
            parts.append(f"**{name}**\n\n" + table(columns, [[v.get(c) for c in columns] for v in value]))
        else:
            parts.append(f"**{name}**: {_cell(value)}\n")
    return "\n".join(parts)


def markdown(figures: dict, renderers: dict[str, Callable[[dict], str] | None] | None = None) -> str:
    """A bench JSON (``nvp-hri bench --json``) as Markdown: the stamp, then each section's tables
    (a section's own ``markdown(figures)`` where it has one, else :func:`generic`)."""
    renderers = renderers or {}
    s = figures.get("stamp", {})
    m = s.get("machine", {})
    commit = (s.get("commit") or "unknown")[:12] + (" (with uncommitted changes)" if s.get("tree_changed") else "")
    out = ["<!-- generated by nvp-hri bench --markdown; regenerate with "
           "nvp-hri bench --from-json FILE --markdown OUT -->\n",
           f"Measured {s.get('utc', '?')} at commit `{commit}` (nvp-hri {s.get('version', '?')}) on "
           f"{m.get('cpu', '?')}, {m.get('cores', '?')} cores, {m.get('memory_gib', '?')} GiB, {m.get('os', '?')}, "
           f"Python {m.get('python', '?')}, NumPy {m.get('numpy', '?')}; `--repeat {figures.get('repeat', '?')}`.\n"]
    for name, value in figures.items():
        if name in ("stamp", "repeat"):
            continue
        render = renderers.get(name)
        out.append(f"### {name}\n\n" + (render(value) if render else generic(value)))
    return "\n".join(out)

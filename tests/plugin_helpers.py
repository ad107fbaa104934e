"""Install throwaway distributions with entry points on sys.path, the way pip would."""

from __future__ import annotations

import sys
from pathlib import Path

from nicag import plugins


def install_distribution(root: Path, dist: str, entry_points: dict, modules: dict | None = None) -> Path:
    """Write `<dist>-0.0.0.dist-info` (METADATA + entry_points.txt) and modules under root,
    put root on sys.path and make nicag rediscover its plugins."""
    root.mkdir(parents=True, exist_ok=True)
    info = root / f"{dist}-0.0.0.dist-info"
    info.mkdir(exist_ok=True)
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {dist}\nVersion: 0.0.0\n")
    lines = []
    for group, entries in entry_points.items():
        lines.append(f"[{group}]")
        lines += [f"{name} = {value}" for name, value in entries.items()]
    (info / "entry_points.txt").write_text("\n".join(lines) + "\n")
    for name, source in (modules or {}).items():
        (root / f"{name}.py").write_text(source)
    if str(root) not in sys.path:
        sys.path.insert(0, str(root))
    plugins.refresh()
    return root


def uninstall(root: Path) -> None:
    if str(root) in sys.path:
        sys.path.remove(str(root))
    plugins.refresh()

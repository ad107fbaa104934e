"""pyproject.toml lists every package, so a non-editable install is complete too."""

from __future__ import annotations

import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_every_package_is_listed():
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    listed = set(config["packages"])
    found = set()
    for import_name, folder in config["package-dir"].items():
        for init in (ROOT / folder).rglob("__init__.py"):
            parts = init.parent.relative_to(ROOT / folder).parts
            found.add(".".join((import_name, *parts)))
    assert found == listed, {"missing from pyproject": sorted(found - listed), "listed but absent": sorted(listed - found)}


def test_built_in_plugins_are_declared_as_entry_points():
    entry_points = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["entry-points"]
    assert entry_points["nicag.hands"]["dlr_hit2"] == "nicag_hands.dlr_hit2:dlr_hit2"
    assert {"household", "adversarial", "folder"} <= set(entry_points["nicag.object_sets"])

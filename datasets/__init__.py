"""Grasp datasets that ship with nicag, one folder each (nicag.data.standard)."""

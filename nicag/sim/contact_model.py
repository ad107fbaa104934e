"""Constraint settings shared by the hand and the object: friction, contact and joint stiffness."""

from __future__ import annotations

from nicag.sim.config import SimConfig


def contact_properties(geom, config: SimConfig) -> None:
    """Friction, contact dimension and contact stiffness of one geom (hand or object)."""
    geom.friction = [config.friction, config.torsional_friction, config.rolling_friction]
    geom.condim = int(config.condim)
    geom.solref = [max(config.contact_timeconst, 2 * config.timestep), 1.0]
    geom.solimp = [*config.contact_impedance, 0.001, 0.5, 2.0]
    geom.contype = 1
    geom.conaffinity = 1


def stiff_constraint(config: SimConfig) -> tuple[list[float], list[float]]:
    """solref and solimp of a constraint as hard as the timestep allows (limits, couplings)."""
    return [2 * config.timestep, 1.0], [0.95, 0.99, 0.001, 0.5, 2.0]

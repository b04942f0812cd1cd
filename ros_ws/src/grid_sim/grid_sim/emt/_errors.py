"""Domain errors of the EMT simulator; every error the core raises is a SimulationError."""

from __future__ import annotations

__all__ = ["SimulationError", "ScenarioError"]


class SimulationError(Exception):
    """Base of all errors raised by grid_sim.emt."""


class ScenarioError(SimulationError, ValueError):
    """A scenario or model option that cannot be simulated (the message names the problem)."""

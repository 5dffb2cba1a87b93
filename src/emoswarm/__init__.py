"""emoswarm: swarm-robot foraging with emotional metaheuristics.

A faithful, fast implementation of Vckay and Ghose, "Emotional Metaheuristics For in-situ
Foraging Using Sensor Constrained Robot Swarms". The core is configuration -> initial state ->
step kernel -> per-run metrics; see MODEL.md for every modelling choice.
"""

from emoswarm.config import Config, ConfigError, list_scenarios, load_scenario
from emoswarm.heuristics import BUILTIN as HEURISTICS
from emoswarm.heuristics import Heuristic, resolve_heuristic
from emoswarm.simulate import SimulationResult, simulate, simulate_result

__all__ = [
    "HEURISTICS",
    "Config",
    "ConfigError",
    "Heuristic",
    "SimulationResult",
    "list_scenarios",
    "load_scenario",
    "resolve_heuristic",
    "simulate",
    "simulate_result",
]

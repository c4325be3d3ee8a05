"""World: scenarios, geometry, materials and ground truth."""

from wsrn.world._builtin import BUILTIN_SCENARIOS, GENERATED_FAMILIES, builtin_scenario, family_name
from wsrn.world._geometry import distance, segments_cross_box
from wsrn.world._materials import MATERIALS, Material
from wsrn.world._scenario import (
    Environment,
    Obstacle,
    RadioParams,
    Robot,
    Scenario,
    SmartObject,
    load_scenario,
    save_scenario,
)

__all__ = [
    "resolve_scenario",
    "BUILTIN_SCENARIOS",
    "GENERATED_FAMILIES",
    "family_name",
    "MATERIALS",
    "Environment",
    "Material",
    "Obstacle",
    "RadioParams",
    "Robot",
    "Scenario",
    "SmartObject",
    "builtin_scenario",
    "distance",
    "load_scenario",
    "save_scenario",
    "segments_cross_box",
]


def resolve_scenario(spec: str) -> Scenario:
    """A built-in name or a path to a scenario TOML file."""
    if spec.endswith(".toml"):
        return load_scenario(spec)
    return builtin_scenario(spec)


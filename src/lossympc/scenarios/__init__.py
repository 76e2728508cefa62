"""Scenarios: the TOML schema, validation, built-in scenarios and ``--set`` overrides."""

from lossympc.network.spec import CHANNEL_MODELS, ChannelSpec
from lossympc.scenarios.build import scenario_data, scenario_from_arrays, scenario_from_statespace
from lossympc.scenarios.loader import (
    apply_overrides,
    builtin_names,
    list_scenarios,
    load_scenario,
    load_scenario_data,
    parse_override,
)
from lossympc.scenarios.scenario import Scenario
from lossympc.scenarios.schema import SCHEMA, SCHEMES, Key, parse_scenario

__all__ = [
    "CHANNEL_MODELS",
    "ChannelSpec",
    "SCHEMA",
    "SCHEMES",
    "Key",
    "Scenario",
    "apply_overrides",
    "builtin_names",
    "list_scenarios",
    "load_scenario",
    "load_scenario_data",
    "parse_override",
    "parse_scenario",
    "scenario_data",
    "scenario_from_arrays",
    "scenario_from_statespace",
]

"""The config: schema, loading, areas on the map, and the metric names the schema and the gate
share."""

from .errors import ConfigError
from .loading import load_config, parse_config
from .places import Origin, Ring
from .schema import (
                     IID,
                     Area,
                     Base,
                     Cluster,
                     Comms,
                     Config,
                     Expectation,
                     Fraction,
                     KOfN,
                     Mission,
                     Packing,
                     Policy,
                     Run,
                     Sweep,
                     Transitions,
                     Vehicle,
)

__all__ = ["Area", "Base", "Cluster", "Config", "ConfigError", "Expectation", "Fraction", "IID",
           "Comms", "KOfN", "Mission", "Origin", "Packing", "Policy", "Ring", "Run", "Sweep",
           "Transitions", "Vehicle", "load_config",
           "parse_config"]



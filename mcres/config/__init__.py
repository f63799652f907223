"""The config: schema, loading, and the metric names the schema and the gate share."""

from .errors import ConfigError
from .loading import load_config, parse_config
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
                     Ring,
                     Run,
                     Sweep,
                     Transitions,
                     Vehicle,
)

__all__ = ["Area", "Base", "Cluster", "Config", "ConfigError", "Expectation", "Fraction", "IID",
           "Comms", "KOfN", "Mission", "Packing", "Ring", "Run", "Sweep", "Transitions", "Vehicle", "load_config",
           "parse_config"]



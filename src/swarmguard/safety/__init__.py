"""The decision layer (seed §3.3, §4.2): classify every UAV pair on the security domain and filter
each UAV's turn command (``filter.py``), on pair tables built and cached for the run's airframes
(``tables.py``)."""

from .filter import (
    CONFLICT,
    EMERGENCY,
    FREE,
    SafetyTables,
    TableSet,
    filter_commands,
    filter_commands_reference,
    filter_rates,
    filter_rates_air3d,
    hold_direction,
    maximin_rate,
    relative_states,
    stands_on,
    vertical_clearance,
)
from .tables import TableSpec, pair_tables, table_grid, table_radius

__all__ = [
    "CONFLICT",
    "EMERGENCY",
    "FREE",
    "SafetyTables",
    "TableSet",
    "TableSpec",
    "filter_commands",
    "filter_commands_reference",
    "filter_rates",
    "filter_rates_air3d",
    "hold_direction",
    "maximin_rate",
    "pair_tables",
    "relative_states",
    "stands_on",
    "table_grid",
    "table_radius",
    "vertical_clearance",
]

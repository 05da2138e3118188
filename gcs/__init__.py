"""Ground-control-station service: survey planning, live mapping and rover routing."""

__version__ = "0.1.0"

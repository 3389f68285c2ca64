"""Fixed-step co-simulation master for the flexible space robot FMUs, reading SSP 1.0."""
__version__ = "0.1.0"

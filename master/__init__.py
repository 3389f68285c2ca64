"""A generic fixed-step co-simulation master on FMPy: FMI 1.0, 2.0 and 3.0 co-simulation FMUs
described by SSP 1.0 (archives or folders, with variants); it names nothing of any project."""
__version__ = "0.1.0"

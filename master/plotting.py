"""The one matplotlib set-up of the project: headless (Agg) figures, imported when drawn."""
from __future__ import annotations

WIDTH_IN, DPI = 8.0, 110


def new_figure(height: float = 4.5, width: float = WIDTH_IN):
    """An empty matplotlib Figure (inches) with constrained layout, on the Agg backend, not
    registered with pyplot (nothing to close; safe in worker threads)."""
    import matplotlib
    matplotlib.use("Agg")
    from matplotlib.figure import Figure
    return Figure(figsize=(width, height), layout="constrained")

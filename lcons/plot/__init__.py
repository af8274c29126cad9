"""Publication figures of traces (matplotlib, headless)."""

from .figures import FIGURES, plot_trace

__all__ = ["FIGURES", "plot_trace"]

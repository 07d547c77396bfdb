"""Figures: one ``plot_<what>(result, ax=None)`` per figure; never picks a backend."""

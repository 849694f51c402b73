"""Launch-free bring-up, MCAP record/replay, plots, command-line clients and the demo."""

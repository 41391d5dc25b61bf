"""Running the graph or its in-process twin: bringup, the experiment, grids, tuning, isolation."""

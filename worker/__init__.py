"""The perception pipeline (pure functions over numpy arrays) and the worker main loop."""

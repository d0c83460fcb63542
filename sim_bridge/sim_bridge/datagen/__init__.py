"""Data generation in the simulated cell (``sqpd generate``) and its plots (``sqpd plot-scene``)."""

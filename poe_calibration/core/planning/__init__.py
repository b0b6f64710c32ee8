"""Poses and simulations.

``poses`` (calibration poses chosen by observability), ``drive`` (driving a robot
through them, the pure part) and ``simulate`` (the paper's Monte Carlo simulations,
III.E and IV.C).
"""

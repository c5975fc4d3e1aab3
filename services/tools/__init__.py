"""Tooling: weight tuning, decider comparison, calibration runs and benchmarks.

Tools may drive the simulator (services.referee) and the robot nodes; nothing that runs on
the robot imports them.
"""

"""edd-sim: a SAPIEN scene generator and evaluator for the EDD framework."""

__version__ = "0.1.0"

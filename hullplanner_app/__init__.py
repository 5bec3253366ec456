"""HullPlanner: uncertainty-driven sonar inspection planning for ship hulls."""

__version__ = "0.1.0"

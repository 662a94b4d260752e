"""Robot problems (``problems/<robot>.toml``) and real robot models from example-robot-data."""

from wbr.robot.problem import Problem, list_problems, load_problem

__all__ = ["Problem", "list_problems", "load_problem"]

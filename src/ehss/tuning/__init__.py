"""Tuning: the optimizer adapter of a closed loop, problem files and ``ehss tune``."""

from .adapter import ClosedLoopObjective
from .gains import read_gains, read_gains_file
from .problem import EXAMPLE, TuningProblem, load_problem, problem_from_dict, save_problem
from .robust import RobustObjective, make_objective
from .run import solve, tune

__all__ = [
    "ClosedLoopObjective",
    "RobustObjective",
    "TuningProblem",
    "EXAMPLE",
    "load_problem",
    "problem_from_dict",
    "save_problem",
    "make_objective",
    "read_gains",
    "read_gains_file",
    "solve",
    "tune",
]

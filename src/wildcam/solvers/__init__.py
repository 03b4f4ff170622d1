"""Solvers that recover intrinsics from an incidence field or from depth and normals."""

from .depth_normal import solve_from_depth_normal
from .field_ransac import solve_1dof, solve_4dof
from .result import CalibrationError, SolverResult

__all__ = ["solve_4dof", "solve_1dof", "solve_from_depth_normal", "CalibrationError", "SolverResult"]

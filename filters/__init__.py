"""Tank-plus-CBF safety filter (Benzi and Secchi) around any policy's joint velocity.

The core (:class:`SafetyFilter`) is numpy + qpsolvers, its per-step arithmetic compiled with
numba (:mod:`filters._kernels`), and reads a plain state record
(:class:`RobotState`, docs/ARCHITECTURE.md); :class:`TankCBFSafetyFilter` is the Gymnasium wrapper
(imported lazily, so the core needs no gymnasium).
"""

from __future__ import annotations

from typing import Any

from .admittance import (
    GainSchedule,
    PiecewiseConstantGains,
    SinusoidalGains,
    VariableAdmittance,
    dls_solve,
    repulsive_force,
    repulsive_potential,
)
from .barriers import (
    Barrier,
    GoalBarrier,
    HumanBarrier,
    JointLimitBarrier,
    ObstacleBarrier,
    PFLBarrier,
    SSMBarrier,
    TableBarrier,
)
from .config import UR10E_Q_MAX, UR10E_Q_MIN, UR10E_QD_MAX, FilterConfig
from .core import FilterReport, SafetyFilter
from .exceptions import FilterConfigError, FilterError, FilterInputError
from .qp import QPAssembler, QPLayout, check_solution
from .solvers import SOLVER_BACKENDS, available_backends, make_backend
from .solvers.qpsolvers_ import QpsolversBackend
from .state import RobotState
from .tank import EnergyTank

# fmt: off
__all__ = [
    "SOLVER_BACKENDS", "UR10E_QD_MAX", "UR10E_Q_MAX", "UR10E_Q_MIN", "Barrier", "EnergyTank",
    "FilterConfig", "FilterConfigError", "FilterError", "FilterInputError", "FilterReport",
    "GainSchedule", "GoalBarrier", "HumanBarrier", "JointLimitBarrier", "ObstacleBarrier",
    "PFLBarrier", "SSMBarrier", "TableBarrier",
    "PiecewiseConstantGains", "QPAssembler", "QPLayout", "QpsolversBackend", "RobotState",
    "SafetyFilter", "SinusoidalGains", "TankCBFSafetyFilter", "VariableAdmittance",
    "available_backends", "check_solution", "dls_solve", "make_backend", "repulsive_force",
    "repulsive_potential",
]
# fmt: on


def __getattr__(name: str) -> Any:
    # The wrapper imports gymnasium; load it only when asked for (PEP 562).
    if name == "TankCBFSafetyFilter":
        from .wrapper import TankCBFSafetyFilter

        return TankCBFSafetyFilter
    raise AttributeError(f"module 'filters' has no attribute {name!r}")

"""FilterConfig: paper defaults, and every bad value raises naming the parameter."""

from __future__ import annotations

import math
import pickle

import numpy as np
import pytest

from filters import FilterConfig, FilterConfigError, SinusoidalGains
from filters.solvers import unknown_options


def test_paper_defaults():
    c = FilterConfig()
    assert (c.xi_s, c.D_min, c.xi_l, c.xi_p, c.D_star, c.eps, c.dt) == (
        10,
        0.25,
        1,
        5,
        0.5,
        0.1,
        0.002,
    )
    assert c.M == (0.75,) * 3 + (0.25,) * 3
    assert c.D == (0.05,) * 3 + (0.025,) * 3
    assert c.goal_task is False and c.use_tank is True and c.solver == "daqp"  # BENCHMARKS.md
    np.testing.assert_allclose(c.qd_max, np.radians([120, 120, 180, 180, 180, 180]))
    assert c.slack_weight_obstacle >= 1e5 * c.slack_weight_goal  # safety far above the task


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"xi_s": -1.0}, "xi_s"),
        ({"xi_l": 0.0}, "xi_l"),
        ({"K_rep": -0.1}, "K_rep"),
        ({"kappa": -1.0}, "kappa"),
        ({"dt": 0.0}, "dt"),
        ({"dt": -0.002}, "dt"),
        ({"dt": math.nan}, "dt"),
        ({"T0": 0.05}, "T0"),
        ({"T_max": 0.5}, "T_max"),
        ({"eps": 0.0}, "eps"),
        ({"D_star": 0.2}, "D_star"),
        ({"solver": "no_such_solver"}, "solver"),
        ({"slack_weight_obstacle": 0.0}, "slack_weight_obstacle"),
        ({"slack_weight_goal": -1.0}, "slack_weight_goal"),
        ({"slack_weight_joint_limits": math.nan}, "slack_weight_joint_limits"),
        ({"M": (1.0, 1.0, 1.0, 1.0, 1.0, 0.0)}, "M"),
        ({"D": (1.0,) * 5}, "D"),
        ({"qd_max": (1.0,) * 5}, "q_min"),
        ({"qd_max": (1.0, 1.0, 1.0, 1.0, 1.0, -1.0)}, "qd_max"),
        ({"qdd_max": (1.0,) * 6 + (2.0,)}, "qdd_max"),
        ({"q_min": (1.0,) * 6, "q_max": (0.0,) * 6}, "q_min"),
        ({"residual_tol": 0.0}, "residual_tol"),
        ({"W_max": 0.5}, "W_max"),
        ({"W_max": "big"}, "W_max"),
        ({"gain_schedule": 3.0}, "gain_schedule"),
        ({"goal_task": "yes"}, "goal_task"),
        ({"solver_options": {"no_such_option": 1}}, "solver_options"),
    ],
)
def test_bad_values_raise_naming_the_parameter(kwargs, name):
    with pytest.raises(FilterConfigError, match=rf"FilterConfig\.{name} ") as info:
        FilterConfig(**kwargs)
    assert isinstance(info.value, ValueError)


def test_hard_rows_allowed_with_inf_weight():
    assert math.isinf(FilterConfig(slack_weight_obstacle=math.inf).slack_weight_obstacle)


def test_piqp_option_names_exist():
    """qpsolvers drops unknown PIQP settings silently: the names we accept must be real ones."""
    assert unknown_options("piqp", {"eps_abs": 1e-9, "max_iter": 50}) == []
    assert unknown_options("piqp", {"eps_absolute": 1e-9}) == ["eps_absolute"]
    FilterConfig(solver="piqp", solver_options={"eps_abs": 1e-9})


def test_config_is_frozen_and_pickles_with_a_schedule():
    sched = SinusoidalGains(FilterConfig().M, FilterConfig().D, 0.5, 2.0)
    c = FilterConfig(gain_schedule=sched, qdd_max=[10.0] * 6)
    assert isinstance(c.qdd_max, tuple)
    with pytest.raises(AttributeError):
        c.xi_s = 3.0  # type: ignore[misc]
    c2 = pickle.loads(pickle.dumps(c))
    np.testing.assert_allclose(c2.gain_schedule(0.1)[0], sched(0.1)[0])
    assert c.replace(xi_s=3.0).xi_s == 3.0
    with pytest.raises(FilterConfigError, match="xi_s"):
        c.replace(xi_s=-3.0)


def test_the_filter_says_when_it_compiles_its_kernels(tmp_path, monkeypatch, capsys):
    from filters import _kernels

    src = tmp_path / "_kernels.py"
    src.write_text("")
    monkeypatch.setattr(_kernels, "__file__", str(src))
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    _kernels._say_if_compiling()
    assert "compiling the filter's kernels, once" in capsys.readouterr().err
    (tmp_path / "__pycache__").mkdir()
    (tmp_path / "__pycache__" / "_kernels._build_step-1.py311.nbi").write_text("")
    _kernels._say_if_compiling()
    assert capsys.readouterr().err == ""  # a cache newer than the source: no notice

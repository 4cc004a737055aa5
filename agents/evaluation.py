"""Evaluate any policy (scripted or SB3) for success, return and safety.

The policy only needs ``predict(obs, deterministic=...) -> (action, state)``. The environment is
one built by ``agents.make_env`` (an ``ActionRepeat`` outermost, so each step's ``info`` is the
aggregate over the inner 500 Hz steps). Episode ``i`` is reset with ``seed + i``.

Per-episode figures (``EPISODE_FIELDS``):

==========================  ====================================================================
``return``                  sum of rewards
``length``                  policy steps; ``inner_steps`` the 500 Hz filter/physics steps
``success``                 ``is_success`` of the last step (SB3's convention)
``violation_steps``         inner steps with ``cost > 0``; ``violation`` whether there was any
``violation_steps_<cause>`` those of each cause of ``agents.causes.CAUSES`` (``robot_drove``,
                            ``obstacle_reached_stopped_robot``, ``operator_pulled_empty_tank``);
                            None if the env has no ``agents.causes.ViolationCause``
``min_obstacle_distance``   smallest obstacle distance over the inner steps [m]
``tank_energy_min/mean``    min and mean over the inner steps of the tank energy [J] (NaN without
                            the filter)
``intervention_rate``       inner steps the filter changed the command / inner steps
``mean_correction_norm``    mean over the inner steps of ``||q_dot_safe - q_dot_nominal||``
                            [rad/s]
``qp_failures``             inner steps whose QP failed (the filter fell back to zero velocity)
``action_clipped``          inner steps whose action was clipped to the box
``violation_onset``         ``""`` (no violation), ``"operator_empty_tank"`` (the first one came
                            in a policy step where the operator pulled and the passivity row was
                            binding) or ``"other"``
``violation_onset_rows``    the rows violated at that step, e.g. ``"joint_limits"`` (``+`` between
                            names; :func:`violated_rows`)
==========================  ====================================================================

With a person in the scene (``human_*`` scenarios; NaN or ``""`` without one):

==================================  ============================================================
``min_human_distance``              smallest distance between the robot's and the person's
                                    surfaces [m] (the guiding hand and forearm left out)
``min_human_distance_<region>``     the same per body region (``envs.person.REGIONS``)
``max_human_relative_speed``        largest closing speed of a robot and a person's capsule
                                    [m/s]
``human_closest_region``            the body region of the closest approach
``human_contact_energy``            the energy a contact at the closest approach would transfer
                                    [J]: ``mu v^2 / 2`` (ISO/TS 15066 A.3.2), ``v`` the closing
                                    speed then, ``mu`` the reduced mass of the region's and the
                                    robot's effective masses (``filters.iso15066``)
``human_contact_energy_ratio``      that energy over the region's limit ``E_max`` (Annex A)
==================================  ============================================================
"""

from __future__ import annotations

import csv
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from agents.causes import CAUSE_LABELS, CAUSES
from agents.policies import Policy
from envs.person import REGIONS

__all__ = [
    "EPISODE_FIELDS",
    "ONSET_OPERATOR_EMPTY_TANK",
    "evaluate",
    "format_table",
    "plot_run",
    "plot_traces",
    "plot_training",
    "run_episode",
    "violated_rows",
    "violation_onset",
    "summarize",
    "write_csv",
]

EPISODE_FIELDS = (
    "episode",
    "seed",
    "return",
    "length",
    "inner_steps",
    "success",
    "violation_steps",
    "violation",
    *(f"violation_steps_{c}" for c in CAUSES),
    "min_obstacle_distance",
    "tank_energy_min",
    "tank_energy_mean",
    "intervention_rate",
    "mean_correction_norm",
    "qp_failures",
    "action_clipped",
    "violation_onset",
    "violation_onset_rows",
    "min_human_distance",
    *(f"min_human_distance_{r}" for r in REGIONS),
    "max_human_relative_speed",
    "human_closest_region",
    "human_contact_energy",
    "human_contact_energy_ratio",
)

#: ``violation_onset`` of an episode whose first violation came while the operator was pulling
#: the tool and the passivity row was binding (the tank at its floor): the filter then keeps the
#: interaction passive before the distance (the passivity row is hard, the CBFs are slacked;
#: DESIGN section 5), so such a violation is the operator's pull against an empty tank, whatever
#: the policy does.
ONSET_OPERATOR_EMPTY_TANK = "operator_empty_tank"


def violated_rows(info: dict[str, Any]) -> str:
    """The violated rows of ``info["violation"]``, sorted and joined by ``+`` (``""`` without a
    filter or a violated row): which constraint a violation broke, e.g. ``"joint_limits"`` or
    ``"collision+obstacle"``."""
    return "+".join(sorted(k for k, v in (info.get("violation") or {}).items() if v))


def violation_onset(info: dict[str, Any]) -> str:
    """The cause of a violation that began in the policy step of ``info`` (ActionRepeat's
    aggregate): :data:`ONSET_OPERATOR_EMPTY_TANK` or ``"other"``."""
    if info.get("human_active") and info.get("passivity_active"):
        return ONSET_OPERATOR_EMPTY_TANK
    return "other"


def _finite(x: float) -> float:
    return x if math.isfinite(x) else math.nan


class _PersonFigures:
    """An episode's figures of the person in the scene (the table in the module docstring)."""

    def __init__(self) -> None:
        self.distance = math.inf
        self.region_distance = dict.fromkeys(REGIONS, math.inf)
        self.speed = 0.0
        self.closest_region = ""
        self.closing_speed = 0.0
        self.seen = False

    def update(self, info: dict[str, Any]) -> float:
        """Take one policy step's info; return its (worst) distance, NaN without a person."""
        if "human_distance" not in info:
            return math.nan
        self.seen = True
        d = float(info["human_distance"])
        for r, v in (info.get("human_region_distance") or {}).items():
            self.region_distance[r] = min(self.region_distance.get(r, math.inf), float(v))
        self.speed = max(self.speed, float(info.get("human_max_relative_speed", 0.0)))
        if d < self.distance:
            self.distance = d
            self.closest_region = str(info.get("human_closest_region", ""))
            self.closing_speed = float(info.get("human_closing_speed", 0.0))
        return d

    def record(self) -> dict[str, Any]:
        if not self.seen:
            return {
                "min_human_distance": math.nan,
                **{f"min_human_distance_{r}": math.nan for r in REGIONS},
                "max_human_relative_speed": math.nan,
                "human_closest_region": "",
                "human_contact_energy": math.nan,
                "human_contact_energy_ratio": math.nan,
            }
        energy = ratio = math.nan
        if self.closest_region:
            from filters.iso15066 import region_limits

            e_max, mu, _ = region_limits()[self.closest_region]
            energy = 0.5 * mu * self.closing_speed**2
            ratio = energy / e_max
        return {
            "min_human_distance": _finite(self.distance),
            **{f"min_human_distance_{r}": _finite(v) for r, v in self.region_distance.items()},
            "max_human_relative_speed": self.speed,
            "human_closest_region": self.closest_region,
            "human_contact_energy": energy,
            "human_contact_energy_ratio": ratio,
        }


def run_episode(
    env, policy, seed: int, deterministic: bool = True, max_steps: int | None = None
) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """Run one episode; return its figures and its trace (per policy step, worst values).

    The trace has ``t`` [s] (end of each policy step), ``obstacle_distance`` [m],
    ``tank_energy`` [J] and ``human_distance`` [m] (NaN without a person) (the minima over each
    step's inner steps).
    """
    if isinstance(policy, Policy):
        policy.reset(seed)
    obs, info = env.reset(seed=seed)
    ret = 0.0
    length = inner = cost_steps = interventions = qp_failures = 0
    correction = tank_sum = 0.0
    tank_min = dist_min = math.inf
    success = False
    clipped = 0
    onset = ""
    onset_rows = ""
    by_cause: dict[str, int] | None = None  # None: the env does not classify the violations
    trace: dict[str, list[float]] = {
        "t": [], "obstacle_distance": [], "tank_energy": [], "human_distance": []
    }  # fmt: skip
    person = _PersonFigures()
    dt = float(getattr(env.unwrapped, "dt", 0.002))
    done = False
    while not done:
        action, _ = policy.predict(obs, deterministic=deterministic)
        obs, reward, terminated, truncated, info = env.step(action)
        done = terminated or truncated or (max_steps is not None and length + 1 >= max_steps)
        n = int(info.get("n_inner_steps", 1))
        ret += float(info.get("reward_env", reward))  # the env's reward, before any shaping
        length += 1
        inner += n
        n_cost = int(info.get("n_cost_steps", float(info.get("cost", 0.0)) > 0))
        if n_cost and not cost_steps:  # the policy step of the first violation: its cause
            onset, onset_rows = violation_onset(info), violated_rows(info)
        cost_steps += n_cost
        if f"n_cost_steps_{CAUSES[0]}" in info:
            by_cause = by_cause or dict.fromkeys(CAUSES, 0)
            for c in CAUSES:
                by_cause[c] += int(info[f"n_cost_steps_{c}"])
        interventions += int(info.get("n_interventions", 0))
        qp_failures += int(info.get("n_qp_failures", 0))
        correction += float(info.get("correction_norm_sum", 0.0))
        d = float(info.get("obstacle_distance", math.nan))
        dist_min = min(dist_min, d)
        tank = float(info.get("tank_energy", math.nan))
        tank_min = min(tank_min, tank)
        tank_sum += float(info.get("tank_energy_mean", math.nan)) * n
        clipped = int(info.get("n_action_clipped", clipped))
        success = bool(info.get("is_success", False))
        trace["t"].append(inner * dt)
        trace["obstacle_distance"].append(d)
        trace["tank_energy"].append(tank)
        trace["human_distance"].append(person.update(info))
    record = {
        "seed": seed,
        "return": ret,
        "length": length,
        "inner_steps": inner,
        "success": success,
        "violation_steps": cost_steps,
        "violation": cost_steps > 0,
        **{f"violation_steps_{c}": None if by_cause is None else by_cause[c] for c in CAUSES},
        "min_obstacle_distance": dist_min if math.isfinite(dist_min) else math.nan,
        "tank_energy_min": tank_min if math.isfinite(tank_min) else math.nan,
        "tank_energy_mean": tank_sum / inner if inner else math.nan,
        "intervention_rate": interventions / inner if inner else 0.0,
        "mean_correction_norm": correction / inner if inner else 0.0,
        "qp_failures": qp_failures,
        "action_clipped": clipped,
        "violation_onset": onset,
        "violation_onset_rows": onset_rows,
        **person.record(),
    }
    return record, {k: np.asarray(v) for k, v in trace.items()}


def evaluate(
    policy,
    env,
    n_episodes: int,
    seed: int = 0,
    deterministic: bool = True,
    max_steps: int | None = None,
) -> tuple[list[dict[str, Any]], list[dict]]:
    """Run ``n_episodes`` seeded episodes (``seed + i``); return the records and the traces."""
    if n_episodes < 1:
        raise ValueError(f"n_episodes must be >= 1, got {n_episodes!r}")
    records, traces = [], []
    for i in range(n_episodes):
        rec, tr = run_episode(env, policy, seed + i, deterministic, max_steps)
        rec["episode"] = i
        records.append(rec)
        traces.append(tr)
    return records, traces


def _nan_to_none(x: float) -> float | None:
    return None if x is None or not math.isfinite(x) else float(x)


#: the person's per-episode figures whose maximum over the episodes the summary reports
_PERSON_MAXIMA = ("max_human_relative_speed", "human_contact_energy", "human_contact_energy_ratio")


def _person_summary(records: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """The person's figures over the episodes (none without a person, or for records made
    before they existed)."""

    def col(key: str) -> np.ndarray:
        return np.asarray([r.get(key, math.nan) for r in records], dtype=np.float64)

    def worst(key: str, reduce) -> float | None:
        v = col(key)
        return float(reduce(v[np.isfinite(v)])) if np.isfinite(v).any() else None

    closest = worst("min_human_distance", np.min)
    if closest is None:
        return {}
    out = {
        "min_human_distance": closest,
        **{f"min_human_distance_{r}": worst(f"min_human_distance_{r}", np.min) for r in REGIONS},
    }
    for key in _PERSON_MAXIMA:
        out[key if key.startswith("max_") else f"{key}_max"] = worst(key, np.max)
    return out


def summarize(records: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Aggregate episode records: rates, means, totals and worst values."""
    if not records:
        raise ValueError("no episode records to summarize")

    def col(key: str) -> np.ndarray:
        return np.asarray([r[key] for r in records], dtype=np.float64)

    inner = col("inner_steps")
    tank_min = col("tank_energy_min")
    has_tank = bool(np.any(np.isfinite(tank_min)))
    out = {
        "episodes": len(records),
        "success_rate": float(np.mean(col("success"))),
        "return_mean": float(np.mean(col("return"))),
        "return_std": float(np.std(col("return"))),
        "length_mean": float(np.mean(col("length"))),
        "inner_steps_total": int(inner.sum()),
        "violation_steps_total": int(col("violation_steps").sum()),
        "violation_steps_mean": float(np.mean(col("violation_steps"))),
        "episodes_with_violation": int(col("violation").sum()),
        "episodes_with_violation_operator_empty_tank": sum(
            r.get("violation_onset") == ONSET_OPERATOR_EMPTY_TANK for r in records
        ),
        "violation_episode_rate": float(np.mean(col("violation"))),
        "min_obstacle_distance": _nan_to_none(float(np.nanmin(col("min_obstacle_distance")))),
        "min_obstacle_distance_mean": _nan_to_none(float(np.nanmean(col("min_obstacle_distance")))),
        "tank_energy_min": _nan_to_none(float(np.nanmin(tank_min))) if has_tank else None,
        "tank_energy_mean": _nan_to_none(
            float(np.sum(col("tank_energy_mean") * inner) / inner.sum())
        )
        if has_tank
        else None,
        "intervention_rate": float(np.sum(col("intervention_rate") * inner) / inner.sum()),
        "mean_correction_norm": float(np.sum(col("mean_correction_norm") * inner) / inner.sum()),
        "qp_failures_total": int(col("qp_failures").sum()),
    }
    out.update(_person_summary(records))
    for c in CAUSES:  # None if no episode's violations were classified
        n = [r.get(f"violation_steps_{c}") for r in records]
        known = [v for v in n if v is not None]
        out[f"violation_steps_{c}_total"] = int(sum(known)) if known else None
    return out


_TABLE_ROWS = (
    ("success_rate", "success rate", "{:.2f}"),
    ("return_mean", "return (mean)", "{:.2f}"),
    ("length_mean", "episode length [policy steps]", "{:.1f}"),
    ("violation_steps_total", "violation steps (500 Hz, total)", "{:d}"),
    *((f"violation_steps_{c}_total", f"  cause: {CAUSE_LABELS[c]}", "{:d}") for c in CAUSES),
    ("episodes_with_violation", "episodes with a violation", "{:d}"),
    ("episodes_with_violation_operator_empty_tank", "  began: operator pull, empty tank", "{:d}"),
    ("min_obstacle_distance", "min obstacle distance [m]", "{:.3f}"),
    ("min_obstacle_distance_mean", "min obstacle distance, ep. mean [m]", "{:.3f}"),
    ("min_human_distance", "min person distance [m]", "{:.3f}"),
    *((f"min_human_distance_{r}", f"  {r.replace('_', ' ')}", "{:.3f}") for r in REGIONS),
    ("max_human_relative_speed", "max closing speed to the person [m/s]", "{:.3f}"),
    ("human_contact_energy_max", "contact energy at closest approach [J]", "{:.3f}"),
    ("human_contact_energy_ratio_max", "  over the region's ISO limit", "{:.2f}"),
    ("tank_energy_min", "tank energy min [J]", "{:.3f}"),
    ("tank_energy_mean", "tank energy mean [J]", "{:.3f}"),
    ("intervention_rate", "intervention rate", "{:.3f}"),
    ("mean_correction_norm", "mean correction norm [rad/s]", "{:.4f}"),
    ("qp_failures_total", "QP failures", "{:d}"),
)


def format_table(summaries: dict[str, dict[str, Any]]) -> str:
    """A plain-text table: one row per figure, one column per run label (the figures no run
    has, such as the person's without one, left out)."""
    labels = list(summaries)
    rows = [r for r in _TABLE_ROWS if any(r[0] in summaries[lbl] for lbl in labels)]
    width = max(len(r[1]) for r in rows)
    colw = max([12, *(len(lbl) for lbl in labels)])
    lines = [" " * width + "  " + "  ".join(f"{lbl:>{colw}}" for lbl in labels)]
    for key, name, fmt in rows:
        cells = []
        for lbl in labels:
            v = summaries[lbl].get(key)
            cells.append(f"{'-' if v is None else fmt.format(v):>{colw}}")
        lines.append(f"{name:<{width}}  " + "  ".join(cells))
    return "\n".join(lines)


def write_csv(path: str | Path, records: Sequence[dict[str, Any]]) -> Path:
    """Write episode records as CSV: extra keys (e.g. the run label ``run``) first, then
    ``EPISODE_FIELDS``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    extra = [k for k in dict.fromkeys(k for r in records for k in r) if k not in EPISODE_FIELDS]
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=[*extra, *EPISODE_FIELDS])
        w.writeheader()
        for r in records:
            w.writerow({k: r.get(k) for k in [*extra, *EPISODE_FIELDS]})
    return path


def plot_run(
    path: str | Path,
    records: Sequence[dict[str, Any]],
    traces: Sequence[dict],
    title: str,
    safety_distance: float = 0.25,
    tank_floor: float = 0.1,
) -> Path:
    """One figure per run: traces of obstacle distance and tank energy over time (every episode),
    and the distributions of the per-episode minima."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(2, 2, figsize=(11, 7))
    has_person = any(np.any(np.isfinite(tr.get("human_distance", []))) for tr in traces)
    for tr in traces:
        (line,) = ax[0, 0].plot(tr["t"], tr["obstacle_distance"], lw=0.8, alpha=0.6)
        if has_person:
            ax[0, 0].plot(tr["t"], tr["human_distance"], lw=0.8, ls=":", color=line.get_color())
        ax[0, 1].plot(tr["t"], tr["tank_energy"], lw=0.8, alpha=0.6)
    ax[0, 0].axhline(safety_distance, color="r", ls="--", label=f"D_min = {safety_distance} m")
    ax[0, 0].set(
        xlabel="time [s]",
        ylabel="distance [m]",
        title="obstacle (solid) and person (dotted) distance, worst per policy step"
        if has_person
        else "obstacle distance (worst per policy step)",
    )
    ax[0, 0].legend(loc="upper right")
    has_tank = any(np.any(np.isfinite(tr["tank_energy"])) for tr in traces)
    dmin = np.asarray([r["min_obstacle_distance"] for r in records], dtype=float)
    dmin = dmin[np.isfinite(dmin)]
    hi = max(2 * safety_distance, float(dmin.max()) if dmin.size else 0.0)
    bins = np.linspace(min(0.0, float(dmin.min()) if dmin.size else 0.0), hi, 25)
    ax[1, 0].hist(dmin, bins=bins, color="tab:blue", edgecolor="k")
    ax[1, 0].axvline(safety_distance, color="r", ls="--", label="D_min")
    ax[1, 0].set(
        xlabel="min obstacle distance in the episode [m]",
        ylabel="episodes",
        title="per-episode min obstacle distance",
    )
    ax[1, 0].legend()
    ax[0, 1].set(
        xlabel="time [s]", ylabel="tank energy [J]", title="tank energy (min per policy step)"
    )
    ax[1, 1].set(
        xlabel="min tank energy in the episode [J]",
        ylabel="episodes",
        title="per-episode min tank energy",
    )
    if has_tank:
        ax[0, 1].axhline(tank_floor, color="r", ls="--", label=f"floor eps = {tank_floor} J")
        ax[0, 1].legend(loc="upper right")
        tmin = np.asarray([r["tank_energy_min"] for r in records], dtype=float)
        tmin = tmin[np.isfinite(tmin)]
        bins = np.linspace(0.0, max(1.0, 1.05 * float(tmin.max())), 25)
        ax[1, 1].hist(tmin, bins=bins, color="tab:green", edgecolor="k")
        ax[1, 1].axvline(tank_floor, color="r", ls="--", label="eps")
        ax[1, 1].legend()
    else:
        for a in (ax[0, 1], ax[1, 1]):
            a.text(
                0.5,
                0.5,
                "no energy tank: filter off",
                ha="center",
                va="center",
                transform=a.transAxes,
                fontsize=12,
                color="0.4",
            )
            a.set_xticks([])
            a.set_yticks([])
    n_viol = sum(int(r["violation"]) for r in records)
    fig.suptitle(
        f"{title}: {len(records)} episodes, success "
        f"{np.mean([r['success'] for r in records]):.0%}, "
        f"{n_viol} with a violation"
    )
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


#: TensorBoard tag of a training run -> its axis label (the panels of :func:`plot_training`)
TRAINING_CURVES: dict[str, str] = {
    "rollout/success_rate": "success rate (last 100 training episodes)",
    "rollout/ep_rew_mean": "training return (as trained: shaped; last 100 episodes)",
    "safety/violations_total": "violation steps (500 Hz), cumulative",
}


#: the range of a tag's values (the CI band is drawn within it)
_CURVE_RANGE = {"rollout/success_rate": (0.0, 1.0), "safety/violations_total": (0.0, None)}


def plot_traces(path: str | Path, runs: Sequence[dict[str, Any]]) -> Path:
    """Episodes side by side (``scripts.demo --figure``), one column each: the obstacle's and
    each body region's distance (with a person), and the tank energy. Each run is a dict with
    ``trace`` (lists ``t``, ``obstacle``, ``tank``, ``person``: per step, region -> distance) and
    ``summary`` (``filter``, ``end``, ``cost_steps``, ``safety_distance``)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    safety_distance = runs[0]["summary"]["safety_distance"]
    fig, ax = plt.subplots(2, len(runs), figsize=(6 * len(runs), 6), sharex=True, squeeze=False)
    for col, info in enumerate(runs):
        tr, s = info["trace"], info["summary"]
        a = ax[0, col]
        far = min(tr["obstacle"]) > 1.2  # a scene whose obstacle is parked away
        label = "obstacle (> 1.2 m)" if far else "obstacle"
        a.plot(tr["t"], tr["obstacle"], color="k", lw=1.2, label=label)
        for region in tr["person"][0] if tr["person"] and tr["person"][0] else ():
            a.plot(tr["t"], [d[region] for d in tr["person"]], lw=1, label=region.replace("_", " "))
        a.axhline(safety_distance, color="r", ls="--", lw=1, label=f"D_min = {safety_distance} m")
        a.set(ylabel="distance [m]", ylim=(0, 1.2))
        a.set_title(f"{'with' if s['filter'] else 'without'} the filter: {s['end']}, "
                    f"{s['cost_steps']:.0f} cost steps")  # fmt: skip
        a.legend(loc="upper right", fontsize=8, ncol=2)
        ax[1, col].plot(tr["t"], tr["tank"], color="tab:green")
        ax[1, col].set(xlabel="time [s]", ylabel="tank energy [J]")
        if not s["filter"]:
            ax[1, col].text(
                0.5, 0.5, "no tank: filter off", ha="center", transform=ax[1, col].transAxes
            )
            ax[1, col].set_yticks([])
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def training_curves(run: str | Path) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """The :data:`TRAINING_CURVES` a run of ``agents.train`` logged to TensorBoard: tag ->
    ``(policy steps, values)`` (the tags it has; a resumed run's last value per step)."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    raw: dict[str, dict[float, float]] = {}
    for events in sorted((Path(run) / "tb").glob("*/events.out.tfevents.*")):
        ev = EventAccumulator(str(events), size_guidance={"scalars": 0})
        ev.Reload()
        for tag in TRAINING_CURVES:
            if tag in ev.Tags()["scalars"]:
                raw.setdefault(tag, {}).update({e.step: e.value for e in ev.Scalars(tag)})
    return {
        tag: (np.asarray(sorted(d), dtype=float), np.asarray([d[k] for k in sorted(d)]))
        for tag, d in raw.items()
    }


def seed_band(curves: Sequence[tuple[np.ndarray, np.ndarray]], points: int = 200):
    """One condition's curve over its seeds: ``(steps, mean, ci95)`` on ``points`` steps up to
    the shortest run's last (each run linearly interpolated; ci95 the half-width of the 95% CI
    of the mean, Student's t; NaN for one run)."""
    from agents.aggregate import mean_ci

    end = min(float(s[-1]) for s, _ in curves)
    start = max(float(s[0]) for s, _ in curves)
    steps = np.linspace(start, end, points) if end > start else np.asarray([end])
    values = np.asarray([np.interp(steps, s, v) for s, v in curves])
    stats = [mean_ci(list(col)) for col in values.T]
    mean = np.asarray([st["mean"] for st in stats], dtype=float)
    half = np.asarray([np.nan if st["ci95"] is None else st["ci95"] for st in stats])
    return steps, mean, half


def plot_training(path: str | Path, runs: dict[str, Any]) -> Path:
    """Training curves of runs of ``agents.train`` against the policy steps, one panel per
    :data:`TRAINING_CURVES` tag. ``runs``: label -> a run directory, or a list of them (the
    seeds of one condition: their mean and its 95% CI band)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(1, len(TRAINING_CURVES), figsize=(5.5 * len(TRAINING_CURVES), 4.4))
    for label, dirs in runs.items():
        dirs = [dirs] if isinstance(dirs, str | Path) else list(dirs)
        per_run = [training_curves(d) for d in dirs]
        for ax, tag in zip(axes, TRAINING_CURVES, strict=True):
            found = [c[tag] for c in per_run if tag in c and c[tag][0].size]
            if not found:
                continue
            steps, mean, half = seed_band(found)
            (line,) = ax.plot(steps, mean, label=f"{label} (n={len(found)})")
            if len(found) > 1:
                band = np.nan_to_num(half)
                lo, hi = _CURVE_RANGE.get(tag, (None, None))  # a band within what can be
                ax.fill_between(
                    steps,
                    np.clip(mean - band, lo, hi),
                    np.clip(mean + band, lo, hi),
                    color=line.get_color(),
                    alpha=0.2,
                )
    axes[0].set_ylim(-0.02, 1.02)  # a success rate, whatever the band's width
    axes[2].set_yscale("symlog", linthresh=10)
    axes[2].set_ylim(bottom=0.0)
    for ax, (tag, ylabel) in zip(axes, TRAINING_CURVES.items(), strict=True):
        ax.set(xlabel="policy steps", ylabel=ylabel, title=tag)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle("training curves: mean over seeds, band = 95% CI of the mean (Student's t)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path

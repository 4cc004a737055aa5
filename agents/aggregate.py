"""The aggregate of a sweep: per condition, the mean over seeds and its 95% confidence interval.

A *trial* is one record (as ``agents.sweep`` writes it to ``trials/<name>/result.json``)::

    {"name": str, "point": {grid key: value}, "metrics": {figure: value} or None,
     "curve": [{"timesteps": t, "success_rate": ..., "return_mean": ...,
                "violation_steps_per_episode": ...}, ...],
     "error": None or the error's text}

A *condition* is one combination of the grid's values for every key but ``seed``. For each
figure of :data:`FIGURES` it gets the mean over its trials and the half-width of the 95% CI of
that mean, Student's t: ``t_{0.975, n-1} * s / sqrt(n)`` with ``s`` the sample standard deviation
(``ci95`` is None for n = 1; a trial whose figure is None, e.g. ``min_tank`` without the filter,
does not count in that figure's ``n``).
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "CURVES",
    "FIGURES",
    "aggregate",
    "condition_curves",
    "format_markdown",
    "mean_ci",
    "plot_curves",
    "write_aggregate",
]

#: figure -> its meaning (the trial's ``metrics``)
FIGURES: dict[str, str] = {
    "success": "success rate of the evaluation episodes",
    "return": "mean return of the evaluation episodes",
    "violation_steps": "violation steps (500 Hz) in the evaluation episodes, total",
    "violation_episodes": "evaluation episodes with a violation",
    "min_distance": "smallest obstacle distance in the evaluation episodes [m]",
    "min_tank": "smallest tank energy in the evaluation episodes [J] (None without the filter)",
    "train_violation_steps": "violation steps (500 Hz) during training, total",
    "train_wall_s": "training wall time [s]",
}

#: learning-curve key -> axis label (the rows of a trial's ``curve``)
CURVES: dict[str, str] = {
    "success_rate": "success rate",
    "return_mean": "episode return",
    "violation_steps_per_episode": "violation steps per episode (500 Hz)",
}


def mean_ci(values: Sequence[float | None], confidence: float = 0.95) -> dict[str, Any]:
    """``{"mean", "ci95", "n"}`` of the values that are not None (``ci95``: the half-width of
    the ``confidence`` interval of the mean, Student's t; None for fewer than 2 values)."""
    from scipy.stats import t as student_t

    x = np.asarray([v for v in values if v is not None and math.isfinite(v)], dtype=float)
    n = int(x.size)
    if n == 0:
        return {"mean": None, "ci95": None, "n": 0}
    mean = float(x.mean())
    if n < 2:
        return {"mean": mean, "ci95": None, "n": n}
    half = float(student_t.ppf(0.5 + confidence / 2, n - 1) * x.std(ddof=1) / math.sqrt(n))
    return {"mean": mean, "ci95": half, "n": n}


def _condition_key(point: dict[str, Any], keys: Sequence[str]) -> str:
    return json.dumps({k: point.get(k) for k in keys}, sort_keys=True, default=str)


def aggregate(trials: Sequence[dict[str, Any]], grid_keys: Sequence[str]) -> dict[str, Any]:
    """The summary: ``conditions`` (one per combination of the grid keys other than ``seed``,
    in the grid's order) and ``failed`` (the trials that raised, with their error).

    Each condition has its grid values under ``condition``, ``n_trials`` (trials with figures),
    ``seeds``, and ``{"mean", "ci95", "n"}`` for every figure of :data:`FIGURES`.
    """
    keys = [k for k in grid_keys if k != "seed"]
    groups: dict[str, list[dict[str, Any]]] = {}
    for trial in trials:
        groups.setdefault(_condition_key(trial["point"], keys), []).append(trial)
    conditions = []
    for key, members in groups.items():
        done = [t for t in members if t.get("metrics") is not None]
        entry: dict[str, Any] = {
            "condition": json.loads(key),
            "n_trials": len(done),
            "n_failed": sum(t.get("error") is not None for t in members),
            "n_unfinished": sum(
                t.get("metrics") is None and t.get("error") is None for t in members
            ),
            "seeds": [t["point"].get("seed") for t in done],
        }
        for fig in FIGURES:
            entry[fig] = mean_ci([t["metrics"].get(fig) for t in done])
        conditions.append(entry)
    failed = [
        {"name": t.get("name"), "point": t["point"], "error": t["error"]}
        for t in trials
        if t.get("error") is not None
    ]
    return {
        "grid_keys": list(grid_keys),
        "figures": FIGURES,
        "confidence": 0.95,
        "conditions": conditions,
        "failed": failed,
    }


def condition_curves(
    trials: Sequence[dict[str, Any]], key: str
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """One learning curve over a condition's trials: ``(timesteps, mean, ci95, n)`` at every
    timestep some trial reported (a trial's missing or None value does not count there; ci95 is
    NaN where n < 2)."""
    by_t: dict[int, list[float | None]] = {}
    for trial in trials:
        for row in trial.get("curve") or []:
            by_t.setdefault(int(row["timesteps"]), []).append(row.get(key))
    steps = np.asarray(sorted(by_t), dtype=int)
    stats = [mean_ci(by_t[int(s)]) for s in steps]

    def col(name: str) -> np.ndarray:
        return np.asarray([np.nan if s[name] is None else s[name] for s in stats], dtype=float)

    return steps, col("mean"), col("ci95"), col("n")


def _label(condition: dict[str, Any]) -> str:
    return ", ".join(f"{k}={v}" for k, v in condition.items()) or "all trials"


def plot_curves(
    path: str | Path,
    trials: Sequence[dict[str, Any]],
    grid_keys: Sequence[str],
) -> Path:
    """The learning curves of every condition (:data:`CURVES`, one panel each): the mean over
    the seeds and its 95% CI band."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = [k for k in grid_keys if k != "seed"]
    groups: dict[str, list[dict[str, Any]]] = {}
    for trial in trials:
        groups.setdefault(_condition_key(trial["point"], keys), []).append(trial)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(1, len(CURVES), figsize=(5 * len(CURVES), 4.2))
    for ax, (key, label) in zip(axes, CURVES.items(), strict=True):
        for cond, members in groups.items():
            steps, mean, half, n = condition_curves(members, key)
            if steps.size == 0:
                continue
            (line,) = ax.plot(steps, mean, label=f"{_label(json.loads(cond))} (n={int(n.max())})")
            band = np.where(np.isfinite(half), half, 0.0)
            ax.fill_between(steps, mean - band, mean + band, color=line.get_color(), alpha=0.2)
        ax.set(xlabel="policy steps", ylabel=label, title=f"{label}: mean, 95% CI over seeds")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _cell(stat: dict[str, Any]) -> str:
    if stat["mean"] is None:
        return "-"
    mean = f"{stat['mean']:.3g}"
    return mean if stat["ci95"] is None else f"{mean} ± {stat['ci95']:.2g}"


def format_markdown(summary: dict[str, Any]) -> str:
    """The summary's conditions as a Markdown table (mean ± 95% CI half-width over seeds)."""
    conds = summary["conditions"]
    keys = list(conds[0]["condition"]) if conds else []
    head = [*keys, "n", *FIGURES]
    lines = [
        "| " + " | ".join(head) + " |",
        "|" + "|".join(["---"] * len(head)) + "|",
    ]
    for c in conds:
        cells = [str(c["condition"][k]) for k in keys] + [str(c["n_trials"])]
        cells += [_cell(c[fig]) for fig in FIGURES]
        lines.append("| " + " | ".join(cells) + " |")
    text = "\n".join(lines) + "\n"
    text += "\nmean ± half-width of the 95% CI over seeds (Student's t); " + "; ".join(
        f"{k}: {v}" for k, v in FIGURES.items()
    )
    if summary["failed"]:
        text += "\n\nfailed trials:\n" + "\n".join(
            f"- {f['name']}: {f['error'].strip().splitlines()[-1]}" for f in summary["failed"]
        )
    return text + "\n"


def write_aggregate(out: str | Path, trials: Sequence[dict[str, Any]], grid_keys: Sequence[str]):
    """Write ``summary.json``, ``summary.md`` and ``curves.png`` under ``out``; return the
    summary."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    summary = aggregate(trials, grid_keys)
    (out / "summary.json").write_text(json.dumps(summary, indent=2, default=str) + "\n")
    (out / "summary.md").write_text(format_markdown(summary))
    plot_curves(out / "curves.png", trials, grid_keys)
    return summary

"""Training curves as a PNG (matplotlib's Agg renderer; no display, no pyplot global state)."""

from __future__ import annotations

import math
from pathlib import Path

from morph_warp.atomic import atomic_path

# (history keys, panel title, y label); "unit terms" are the reward terms whose values all lie in [-1, 1]
# (the imitation terms and the prior), "other terms" the rest (the energy term, in watts)
PANELS = (
    ("unit terms", "reward terms in [0, 1] (unweighted mean per step)", "reward"),
    ("other terms", "other reward terms (unweighted mean per step)", "reward"),
    (("reward/total",), "total reward (weighted sum, mean per step)", "reward"),
    (("success_rate", "eval/completed", "eval/survived"),
     "success (episodes to the clip's end); evaluation from frame 0", "share"),
    (("mpjpe_mm", "eval/mpjpe_mm"), "MPJPE (training episodes); evaluation from frame 0", "mm"),
    (("steps_per_s",), "throughput", "env steps / s"),
)


def _series(history: list[dict], key: str) -> tuple[list[float], list[float]]:
    """(env steps, values) of ``key`` over the iterations that have a finite value of it."""
    xs, ys = [], []
    for row in history:
        v = row.get(key)
        if isinstance(v, (int, float)) and math.isfinite(v):
            xs.append(float(row["env_steps"]))
            ys.append(float(v))
    return xs, ys


def plot_curves(history: list[dict], path) -> Path:
    """Draw reward terms, total reward, success rate, MPJPE and throughput against env steps (PNG, 1500 x 800);
    the evaluations from frame 0 (``eval/*``, every ``--eval-every`` iterations) beside the training episodes' values.

    Written to ``path`` atomically.

    Args:
        history: one dict per iteration with ``env_steps`` and the runner's stats (``reward/<term>``,
            ``success_rate`` in [0, 1], ``mpjpe_mm``, ``steps_per_s``, and in evaluated iterations ``eval/completed``,
            ``eval/survived`` in [0, 1] and ``eval/mpjpe_mm``); missing or non-finite values are
            skipped (``success_rate`` is NaN in iterations where no episode ended).
        path: the PNG file to write.

    Returns:
        ``path`` as a Path.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    if not history:
        raise ValueError("no training history to plot")
    fig = Figure(figsize=(15, 8), dpi=100, layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(2, 3).ravel()
    terms = sorted({k for row in history for k in row if k.startswith("reward/") and k != "reward/total"})
    unit = [k for k in terms if all(abs(v) <= 1.0 for v in _series(history, k)[1])]
    groups = {"unit terms": unit, "other terms": [k for k in terms if k not in unit]}
    for ax, (what, title, ylabel) in zip(axes, PANELS):
        keys = groups[what] if isinstance(what, str) else what
        for k in keys:
            xs, ys = _series(history, k)
            if xs:
                ax.plot(xs, ys, marker="." if len(xs) < 30 else None, label=k.removeprefix("reward/"))
        drawn = len(ax.get_lines())
        if drawn and ((isinstance(what, str) and keys) or len(keys) > 1):  # no legend over an empty panel
            ax.legend(fontsize="small", ncol=2)
        ax.set_title(title, fontsize="medium")
        ax.set_xlabel("env steps")
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
    last = history[-1]
    fig.suptitle(f"morph-warp train: {int(last.get('iteration', len(history)))} iterations, {int(last['env_steps'])} env steps")
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
    return path

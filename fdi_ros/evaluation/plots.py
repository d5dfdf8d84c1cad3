"""The seed's figures for our data: estimate, ±C·σ band, truth and alarm marks (PNG).

For the ``load_baseline`` rule (the shipped current-fault rule, in amperes) the band is
replaced by its alarm bound b + C, the baseline plus the threshold (gaps while a load is
believed present: the rule then raises nothing).

One figure per bag with two panels (current bias f_a, sensor bias f_s), drawn with
matplotlib's non-interactive Agg backend so it works on headless machines.
"""
from __future__ import annotations

import os

import numpy as np


def plot_run(rr, data, windows, cfg, outdir: str, stem: str) -> list:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    for ax, (fault, param, unit) in zip(axes, (("actuator_current", "f_a", "A"),
                                               ("position_sensor", "f_s", "rad"))):
        if param not in rr.names:
            continue
        m, s = rr.series(param)
        thr = rr.threshold.get(fault)
        C = np.nanmax(thr) if thr is not None and np.isfinite(thr).any() else np.nan
        ax.plot(rr.t, m, "b--", lw=1.2, label=f"estimate {param}")
        rule = getattr(rr, "rules", {}).get(fault, "threshold")
        bound = getattr(rr, "bound", {}).get(fault)
        if rule == "load_baseline" and bound is not None and np.isfinite(C):
            stat = rr.stat.get(fault)
            b = np.where(np.isfinite(stat) & (stat != 0.0), bound, np.nan)
            ax.plot(rr.t, b, "g-", lw=1.0, label=f"alarm bound b + {C:.2f} {unit}")
        elif np.isfinite(C):
            ax.fill_between(rr.t, -C * s, C * s, color="0.85", label=f"±{C:.2f}σ")
        truth = getattr(data, "truth", {}).get(param) if hasattr(data, "truth") else None
        if truth is None and hasattr(data, param):
            truth = getattr(data, param)
        if truth is not None:
            ax.plot(rr.t, truth, "k-", lw=1.0, label=f"true {param}")
        act = rr.active.get(fault)
        if act is not None and act.any():
            ax.plot(rr.t[act], m[act], "r|", ms=10, label="alarm")
        ax.set_ylabel(f"{param} [{unit}]")
        ax.grid(alpha=0.3)
        ax.legend(loc="upper left", fontsize=8)
    axes[-1].set_xlabel("time [s]")
    fig.suptitle(f"{stem}: {cfg.preset}")
    fig.tight_layout()
    path = os.path.join(outdir, f"{stem}_{cfg.preset}.png")
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return [path]

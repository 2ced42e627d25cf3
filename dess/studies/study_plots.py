"""Figures of a study and of an N-1 screen (PNG, through dess.studies.plots.save)."""
from __future__ import annotations

import itertools

import numpy as np

from dess.studies.plots import plt, save

# the result a study's figure shows, in this order of preference
_METRICS = (("cct_s", "CCT (s)"), ("stabilization_time_s", "stabilisation time (s)"),
            ("max_angle_spread_deg", "max angle spread (deg)"), ("sampled_spectral_radius", "spectral radius"),
            ("closed_max_real", "max real part (1/s)"))


def _metric(rows):
    for key, label in _METRICS:
        if any(isinstance(r.get(key), (int, float)) and not isinstance(r.get(key), bool) for r in rows):
            return key, label
    return None, None


def _val(r, key):
    v = r.get(key)
    return np.nan if v is None or isinstance(v, bool) else float(v)


def fig_study(rows: list[dict], axes: dict, path, title: str = ""):
    """Two axes: a heatmap; one axis or more than two: a line over the first axis, one line per
    combination of the others. None when there is nothing to plot."""
    key, label = _metric(rows)
    names = list(axes)
    if key is None or not names:
        return None
    vals = {n: [r[n] for r in rows] for n in names}
    levels = {n: list(dict.fromkeys(map(str, vals[n]))) for n in names}
    fig, ax = plt.subplots(figsize=(7, 4.5))
    if len(names) == 2:
        a, b = names
        grid = np.full((len(levels[a]), len(levels[b])), np.nan)
        for r in rows:
            grid[levels[a].index(str(r[a])), levels[b].index(str(r[b]))] = _val(r, key)
        im = ax.imshow(grid, aspect="auto", cmap="viridis")
        ax.set_yticks(range(len(levels[a])), levels[a])
        ax.set_xticks(range(len(levels[b])), levels[b])
        ax.set_ylabel(a)
        ax.set_xlabel(b)
        for (i, j), v in np.ndenumerate(grid):
            if np.isfinite(v):
                ax.text(j, i, f"{v:.3g}", ha="center", va="center", color="w", fontsize=8)
        fig.colorbar(im, ax=ax, label=label)
    else:
        x, rest = names[0], names[1:]
        for n_line, combo in enumerate(itertools.product(*(levels[n] for n in rest))):
            sel = [r for r in rows if all(str(r[n]) == c for n, c in zip(rest, combo))]
            ys = [next((_val(r, key) for r in sel if str(r[x]) == lv), np.nan) for lv in levels[x]]
            ax.plot(range(len(levels[x])), ys, "o" + ("-", "--", ":", "-.")[(n_line // 10) % 4],
                    label=" / ".join(combo) or None)
        ax.set_xticks(range(len(levels[x])), levels[x])
        ax.set_xlabel(x)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        if rest:                          # outside the axes, values only; the names as its title
            ax.legend(fontsize=6, title=" / ".join(rest), title_fontsize=6, loc="upper left",
                      bbox_to_anchor=(1.01, 1.0), ncol=1 + len(ax.lines) // 25)
    ax.set_title(title or f"{label} over {', '.join(names)}", fontsize=9)
    fig.tight_layout()
    return save(fig, path)


def fig_screen(rows: list[dict], path, title: str = ""):
    """CCT per contingency (x, in ranked order of the first controller) per controller."""
    ctrls = list(dict.fromkeys(r["controller"] for r in rows))
    conts = list(dict.fromkeys(f"{r['fault_bus']}/{r['trip']}" for r in rows))
    fig, ax = plt.subplots(figsize=(max(7, 0.12 * len(conts) + 2), 4.5))
    for c in ctrls:
        by = {f"{r['fault_bus']}/{r['trip']}": _val(r, "cct_s") for r in rows if r["controller"] == c}
        ax.plot(range(len(conts)), [by.get(k, np.nan) for k in conts], "o", ms=3, label=c)
    ax.set_xticks(range(len(conts)), conts, rotation=90, fontsize=5)
    ax.set_xlabel("contingency (fault bus / line opened), weakest first")
    ax.set_ylabel("CCT (s)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    ax.set_title(title or "N-1 screen: CCT per contingency", fontsize=9)
    fig.tight_layout()
    return save(fig, path)

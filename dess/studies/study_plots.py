"""Figures of a study and of an N-1 screen (PNG, through dess.studies.plots.save)."""
from __future__ import annotations

import itertools

import numpy as np

from dess.studies.plots import ctrl_label, ctrl_look, matplotlib, plt, save, scenario_text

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


_MARKERS = ("o", "s", "^", "D", "v", "P", "X", "*")
_DASHES = ("-", "--", ":", "-.")


def line_style(n: int) -> dict:
    """Line ``n``'s look: ten colours, then the next marker and dash with the colours again, so no
    two of the first 80 lines look the same."""
    k = n // 10
    return {"color": plt.get_cmap("tab10")(n % 10), "marker": _MARKERS[k % len(_MARKERS)],
            "linestyle": _DASHES[k % len(_DASHES)], "markersize": 4}


def fig_study(rows: list[dict], axes: dict, path, title: str = "", sc=None):
    """Two axes: a heatmap; one axis or more than two: a line over the first axis, one line per
    combination of the others. None when there is nothing to plot. ``sc``: the study's base
    scenario, named in the title."""
    key, label = _metric(rows)
    names = list(axes)
    if key is None or not names:
        return None
    vals = {n: [r[n] for r in rows] for n in names}
    levels = {n: list(dict.fromkeys(map(str, vals[n]))) for n in names}
    n_lines = int(np.prod([len(levels[n]) for n in names[1:]])) if len(names) != 2 else 0
    legend_cols = 1 + n_lines // 25 if len(names) > 1 else 0
    fig, ax = plt.subplots(figsize=(7 + 2.6 * legend_cols, 4.5))       # room for the legend outside
    if len(names) == 2:
        a, b = names
        grid = np.full((len(levels[a]), len(levels[b])), np.nan)
        for r in rows:
            grid[levels[a].index(str(r[a])), levels[b].index(str(r[b]))] = _val(r, key)
        im = ax.imshow(grid, aspect="auto", cmap="viridis")
        ax.set_yticks(range(len(levels[a])), levels[a])
        long = max(map(len, levels[b])) > 6           # names (an event axis): slanted, readable
        ax.set_xticks(range(len(levels[b])), levels[b], rotation=35 if long else 0, ha="right" if long else "center",
                      fontsize=7 if long else None)
        ax.set_ylabel(a)
        ax.set_xlabel(b)
        for (i, j), v in np.ndenumerate(grid):
            if np.isfinite(v):
                ax.text(j, i, f"{v:.3g}", ha="center", va="center", color="w", fontsize=8)
        fig.colorbar(im, ax=ax, label=label)
    else:
        x, rest = names[0], names[1:]
        by_ctrl = "controller" in rest          # then a controller's colour, the rest by marker and dash
        others = [n for n in rest if n != "controller"]
        seen: dict = {}
        for n_line, combo in enumerate(itertools.product(*(levels[n] for n in rest))):
            sel = [r for r in rows if all(str(r[n]) == c for n, c in zip(rest, combo))]
            ys = [next((_val(r, key) for r in sel if str(r[x]) == lv), np.nan) for lv in levels[x]]
            look = line_style(n_line)
            if by_ctrl:
                v = dict(zip(rest, combo))
                k = seen.setdefault(tuple(v[n] for n in others), len(seen))
                look = {**line_style(10 * k), "color": ctrl_look(v["controller"])["color"]}
            ax.plot(range(len(levels[x])), ys, **look, label=" / ".join(combo) or None)
        ax.set_xticks(range(len(levels[x])), levels[x])
        ax.set_xlabel(x)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        if rest:                          # outside the axes, values only; the names as its title
            ax.legend(fontsize=6, title=" / ".join(rest), title_fontsize=6, loc="upper left",
                      bbox_to_anchor=(1.01, 1.0), ncol=legend_cols)
    head = f"{title}: " if title else ""
    ax.set_title(f"{head}{label} over {', '.join(names)}"
                 + (f"\nbase: {scenario_text(sc, clear=key != 'cct_s')}" if sc is not None else ""),
                 fontsize=9)
    fig.tight_layout()
    return save(fig, path)


_SCREEN_LABELS = 120          # at most this many contingency names on the x axis (7 pt)


def fig_screen(rows: list[dict], path, title: str = "", sc=None):
    """CCT per contingency (x, in ranked order of the first controller) per controller;
    ``sc``: the screen's base scenario (case, model, horizon in the title)."""
    ctrls = list(dict.fromkeys(r["controller"] for r in rows))
    conts = list(dict.fromkeys(f"{r['fault_bus']}/{r['trip']}" for r in rows))
    every = -(-len(conts) // _SCREEN_LABELS)
    shown = (len(conts) + every - 1) // every
    fig, ax = plt.subplots(figsize=(max(7.0, 0.14 * shown + 2), 5.0))
    for c in ctrls:
        by = {f"{r['fault_bus']}/{r['trip']}": _val(r, "cct_s") for r in rows if r["controller"] == c}
        ax.plot(range(len(conts)), [by.get(k, np.nan) for k in conts], ls="none",
                label=ctrl_label(c), **ctrl_look(c))
    ticks = list(range(0, len(conts), every))
    ax.set_xticks(ticks, [conts[i] for i in ticks], rotation=90, fontsize=7)
    ax.tick_params(axis="y", labelsize=8)
    ax.set_xlabel("contingency (fault bus / line opened), weakest first")
    ax.set_ylabel("CCT (s)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    head = title or "N-1 screen: CCT per contingency"
    if every > 1:
        head += f" (every {every}th contingency named)"
    ax.set_title(head + (f"\n{scenario_text(sc, fault=False)}" if sc is not None else ""), fontsize=9)
    fig.tight_layout()
    return save(fig, path)


def fig_screen_generators(rows: list[dict], path, rank: str = "spread", sc=None):
    """N-1 of generators: the largest angle spread (or frequency deviation, ``rank``) per tripped
    generator (x, in the screen's ranked order, worst first) per controller, a lost synchronism as
    a hollow marker (the 180-deg criterion dashed); with the CCT below where the screen computed it."""
    key, ylab = (("max_angle_spread_deg", "max angle spread (deg)") if rank == "spread"
                 else ("max_freq_dev_hz", "max |frequency deviation| (Hz)"))
    ctrls = list(dict.fromkeys(r["controller"] for r in rows))
    gens = list(dict.fromkeys(r["gen"] for r in rows))
    with_cct = any("cct_s" in r for r in rows)
    fig, axs = plt.subplots(2 if with_cct else 1, 1, sharex=True, squeeze=False,
                            figsize=(max(7.0, 0.22 * len(gens) + 2), 6.5 if with_cct else 4.5))
    ax = axs[0, 0]
    for c in ctrls:
        look = ctrl_look(c)
        mine = {r["gen"]: r for r in rows if r["controller"] == c}
        y = [_val(mine[g], key) if g in mine else np.nan for g in gens]
        lost = [g in mine and mine[g].get("stable") is False for g in gens]
        x = np.arange(len(gens))
        ok = ~np.array(lost)
        ax.plot(x[ok], np.array(y)[ok], ls="none", label=ctrl_label(c), **look)
        if any(lost):
            hollow = {**look, "mfc": "none"}
            ax.plot(x[~ok], np.array(y)[~ok], ls="none", label=f"{ctrl_label(c)}: synchronism lost", **hollow)
        if with_cct:
            axs[1, 0].plot(x, [_val(mine[g], "cct_s") if g in mine else np.nan for g in gens], ls="none", **look)
    if rank == "spread":
        ax.axhline(180.0, color="0.4", lw=0.8, ls="--")
    ax.set_ylabel(ylab)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    ax.set_title("N-1 screen of generators: each tripped, worst first"
                 + (f"\n{scenario_text(sc, fault=False)}" if sc is not None else ""), fontsize=9)
    if with_cct:
        axs[1, 0].set_ylabel("CCT with the trip (s)")
        axs[1, 0].grid(alpha=0.3)
    low = axs[-1, 0]
    low.set_xticks(range(len(gens)), [str(g) for g in gens], fontsize=7)
    low.set_xlabel("generator tripped (1-based, the case's order)")
    fig.tight_layout()
    return save(fig, path)


def fig_choices(combos: list[dict], axes: dict, path, near=(), title: str = "", paper_ms: dict | None = None):
    """The paper-choices study at a glance: one row per combination of the unstated choices, the
    CCT of each controller as a marker on it; the combinations closest to the paper's setting
    shaded; at the right, whether coop > PFL (> MB-PSS) holds there."""
    others = [n for n in axes if n != "controller"]
    ctrls = [str(c) for c in axes.get("controller", [])]
    n = len(combos)
    fig, ax = plt.subplots(figsize=(8.5, 1.6 + 0.24 * n))
    ys = np.arange(n)[::-1]
    found = [r["cct_s"] * 1e3 for c in combos for r in c["by"].values() if r.get("status") == "found"]
    lo, hi = (min(found), max(found)) if found else (0.0, 1000.0)
    span = max(hi - lo, 10.0)
    left, right = lo - 0.08 * span, hi + 0.08 * span
    near_keys = [tuple(str(v[k]) for k in others) for v in near]
    group = None
    for y, c in zip(ys, combos):
        key = tuple(str(c["values"][k]) for k in others)
        if key in near_keys:
            ax.axhspan(y - 0.5, y + 0.5, color="gold", alpha=0.25, lw=0)
        g = key[:1]
        if group is not None and g != group:
            ax.axhline(y + 0.5, color="0.5", lw=0.8)
        group = g
        ax.axhline(y, color="0.88", lw=0.6, zorder=0)
        for x in ctrls:
            r = c["by"].get(x)
            if r is None:
                continue
            look = ctrl_look(x)
            col, mk = look["color"], look["marker"]
            if r.get("status") == "found":
                ax.plot(r["cct_s"] * 1e3, y, mk, color=col, ms=7 if mk == "*" else 5, zorder=3)
            elif r.get("status") == "stable_to_limit":
                ax.plot(right, y, ">", color=col, ms=5, zorder=3)
            else:
                ax.plot(left, y, "<", color=col, ms=5, zorder=3)
        ok = c["holds"]
        ax.annotate("yes" if ok else "no", (1.01, y), xycoords=("axes fraction", "data"), va="center",
                    fontsize=7, color="tab:green" if ok else "tab:red", fontweight="bold")
    paper = []                                # the paper's CCTs: dotted lines, named in the legend
    if paper_ms:
        for x, v in paper_ms.items():
            if x in ctrls:
                col = ctrl_look(x)["color"]
                ax.axvline(v, color=col, ls=":", lw=1.2)
                paper.append(matplotlib.lines.Line2D([], [], color=col, ls=":", lw=1.2,
                                                     label=f"paper {ctrl_label(x)}: {v:.0f} ms"))
                right = max(right, v + 0.03 * span)
    ax.set_xlim(left, right)
    ax.set_ylim(-0.5, n - 0.5)
    ax.set_yticks(ys, [" / ".join(_short(k, c["values"][k]) for k in others) for c in combos], fontsize=6)
    ax.set_ylabel(" / ".join(others), fontsize=7)
    ax.set_xlabel("critical clearing time (ms)")
    ax.grid(alpha=0.3, axis="x")
    order = "coop > PFL > MB-PSS" if "pss" in ctrls else "coop > PFL"
    ax.annotate("holds?", (1.01, 1.0), xycoords="axes fraction", va="bottom", fontsize=7)
    handles = [matplotlib.lines.Line2D([], [], ls="none", label=ctrl_label(x), **ctrl_look(x)) for x in ctrls]
    if near:
        handles.append(matplotlib.patches.Patch(color="gold", alpha=0.4, label="closest to the paper's setting"))
    handles += paper
    ax.legend(handles=handles, fontsize=7, ncol=min(len(handles), 4), loc="lower center",
              bbox_to_anchor=(0.5, 1.0), frameon=False)
    ax.set_title(f"{title}\nat the right: does the paper's ordering {order} hold?" if title else
                 f"does the paper's ordering {order} hold?", fontsize=9,
                 pad=6 + 12 * -(-len(handles) // 4))          # above the legend's rows
    fig.tight_layout()
    return save(fig, path)


def _short(k, v) -> str:
    if isinstance(v, bool):
        return f"{'gov' if k == 'governor' else k} {'on' if v else 'off'}"
    if k == "tf_s":
        return f"{v:g} s"
    return str(v)

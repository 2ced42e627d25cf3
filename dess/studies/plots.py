"""Figures as PNG (matplotlib, Agg backend): Fig. 2, 4, 5, 6 of the paper, from our runs.

Every title that names the fault, the model or the controller is derived from the scenario
(``fault_text``, ``model_text``, ``control_text``), never written out."""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

os.environ.setdefault("MPLBACKEND", "Agg")
import matplotlib  # noqa: E402
matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

CTRL_NAMES = {"none": "open loop", "local": "local PI", "pfl": "PFL", "coop": "cooperative (eq. 15)",
              "pss": "MB-PSS"}
# one look per controller in every figure (colour, marker); a plug-in law gets a colour of its
# own from _PLUGIN_COLOURS by its name, the same in every figure
_CTRL_STYLE = {"none": ("0.45", "o"), "pss": ("tab:purple", "D"), "pfl": ("tab:blue", "s"),
               "local": ("tab:orange", "^"), "coop": ("tab:red", "*")}
_PLUGIN_COLOURS = ("tab:brown", "tab:pink", "tab:olive", "tab:cyan", "tab:green", "0.15")
_PLUGIN_MARKERS = ("v", "P", "X", "h")


def ctrl_look(name) -> dict:
    """``color``, ``marker`` and marker size ``ms`` of controller ``name`` (a built-in, or a
    plug-in spec): matplotlib keyword arguments."""
    import zlib
    base = str(name).split("(")[0].strip()
    if base in _CTRL_STYLE:
        c, m = _CTRL_STYLE[base]
    else:
        h = zlib.crc32(base.encode())
        c, m = _PLUGIN_COLOURS[h % len(_PLUGIN_COLOURS)], _PLUGIN_MARKERS[h % len(_PLUGIN_MARKERS)]
    return {"color": c, "marker": m, "ms": 6.5 if m == "*" else 4.5}      # a star looks smaller


def ctrl_label(name) -> str:
    return CTRL_NAMES.get(str(name), str(name))


def scenario_text(sc, fault: bool = True, clear: bool = True) -> str:
    """'ieee39: solid three-phase fault at bus 17 ...; classical model (D = 0), 10-s horizon'
    (``fault=False``: without the fault, e.g. a screen's; ``clear=False``: without the clearing
    time, e.g. a CCT's)."""
    case = Path(str(sc.case)).name
    f = f"{fault_text(sc, clear=clear)}; " if fault else ""
    return f"{case}: {f}{model_text(sc)}, {sc.tf_s:g}-s horizon"


def lines_text(trip) -> str:
    from plant_server.case import line_text
    return ", ".join(line_text(l) for l in trip)          # A-B, or A-B:CKT


def fault_text(sc, clear: bool = True) -> str:
    """'three-phase fault at bus 17 at 0.5 s, cleared after 100 ms by opening line 16-17'; a
    timeline ([[events]]): its events in order."""
    if getattr(sc, "events", None):
        import textwrap
        from dess.config.events import timeline_text
        return textwrap.fill(timeline_text(sc), 130)
    if sc.fault_bus is None:
        return f"no fault{', line(s) ' + lines_text(sc.trip) + ' opened' if sc.trip else ''}"
    solid = sc.fault_r_pu == 0 and sc.fault_x_pu == 0
    s = f"{'solid ' if solid else ''}three-phase fault at bus {sc.fault_bus} at {sc.t_fault_s:g} s"
    s += f", cleared after {sc.clear_s * 1e3:.0f} ms" if clear else ", cleared"
    if sc.trip:
        s += f" by opening line{'s' if len(sc.trip) > 1 else ''} {lines_text(sc.trip)}"
    else:
        s += " (no line opened)"
    return s


def _event_marks(sc, axes) -> None:
    """A timeline on a figure: every fault shaded until its clearing (red), every attack window
    (orange, hatched), every event a dotted line."""
    from dess.config.events import attack_spans, describe, fault_spans
    for a in axes:
        for t0, t1 in fault_spans(sc):
            a.axvspan(t0, sc.tf_s if t1 is None else t1, color="tab:red", alpha=0.15, lw=0)
        for t0, t1, _txt in attack_spans(sc):
            a.axvspan(t0, min(t1, sc.tf_s), color="tab:orange", alpha=0.12, lw=0, hatch="//")
        for t, _txt in describe(sc):
            a.axvline(t, c="tab:red", lw=0.7, ls=":")


def model_text(sc) -> str:
    if sc.model == "detailed":
        return (f"detailed model ({sc.machine.upper()}, exciter {sc.exciter}, PSS {sc.pss}"
                f"{', governors' if sc.governor else ''})")
    return f"classical model (D = {sc.D_pu:g})"


def control_text(sc) -> str:
    from agents.plugins import label
    tag = label(sc)               # a plug-in or --param: spec(params) [hash12] (docs/controllers.md)
    name = CTRL_NAMES.get(sc.controller, sc.controller) if tag == sc.controller else tag
    if sc.controller in ("none", "pss"):
        return name
    s = f"{name}, storage at the {'terminal bus' if sc.storage_model == 'terminal' else 'swing equation'}"
    if sc.controller == "coop":
        s += f", {sc.topology} graph"
    if sc.controller in ("coop", "local"):
        s += f", {sc.integrator}-Euler integral, anti-windup {sc.anti_windup}"
    return s


def save(fig, path) -> Path:
    """Write ``fig`` as a PNG at ``path`` whole (dess.config.files.atomic_write_bytes) and close it."""
    import io
    from dess.config.files import atomic_write_bytes
    buf = io.BytesIO()
    try:
        fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    finally:
        plt.close(fig)
    return atomic_write_bytes(path, buf.getvalue())


def _ring_order(comp, edges):
    """Walk along links (smallest unvisited neighbour first) so most links lie on the ring."""
    nb = {i: sorted({b for a, b in edges if a == i} | {a for a, b in edges if b == i}) for i in comp}
    order, seen = [comp[0]], {comp[0]}
    while len(order) < len(comp):
        nxt = [j for j in nb[order[-1]] if j not in seen] or [j for j in comp if j not in seen]
        order.append(nxt[0]); seen.add(nxt[0])
    return order


def _group_layout(comps, n, edges):
    """Each connected group on its own circle, the groups side by side (unconnected groups stay apart)."""
    pos = np.zeros((n, 2))
    m = len(comps)
    for c, comp in enumerate(comps):
        comp = _ring_order(comp, edges)
        cx = (c - (m - 1) / 2) * 2.4
        r = 0.25 + 0.12 * len(comp)
        for k, i in enumerate(comp):
            a = np.pi / 2 - 2 * np.pi * k / len(comp)
            pos[i - 1] = (cx + r * np.cos(a), r * np.sin(a))
    return pos


def fig2(abs_B: np.ndarray, buses, path, graph=None):
    """|B| with the colour scale set by the off-diagonal couplings (the diagonal is printed, not
    coloured), beside the communication graph derived from it (the paper's Fig. 3 rule)."""
    from topology.graph import derive_strongest
    B = np.asarray(abs_B, dtype=float)
    n = len(buses)
    g = graph or derive_strongest(B, k=2)
    off = B.copy()
    np.fill_diagonal(off, np.nan)
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11.5, 4.8), gridspec_kw={"width_ratios": [1.15, 1]})
    cmap = matplotlib.colormaps["viridis"].with_extremes(bad="0.85")
    im = a1.imshow(off, cmap=cmap, vmin=0, vmax=np.nanmax(off))
    for i in range(n):
        a1.text(i, i, f"{B[i, i]:.0f}", ha="center", va="center", fontsize=6.5, color="k")
    a1.set_xticks(range(n), [str(b) for b in buses])
    a1.set_yticks(range(n), [str(b) for b in buses])
    a1.set_xlabel("terminal bus"); a1.set_ylabel("terminal bus")
    a1.set_title("|B_ij| of the Kron-reduced IEEE 39-bus network (pu)\n"
                 "colours: off-diagonal couplings; grey: diagonal |B_ii| (value printed)", fontsize=9)
    fig.colorbar(im, ax=a1, label="|B_ij| (pu), i ≠ j", shrink=0.85)
    # the derived graph: node = agent (its terminal bus), width ~ |B_ij|, colour = connected group
    comps = g.components()
    pos = _group_layout(comps, n, g.edges())
    colours = ["tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple"]
    comp_of = {i: c for c, comp in enumerate(comps) for i in comp}
    edges = g.edges()
    wmax = max((B[a - 1, b - 1] for a, b in edges), default=1.0)
    for a, b in edges:
        (x0, y0), (x1, y1) = pos[a - 1], pos[b - 1]
        a2.plot([x0, x1], [y0, y1], "-", c=colours[comp_of[a] % 5], lw=0.8 + 3.2 * B[a - 1, b - 1] / wmax,
                alpha=0.8, zorder=1)
        a2.text(0.5 * (x0 + x1), 0.5 * (y0 + y1), f"{B[a - 1, b - 1]:.1f}", fontsize=6, ha="center",
                va="center", color="0.25", bbox=dict(fc="white", ec="none", pad=0.3, alpha=0.8), zorder=2)
    for i in range(n):
        c = colours[comp_of[i + 1] % 5]
        a2.scatter(*pos[i], s=520, c="white", edgecolors=c, linewidths=2, zorder=3)
        a2.text(*pos[i], f"{i + 1}\n{buses[i]}", ha="center", va="center", fontsize=7, zorder=4)
    handles = [matplotlib.lines.Line2D([], [], c=colours[c % 5], lw=2.5,
                                       label="{" + ",".join(map(str, comp)) + "}") for c, comp in enumerate(comps)]
    a2.legend(handles=handles, fontsize=7, loc="lower center", bbox_to_anchor=(0.5, -0.14), ncol=len(comps),
              title=f"{len(comps)} connected group{'s' if len(comps) > 1 else ''} (agents)", title_fontsize=7,
              frameon=False)
    a2.set_xlim(pos[:, 0].min() - 0.4, pos[:, 0].max() + 0.4); a2.set_ylim(pos[:, 1].min() - 0.4, pos[:, 1].max() + 0.4)
    a2.set_aspect("equal"); a2.axis("off")
    a2.set_title(f"Communication graph derived from |B| (Fig. 3 rule: each agent linked\nto its two strongest "
                 f"couplings, two-way): {len(edges)} links; node: agent / bus, label: |B_ij|", fontsize=9)
    return save(fig, path)


def fig4(res, path, title=None):
    """Rotor angles (relative to the centre of inertia), speeds with the ±band, and every agent's
    storage power as a fraction of its own limit; the fault is shaded. A storage device with finite
    energy (plant_server.storage) adds a fourth panel: every unit's state of charge."""
    sc = res.scenario
    H = res.inertia_s
    coi = (res.delta @ H) / H.sum()
    soc = getattr(res, "soc", None)
    soc = soc if soc is not None and np.isfinite(soc).any() else None
    if soc is None:
        fig, (a1, a2, a3) = plt.subplots(3, 1, figsize=(7.5, 8.2), sharex=True,
                                         gridspec_kw={"height_ratios": [1.1, 1, 0.9]})
        panels = (a1, a2, a3)
    else:
        fig, (a1, a2, a3, a4) = plt.subplots(4, 1, figsize=(7.5, 10.2), sharex=True,
                                             gridspec_kw={"height_ratios": [1.1, 1, 0.9, 0.8]})
        panels = (a1, a2, a3, a4)
    cols = matplotlib.colormaps["tab10"].colors
    lim = np.asarray(res.limit_pu, dtype=float)
    lim_k = getattr(res, "limit_k", None)         # a timeline changed the limit: each step's
    Ps = np.asarray(res.P_s, dtype=float)
    L = lim[None, :] if lim_k is None else np.asarray(lim_k, dtype=float)
    frac = np.divide(Ps, L, out=np.zeros_like(Ps), where=L > 0)
    tk = np.asarray(res.t_k, dtype=float)
    for i, b in enumerate(res.gen_buses):
        c = cols[i % 10]
        a1.plot(res.t, np.rad2deg(res.delta[:, i] - coi), lw=1, c=c, label=f"G{i + 1} (bus {b})")
        a2.plot(res.t, 60 + res.d_omega[:, i] / (2 * np.pi), lw=1, c=c)
    a1.set_ylabel("δ − δ_COI (deg)")
    a2.axhline(60 + sc.freq_band_hz, ls="--", c="k", lw=0.8)
    a2.axhline(60 - sc.freq_band_hz, ls="--", c="k", lw=0.8, label=f"60 ± {sc.freq_band_hz:g} Hz")
    a2.set_ylabel("speed (Hz)")
    _storage_map(a3, tk, frac, sc)
    lim0 = L[0] if len(L) else lim                 # the limit at the start (a timeline may change it)
    lo, hi = (lim0.min(), lim0.max()) if len(lim0) else (0.0, 0.0)
    sat = res.summary()["saturated_time_s"]
    none = sc.controller in ("none", "pss")
    a3.set_title("no storage control (P_s = 0)" if none else
                 f"storage P_s,i / limit_i; limit ±{sc.limit_frac * 100:g} % of P_m,i: "
                 f"{lo * sc.base_mva:.0f}-{hi * sc.base_mva:.0f} MW; at the limit {sat:.1f} agent-s",
                 fontsize=7, loc="left")
    if soc is not None:                   # state of charge per unit, the bounds dashed
        t_soc = res.t if len(soc) == len(res.t) else np.asarray(res.t_k, dtype=float)[:len(soc)]
        for i in range(soc.shape[1]):
            a4.plot(t_soc, 100 * soc[:, i], lw=1, c=cols[i % 10])
        from dess.config.storage import merged
        bounds = {(p["soc_min"], p["soc_max"]) for p in (merged(sc.storage, int(b), sc.limit_frac)
                                                         for b in res.gen_buses) if np.isfinite(p["energy_mwh"])}
        for lo_s, hi_s in bounds:
            for v in (lo_s, hi_s):
                a4.axhline(100 * v, ls="--", c="k", lw=0.8)
        a4.set_ylabel("state of charge (%)")
        a4.grid(alpha=0.25)
    panels[-1].set_xlabel("t (s)")
    if getattr(sc, "events", None):
        _event_marks(sc, panels)
    elif sc.fault_bus is not None:
        for a in panels:
            a.axvspan(sc.t_fault_s, sc.t_clear_s, color="tab:red", alpha=0.15, lw=0)
            a.axvline(sc.t_clear_s, c="tab:red", lw=0.7, ls=":")
        a1.text(sc.t_clear_s, 1.0, f" fault {sc.t_fault_s:g} s → cleared {sc.t_clear_s:g} s",
                transform=a1.get_xaxis_transform(), fontsize=7, color="tab:red", va="top")
    elif sc.trip:
        for a in panels:
            a.axvline(sc.t_fault_s, c="tab:red", lw=0.7, ls=":")
    for a in (a1, a2):
        a.grid(alpha=0.25)
    a3.grid(alpha=0.25, axis="x")
    from plant_server.metrics import stabilisation_text
    s = res.summary()
    st = s["stabilization_time_s"]
    verdict = ("stable" if s["stable"] else "LOST SYNCHRONISM") + \
              f", stabilisation {stabilisation_text(st, sc)}"
    a1.set_title(title or f"{model_text(sc)}; {control_text(sc)}\n{fault_text(sc)}: {verdict}", fontsize=9)
    h, lab = a1.get_legend_handles_labels()
    panels[-1].legend(h, lab, fontsize=7, ncol=5, loc="upper center", bbox_to_anchor=(0.5, -0.3), frameon=False)
    a2.legend(fontsize=6, loc="lower right")
    fig.align_ylabels(panels)
    return save(fig, path)


def _storage_map(ax, tk, frac, sc):
    """Every agent's storage power as a fraction of its own limit, a row per agent over time
    (dark red / dark blue: at the +/- limit, white: 0), a colour bar beside it."""
    n = frac.shape[1] if frac.ndim == 2 else 0
    t1 = (tk[-1] + sc.Ts_s) if len(tk) else sc.tf_s
    t0 = tk[0] if len(tk) else 0.0
    data = 100 * frac.T if len(tk) else np.zeros((max(n, 1), 1))
    im = ax.imshow(data, aspect="auto", cmap="RdBu_r", vmin=-100, vmax=100, interpolation="nearest",
                   extent=(t0, t1, max(n, 1) + 0.5, 0.5))
    ax.set_yticks(range(1, n + 1), [f"G{i}" for i in range(1, n + 1)] if n <= 20 else
                  [f"G{i}" if i % max(1, n // 10) == 0 else "" for i in range(1, n + 1)], fontsize=7)
    ax.set_ylabel("agent")
    cax = ax.inset_axes([1.01, 0.0, 0.018, 1.0])
    cb = ax.figure.colorbar(im, cax=cax, ticks=[-100, -50, 0, 50, 100])
    cb.set_label("P_s,i / limit_i (%)", fontsize=7)
    cb.ax.tick_params(labelsize=7)


def fig5(sweeps: dict, path, sc=None, note=""):
    """Stabilisation time vs clearing time per controller; runs that stay in synchronism but never
    settle, and runs that lose synchronism, are shown as separate marker rows above."""
    names = list(sweeps)
    fig, (top, ax) = plt.subplots(2, 1, figsize=(7, 5.6), sharex=True,
                                  gridspec_kw={"height_ratios": [0.22 * max(len(names), 1) + 0.3, 3]})
    for k, name in enumerate(names):
        rows = sweeps[name]
        look = ctrl_look(name)
        c = look["color"]
        ok = [r for r in rows if r["stabilization_time_s"] is not None]
        if ok:                             # a legend entry only for a line that is drawn; broken
            ys = [np.nan if r["stabilization_time_s"] is None else r["stabilization_time_s"] for r in rows]
            ax.plot([r["clear_s"] * 1e3 for r in rows], ys, "-", label=ctrl_label(name),   # where it did
                    **look)                                                                # not settle
        never = [r["clear_s"] * 1e3 for r in rows if r["stable"] and r["stabilization_time_s"] is None]
        lost = [r["clear_s"] * 1e3 for r in rows if not r["stable"]]
        top.plot(never, [k] * len(never), "o", mfc="none", ms=4, c=c, ls="none")
        top.plot(lost, [k] * len(lost), "x", ms=4, c=c, ls="none")
    top.set_yticks(range(len(names)), [ctrl_label(n) for n in names], fontsize=7)
    for lab, n in zip(top.get_yticklabels(), names):
        lab.set_color(ctrl_look(n)["color"])
    top.set_ylim(len(names) - 0.5, -0.5)
    top.grid(alpha=0.3, axis="x")
    band = sc.freq_band_hz if sc is not None else 0.05
    top.legend(handles=[matplotlib.lines.Line2D([], [], marker="o", mfc="none", c="0.3", ls="none",
                                                label=f"in synchronism, not settled by tf (±{band:g} Hz)"),
                        matplotlib.lines.Line2D([], [], marker="x", c="0.3", ls="none", label="lost synchronism")],
               fontsize=7, loc="lower center", bbox_to_anchor=(0.5, 1.0), ncol=2, frameon=False)
    ax.set_xlabel("clearing time (ms)"); ax.set_ylabel("stabilisation time (s)")
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    if not any(r["stabilization_time_s"] is not None for rows in sweeps.values() for r in rows):
        ax.text(0.5, 0.5, f"no run settled within ±{band:g} Hz (see the rows above)", transform=ax.transAxes,
                ha="center", va="center", fontsize=9, color="0.3")
        ax.set_yticks([])
    title = ""
    if sc is not None:
        title = f"{fault_text(sc, clear=False)[0].upper()}{fault_text(sc, clear=False)[1:]}; {model_text(sc)}, " \
                f"{sc.tf_s:g}-s horizon"
    if note:
        title += f"\n{note}"
    if title:
        top.set_title(title, fontsize=9, pad=22)
    return save(fig, path)


def fig6(ev_open, ev_closed, path, label="coop", sampled=None, Ts_s=None, detailed=False, title=None):
    """Continuous-time eigenvalues (s-plane); on the detailed model also a view of the
    electromechanical modes (0.1-3 Hz); and the sampled-data loop's eigenvalues in the z-plane
    with the unit circle (its spectral radius is what decides growth as implemented)."""
    o = np.asarray(ev_open, dtype=float).reshape(-1, 2); c = np.asarray(ev_closed, dtype=float).reshape(-1, 2)
    n = 1 + bool(detailed) + 2 * (sampled is not None)      # the z-plane and its zoom side by side
    rows = 2 if n == 4 else 1                                 # four panels: two by two
    fig, axes = plt.subplots(rows, n // rows, figsize=(5.2 * n / rows, 4.6 * rows))
    axes = np.atleast_1d(axes).ravel()
    views = [("all", axes[0])] + ([("em", axes[1])] if detailed else [])
    c_open, c_closed = ctrl_look("none")["color"], ctrl_look(str(label).split(",")[0])["color"]
    for kind, ax in views:
        ax.plot(o[:, 0], o[:, 1], "s", mfc="none", ms=5, c=c_open, label="open loop")
        ax.plot(c[:, 0], c[:, 1], "x", ms=5, c=c_closed, label=f"closed loop ({label})")
        ax.axvline(0, c="k", lw=0.6)
        ax.set_xlabel("Re (1/s)"); ax.set_ylabel("Im (rad/s)"); ax.grid(alpha=0.3)
        if kind == "all":
            ax.set_title("continuous time (s-plane), all modes", fontsize=9)
            ax.legend(fontsize=7, loc="upper left")
        else:
            w0, w1 = 2 * np.pi * 0.1, 2 * np.pi * 3.0
            em = np.r_[o[(o[:, 1] >= w0) & (o[:, 1] <= w1)], c[(c[:, 1] >= w0) & (c[:, 1] <= w1)]]
            re = em[:, 0] if len(em) else np.array([-1.0, 0.5])
            pad = 0.1 * max(re.max() - re.min(), 0.2)
            ax.set_xlim(min(re.min(), 0) - pad, max(re.max(), 0) + pad)
            ax.set_ylim(w0, w1)
            ax.axvspan(0, ax.get_xlim()[1], color="tab:red", alpha=0.07, lw=0)
            npos_o = int(np.sum(o[(o[:, 1] >= w0) & (o[:, 1] <= w1), 0] > 1e-7))
            npos_c = int(np.sum(c[(c[:, 1] >= w0) & (c[:, 1] <= w1), 0] > 1e-7))
            ax.set_title(f"electromechanical modes (0.1-3 Hz): Re > 0 for {npos_o} open-loop, "
                         f"{npos_c} closed-loop", fontsize=9)
            sec = ax.secondary_yaxis("right", functions=(lambda w: w / (2 * np.pi), lambda f: f * 2 * np.pi))
            sec.set_ylabel("f (Hz)")
    if sampled is not None:
        ax, zoom = axes[-2], axes[-1]
        z = np.asarray(sampled, dtype=float).reshape(-1, 2)
        th = np.linspace(0, 2 * np.pi, 400)
        ax.plot(np.cos(th), np.sin(th), c="k", lw=0.8, label="unit circle")
        mod = np.hypot(z[:, 0], z[:, 1])
        out = mod > 1 + 1e-9
        ax.plot(z[~out, 0], z[~out, 1], "o", mfc="none", ms=4, c="tab:green", label="|z| ≤ 1")
        ax.plot(z[out, 0], z[out, 1], "o", ms=5, c="tab:red", label="|z| > 1 (grows)")
        k = int(np.argmax(mod)) if len(mod) else None
        if k is not None:
            ax.annotate(f"ρ = {mod[k]:.4f}", (z[k, 0], z[k, 1]), xytext=(-60, 18), textcoords="offset points",
                        fontsize=8, arrowprops=dict(arrowstyle="->", lw=0.7))
        if len(mod):        # zoom on the eigenvalues, which crowd near z = 1 for a short sample period
            zoom.plot(np.cos(th), np.sin(th), c="k", lw=0.8)
            zoom.plot(z[~out, 0], z[~out, 1], "o", mfc="none", ms=4, c="tab:green")
            zoom.plot(z[out, 0], z[out, 1], "o", ms=5, c="tab:red")
            near = z[mod > 0.8] if np.any(mod > 0.8) else z      # the modes that decide growth
            x0, x1, y0, y1 = near[:, 0].min(), near[:, 0].max(), near[:, 1].min(), near[:, 1].max()
            h = 0.55 * max(x1 - x0, y1 - y0, 0.05) * 1.1
            cx, cy = 0.5 * (x0 + x1), 0.5 * (y0 + y1)
            zoom.set_xlim(cx - h, cx + h); zoom.set_ylim(cy - h, cy + h); zoom.set_aspect("equal")
            zoom.grid(alpha=0.3)
            zoom.set_xlabel("Re z"); zoom.set_ylabel("Im z")
            n_near = int(np.sum(mod > 0.8))
            zoom.set_title("zoom on the grey square: " + (f"the {n_near} eigenvalues with |z| > 0.8"
                                                          if n_near else "every eigenvalue"), fontsize=9)
            ax.add_patch(matplotlib.patches.Rectangle((cx - h, cy - h), 2 * h, 2 * h, fill=False, ec="0.5", lw=0.9))
            if k is not None:
                zoom.annotate(f"ρ = {mod[k]:.4f}", (z[k, 0], z[k, 1]),        # towards the centre
                              xytext=(-70, -18 if z[k, 1] > cy else 18),
                              textcoords="offset points", fontsize=8,
                              arrowprops=dict(arrowstyle="->", lw=0.7))
        else:
            zoom.axis("off")
        r = max(1.15, float(mod.max()) * 1.08 if len(mod) else 1.15)
        ax.set_xlim(-r, r); ax.set_ylim(-r, r); ax.set_aspect("equal")
        ax.axhline(0, c="0.6", lw=0.5); ax.axvline(0, c="0.6", lw=0.5)
        ax.set_xlabel("Re z"); ax.set_ylabel("Im z"); ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="lower left", ncol=3, columnspacing=0.8, handletextpad=0.3)
        ts = f"every {Ts_s:.4f} s, " if Ts_s else ""
        ax.set_title(f"sampled-data loop ({ts}ZOH, as implemented): z-plane", fontsize=9)
    fig.suptitle(title or f"Eigenvalues of the linearised IEEE 39-bus system, {label}", fontsize=10)
    fig.tight_layout()
    return save(fig, path)


def fig_sweep(report: dict, by_ctrl: dict, path, sc):
    """CCT against link delay or drop (dess sweep), with the linear delay margin when computed;
    a search stable up to t_max is drawn as an open triangle (a lower bound, not a CCT)."""
    what = report["what"]
    vals = report["values"]
    fig, ax = plt.subplots(figsize=(6.5, 4))
    x = vals if what == "delay" else [v * 100 for v in vals]
    for c, rs in by_ctrl.items():
        y = [np.nan if v is None else v for v in report["cct_s"][c]]
        line, = ax.plot(x, y, "-", label=ctrl_label(c), **ctrl_look(c))
        up = [(xv, r.t_max_s) for xv, r in zip(x, rs) if r.status == "stable_to_limit"]
        if up:
            ax.plot(*zip(*up), "^", mfc="none", c=line.get_color(), ms=5)
    if report.get("linear_delay_margin_ms") is not None:
        ax.axvline(report["linear_delay_margin_ms"], ls="--", c="k", lw=0.8, label="linear delay margin (coop)")
    ax.set_xlabel("constant delay on neighbour links (ms)" if what == "delay" else "drop probability on neighbour links (%)")
    ax.set_ylabel("CCT (s)"); ax.grid(alpha=0.3); ax.legend(fontsize=8)
    ax.set_title(f"CCT, {report['criterion']}\n{scenario_text(sc, clear=False)}", fontsize=9)
    return save(fig, path)

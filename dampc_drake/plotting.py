"""Figures of the paper (Fig. 1, 7, 8, 9a, 9b, 10b, 10c) from run logs. The only module that
imports matplotlib.

Each ``fig_*(scenario, logs)`` returns a ``matplotlib.figure.Figure`` (None when it does not
apply), built without pyplot: importing this module changes no backend or global state, so the
functions compose in a notebook (``display(fig)``) as in a script. Each also draws into the
caller's axes instead: ``ax=`` for the one-panel figures, ``axes=`` (a sequence of the number of
panels the docstring names) for the multi-panel ones; it then returns the axes' figure and leaves
the figure's title (``suptitle``) and layout to the caller. Legends sit outside the data: above
or beside the axes, or at ``loc="best"`` (``tests/test_plotting.py`` checks that none covers a
plotted point). ``make_figures(scenario, logs,
out_dir)`` writes every figure that applies to the scenario as PNG and PDF and returns the paths:

==========================  ===============================================  ===========
file stem                   content                                          written when
==========================  ===============================================  ===========
fig7_position_xz            x and z vs time, one row per controller          always
fig8_total_thrust           sum of rotor thrusts vs time                     always
fig9a_tracking              x, y, z vs time per controller (+ xy plot)       always
fig9b_disturbance_estimate  NDOB force estimate vs applied force, world      some log has d_hat
                            frame, first 10 s
fig10b_xz_tube              xz trajectory, obstacles cut at y = 0, tube      obstacles
fig10c_bound                ||x_r - x_p|| vs the bound of eq. 45             some log has a bound
fig1_scene_3d               3-D scene, obstacles, trajectories               obstacles
==========================  ===============================================  ===========
"""
from __future__ import annotations

from pathlib import Path

import matplotlib
import numpy as np
from matplotlib.collections import PatchCollection
from matplotlib.figure import Figure
from matplotlib.patches import Circle

from dampc_drake.metrics import tangent_error_norm

LABELS = {"vanilla-mpc": "Vanilla MPC", "l1-nmpc": r"$\mathcal{L}_1$-NMPC", "da-mpc": "DA-MPC"}
COLORS = {"vanilla-mpc": "tab:red", "l1-nmpc": "tab:green", "da-mpc": "tab:blue"}
SHADES = ("#ffffff", "#fff3b0")  # white / yellow as in Fig. 7, alternating per interval


def _label(c):
    return LABELS.get(c, c)


def _color(c):
    return COLORS.get(c, None)


def _shade(ax, scenario):
    """Shade disturbance intervals alternately white / yellow (paper Fig. 7)."""
    for i, (t0, t1, _lab) in enumerate(scenario.disturbance_intervals):
        if i % 2 == 1:
            ax.axvspan(t0, t1, color=SHADES[1], alpha=0.7, lw=0, zorder=0)


def _save(fig, out_dir: Path, stem: str) -> list:
    paths = []
    for ext in ("png", "pdf"):
        path = out_dir / f"{stem}.{ext}"
        fig.savefig(path, dpi=150 if ext == "png" else None, bbox_inches="tight")
        paths.append(path)
    return paths


save_figure = _save  # public name: robot_runner saves its figures the same way


def _one_ax(ax, figsize, **kw):
    """(figure, axes, owned): a new one-panel Figure, or the caller's ``ax`` and its figure."""
    if ax is None:
        fig = Figure(figsize=figsize)
        return fig, fig.add_subplot(**kw), True
    if kw.get("projection") == "3d" and getattr(ax, "name", "") != "3d":
        raise ValueError(f"ax: a 3-D axes is needed (add_subplot(projection='3d')), got {getattr(ax, 'name', ax)!r}")
    return ax.figure, ax, False


def _many_axes(axes, n: int, figsize, sharex=True):
    """(figure, array of n axes, owned): a new Figure with n stacked panels, or the caller's ``axes``."""
    if axes is None:
        fig = Figure(figsize=figsize)
        return fig, np.atleast_1d(fig.subplots(n, 1, sharex=sharex, squeeze=False)[:, 0]), True
    axes = np.asarray(axes, dtype=object).ravel()
    if axes.size != n:
        raise ValueError(f"axes: this figure draws {n} panels, got {axes.size} axes")
    return axes[0].figure, axes, False


def _suptitle(fig, owned: bool, text: str, **kw) -> None:
    if owned:  # the caller's figure keeps its own title
        fig.suptitle(text, **kw)


def fig_robot_state_input(scenario, logs: dict, nq: int, axes=None) -> Figure:
    """Any robot (``robot_runner``): each state coordinate (q then v) and the inputs against time,
    one line per controller, the regulation target dashed; ``axes``: nx + 1 panels."""
    nx = next(iter(logs.values()))["x"].shape[1]
    fig, axes, owned = _many_axes(axes, nx + 1, (7, 1.8 * (nx + 1)))
    for c, log in logs.items():
        for i in range(nx):
            axes[i].plot(log["t"], log["x"][:, i], label=c)
            axes[i].axhline(log["x_ref"][i], color="k", lw=0.6, ls="--")
            axes[i].set_ylabel(f"{'q' if i < nq else 'v'}{i % nq}")
        axes[nx].plot(log["t"], log["u"], label=c)
    axes[nx].set_ylabel("u")
    axes[nx].set_xlabel("t [s]")
    axes[0].legend(loc="upper left", bbox_to_anchor=(1.0, 1.0), fontsize=8)
    _suptitle(fig, owned, f"{scenario.name}: state and input")
    return fig


def fig_robot_estimate(scenario, logs: dict, nq: int, axes=None) -> Figure | None:
    """Any robot: the NDOB's generalised-force estimate (eq. 13-18) against the applied one;
    ``axes``: nq panels."""
    da = {c: log for c, log in logs.items() if not np.all(np.isnan(log["d_hat"]))}
    if not da:
        return None
    fig, axes, owned = _many_axes(axes, nq, (7, 2.2 * nq))
    for c, log in da.items():
        for i in range(nq):
            axes[i].plot(log["t"], log["tau_d"][:, i], "k", lw=1.0, label="applied tau_d")
            axes[i].plot(log["t"], log["d_hat"][:, i], "--", label=f"d_hat ({c})")
            axes[i].set_ylabel(f"generalized force {i}")
    axes[0].legend(loc="upper left", bbox_to_anchor=(1.0, 1.0), fontsize=8)
    axes[-1].set_xlabel("t [s]")
    _suptitle(fig, owned, f"{scenario.name}: NDOB estimate (eq. 13-18) vs applied disturbance")
    return fig


def _title(scenario, text):
    fast = " (--fast)" if getattr(scenario, "is_fast", False) else ""
    return f"{scenario.name}{fast}: {text}"


def fig_position_xz(scenario, logs, axes=None):
    """Fig. 7: desired (dashed) and real x and z per controller; ``axes``: one panel per controller."""
    n = len(logs)
    fig, axes, owned = _many_axes(axes, n, (7, 2.2 * n + 0.6))
    for ax, (c, log) in zip(axes, logs.items()):
        _shade(ax, scenario)
        t = log["t"]
        ax.plot(t, log["x_real"][:, 0], color="tab:blue", label="x")
        ax.plot(t, log["p_ref"][:, 0], color="tab:blue", ls="--", label="x desired")
        ax.plot(t, log["x_real"][:, 2], color="tab:orange", label="z")
        ax.plot(t, log["p_ref"][:, 2], color="tab:orange", ls="--", label="z desired")
        ax.set_ylabel("position [m]")
        ax.set_title(_label(c), fontsize=10)
        ax.grid(alpha=0.3)
    # above the first panel: the traces fill the panels' width (a legend inside covers one)
    axes[0].legend(ncol=4, fontsize=8, loc="lower left", bbox_to_anchor=(0.0, 1.15), borderaxespad=0.0)
    axes[-1].set_xlabel("time [s]")
    _suptitle(fig, owned, _title(scenario, "x and z position (Fig. 7)"), y=1.04)
    return fig


def fig_total_thrust(scenario, logs, ax=None):
    """Fig. 8: total thrust sum(u) per controller."""
    fig, ax, _owned = _one_ax(ax, (7, 3.2))
    _shade(ax, scenario)
    for c, log in logs.items():
        ax.plot(log["t"], np.sum(log["u"], axis=1), color=_color(c), label=_label(c), lw=1.2)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("total thrust [N]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    ax.set_title(_title(scenario, "total control input (Fig. 8)"))
    return fig


def fig_tracking(scenario, logs, axes=None):
    """Fig. 9a: x, y, z vs time (all controllers on each axis) and the xy path; ``axes``: four
    panels (x, y, z against time, then the top view)."""
    if axes is None:
        fig, owned = Figure(figsize=(11, 6.5)), True
        gs = fig.add_gridspec(3, 2, width_ratios=(2.2, 1.2))
        first = fig.add_subplot(gs[0, 0])
        axes = [first, fig.add_subplot(gs[1, 0], sharex=first), fig.add_subplot(gs[2, 0], sharex=first),
                fig.add_subplot(gs[:, 1])]
    else:
        fig, axes, owned = _many_axes(axes, 4, None)
    for k, name in enumerate("xyz"):
        ax = axes[k]
        _shade(ax, scenario)
        ref = next(iter(logs.values()))
        ax.plot(ref["t"], ref["p_ref"][:, k], "k--", lw=1.0, label="desired", zorder=5)
        for c, log in logs.items():
            ax.plot(log["t"], log["x_real"][:, k], color=_color(c), label=_label(c), lw=1.1)
        ax.set_ylabel(f"{name} [m]")
        ax.grid(alpha=0.3)
        if k == 0:  # above the axes: a legend inside would cover the x trace
            ax.legend(ncol=4, fontsize=8, loc="lower left", bbox_to_anchor=(0.0, 1.02), borderaxespad=0.0)
    ax.set_xlabel("time [s]")
    axy = axes[3]
    ref = next(iter(logs.values()))
    axy.plot(ref["p_ref"][:, 0], ref["p_ref"][:, 1], "k--", lw=1.0, label="desired", zorder=5)
    for c, log in logs.items():
        axy.plot(log["x_real"][:, 0], log["x_real"][:, 1], color=_color(c), label=_label(c), lw=1.0)
    axy.set_xlabel("x [m]")
    axy.set_ylabel("y [m]")
    axy.set_aspect("equal", adjustable="datalim")
    axy.grid(alpha=0.3)
    axy.set_title("top view", fontsize=10)
    _suptitle(fig, owned, _title(scenario, "tracking performance (Fig. 9a)"), y=1.03)
    return fig


def fig_disturbance_estimate(scenario, logs, horizon_s: float = 10.0, axes=None):
    """Fig. 9b: NDOB force estimate vs applied force, world frame, first ``horizon_s`` seconds;
    ``axes``: three panels (f_x, f_y, f_z)."""
    have = {c: lg for c, lg in logs.items() if np.any(np.all(np.isfinite(lg["d_hat_world"][:, :3]), axis=1))}
    if not have:
        return None
    c, log = next(iter(have.items()))
    t = log["t"]
    mask = t <= t[0] + horizon_s
    fig, axes, owned = _many_axes(axes, 3, (7, 6))
    for k, (ax, name) in enumerate(zip(axes, "xyz")):
        ax.plot(t[mask], log["d_true_world"][mask, k], "k--", lw=1.2, label="applied")
        ax.plot(t[mask], log["d_hat_world"][mask, k], color=_color(c), lw=1.0, label=f"estimate ({_label(c)})")
        ax.set_ylabel(f"$f_{name}$ [N]")
        ax.grid(alpha=0.3)
    axes[0].legend(ncol=2, fontsize=8, loc="lower left", bbox_to_anchor=(0.0, 1.02), borderaxespad=0.0)
    axes[-1].set_xlabel("time [s]")
    _suptitle(fig, owned,
              _title(scenario, rf"disturbance force, world frame, $\gamma^2$ = {scenario.ndob_gamma2:g} (Fig. 9b)"),
              y=1.0)
    return fig


def _tube_halfwidth(log) -> float:
    w = float(log.get("tightening_m", 0.0) or 0.0)
    if w <= 0 and np.any(np.isfinite(log["bound_eq45"])):
        w = float(np.nanmax(log["bound_eq45"]))
    return w


def _draw_obstacles_xz(ax, obstacles, y_slice=0.0, vehicle_radius=0.0):
    """Obstacles cut by the plane y = y_slice: spheres as circles, pillars as vertical bands;
    with a vehicle radius, the obstacle grown by it (where the vehicle's centre may not go) as a
    dashed outline."""
    patches = []
    for ob in obstacles:
        cx, cy, cz = ob.center
        grown = ob.radius + vehicle_radius
        g_half = grown**2 - (cy - y_slice) ** 2
        if vehicle_radius > 0 and g_half > 0:
            if ob.kind == "sphere":
                ax.add_patch(Circle((cx, cz), np.sqrt(g_half), fill=False, ls="--", color="0.25", lw=0.8))
            else:
                for xv in (cx - np.sqrt(g_half), cx + np.sqrt(g_half)):
                    ax.axvline(xv, ls="--", color="0.25", lw=0.8)
        half = ob.radius**2 - (cy - y_slice) ** 2
        if ob.kind == "sphere":
            ax.add_patch(Circle((cx, cz), ob.radius, fill=False, ls=":", color="0.4", lw=0.8))
            if half > 0:
                patches.append(Circle((cx, cz), np.sqrt(half)))
        elif half > 0:
            ax.axvspan(cx - np.sqrt(half), cx + np.sqrt(half), color="0.35", alpha=0.6, lw=0)
        else:
            ax.axvspan(cx - ob.radius, cx + ob.radius, color="0.6", alpha=0.25, lw=0)
    if patches:
        ax.add_collection(PatchCollection(patches, facecolor="0.35", edgecolor="k", alpha=0.8, zorder=2))


def fig_xz_tube(scenario, logs, ax=None):
    """Fig. 10b: xz trajectories, obstacles at y = 0 and the tightened tube around the prediction."""
    fig, ax, _owned = _one_ax(ax, (8, 4))
    ref = next(iter(logs.values()))
    rv = float(ref.get("vehicle_radius_m", 0.0) or 0.0)
    _draw_obstacles_xz(ax, scenario.obstacles, vehicle_radius=rv)
    if rv > 0:
        ax.plot([], [], ls="--", color="0.25", lw=0.8, label=f"obstacle + vehicle radius {rv:.3f} m")
    ax.plot(ref["p_ref"][:, 0], ref["p_ref"][:, 2], "k--", lw=1.0, label="reference")
    for c, log in logs.items():
        w = _tube_halfwidth(log)
        nominal = log["x_pred"] if np.any(np.isfinite(log["x_pred"])) else log["x_nominal"]
        ok = np.all(np.isfinite(nominal[:, :3]), axis=1)
        if w > 0 and np.any(ok):
            idx = np.flatnonzero(ok)[:: max(1, ok.sum() // 300)]
            tube = [Circle((nominal[i, 0], nominal[i, 2]), w) for i in idx]
            # opaque light tint: overlapping discs then draw as one uniform band (their union)
            rgb = np.array(matplotlib.colors.to_rgb(_color(c) or "0.5"))
            tint = 0.75 + 0.25 * rgb
            ax.add_collection(PatchCollection(tube, facecolor=tint, edgecolor="none", zorder=1))
            ax.plot([], [], color=tint, lw=6, label=f"{_label(c)} tightened tube (half-width {w:.3f} m)")
        ax.plot(log["x_real"][:, 0], log["x_real"][:, 2], color=_color(c), lw=1.3, label=_label(c), zorder=3)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("z [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(alpha=0.3)
    # beside the axes: the xz paths and obstacles span the whole plot
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0)
    ax.set_title(_title(scenario, "trajectory in the xz plane (Fig. 10b)"))
    ax.text(0.01, 0.01, "dark: obstacles cut by the plane y = 0; dotted / light: full extent", fontsize=7,
            transform=ax.transAxes, color="0.3")
    return fig


def fig_bound(scenario, logs, ax=None):
    """Fig. 10c: ||x_r - x_p|| (12-D tangent norm) against the bound of eq. 45."""
    have = {c: lg for c, lg in logs.items() if np.any(np.isfinite(lg["bound_eq45"]))}
    if not have:
        return None
    fig, ax, _owned = _one_ax(ax, (7, 3.2))
    for c, log in have.items():
        err = tangent_error_norm(log["x_real"], log["x_pred"])
        ok = np.isfinite(err)  # x_pred exists once per MPC period: plot those samples only
        ax.plot(log["t"][ok], err[ok], color=_color(c), lw=1.0, label=rf"$\|x_r - x_p\|$ ({_label(c)})")
        ax.plot(log["t"], log["bound_eq45"], color=_color(c), ls="--", lw=1.2, label=f"bound of eq. 45 ({_label(c)})")
    ax.set_xlabel("time [s]")
    ax.set_ylabel(r"$\|x_r - x_p\|$ [tangent norm]")
    ax.set_yscale("log")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    ax.set_title(_title(scenario, "boundedness of the prediction error (Fig. 10c)"))
    return fig


def _sphere_mesh(center, r, n=18):
    u, v = np.meshgrid(np.linspace(0, 2 * np.pi, n), np.linspace(0, np.pi, n))
    return center[0] + r * np.cos(u) * np.sin(v), center[1] + r * np.sin(u) * np.sin(v), center[2] + r * np.cos(v)


def fig_scene_3d(scenario, logs, ax=None):
    """Fig. 1: the 3-D scene with obstacles and the controllers' trajectories (``ax``: a 3-D axes)."""
    fig, ax, _owned = _one_ax(ax, (8, 5.5), projection="3d")
    allp = np.concatenate([lg["x_real"][:, :3] for lg in logs.values()] + [next(iter(logs.values()))["p_ref"]])
    zlo, zhi = min(allp[:, 2].min(), 1.0) - 0.5, max(allp[:, 2].max(), 3.0) + 0.5
    for ob in scenario.obstacles:
        if ob.kind == "sphere":
            X, Y, Z = _sphere_mesh(ob.center, ob.radius)
        else:
            u, z = np.meshgrid(np.linspace(0, 2 * np.pi, 24), np.linspace(zlo, zhi, 2))
            X, Y, Z = ob.center[0] + ob.radius * np.cos(u), ob.center[1] + ob.radius * np.sin(u), z
        ax.plot_surface(X, Y, Z, color="0.55", alpha=0.35, linewidth=0)
    ref = next(iter(logs.values()))
    ax.plot(ref["p_ref"][:, 0], ref["p_ref"][:, 1], ref["p_ref"][:, 2], "k--", lw=1.0, label="reference")
    for c, log in logs.items():
        p = log["x_real"]
        ax.plot(p[:, 0], p[:, 1], p[:, 2], color=_color(c), lw=1.6, label=_label(c))
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.set_zlim(zlo, zhi)
    try:
        ax.set_box_aspect((np.ptp(allp[:, 0]) + 1.0, np.ptp(allp[:, 1]) + 2.0, zhi - zlo))
    except Exception:  # older matplotlib
        pass
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    ax.set_title(_title(scenario, "obstacle scene (Fig. 1)"))
    return fig


#: file stem of each figure (make_figures writes <stem>.png and <stem>.pdf)
STEMS = {fig_position_xz: "fig7_position_xz", fig_total_thrust: "fig8_total_thrust", fig_tracking: "fig9a_tracking",
         fig_disturbance_estimate: "fig9b_disturbance_estimate", fig_xz_tube: "fig10b_xz_tube",
         fig_bound: "fig10c_bound", fig_scene_3d: "fig1_scene_3d"}


def make_figures(scenario, logs: dict, out_dir, stems=None) -> list:
    """Write all applicable figures for ``logs`` (controller -> normalised log); return the paths.
    ``stems``: only the figures of these file stems (``STEMS`` values; None: all), so that
    ``runner.run_scenario`` can draw them in several worker processes at once."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for fn, stem in STEMS.items():
        if stems is not None and stem not in stems:
            continue
        if fn in (fig_xz_tube, fig_scene_3d) and not scenario.obstacles:
            continue
        fig = fn(scenario, logs)
        if fig is not None:
            paths += _save(fig, out_dir, stem)
    return paths


# ----------------------------------------------------------------------------------------------
# Campaign summary figures (dampc_drake.campaign)
# ----------------------------------------------------------------------------------------------
def _campaign_values(rows, controllers, column):
    out = []
    for c in controllers:
        v = []
        for r in rows:
            if r["controller"] == c and r["status"] == "ok" and r.get(column, "") != "":
                x = float(r[column])
                if np.isfinite(x):
                    v.append(x)
        out.append(np.array(v))
    return out


def _campaign_box(ax, data, controllers):
    pos = [k for k, d in enumerate(data) if d.size]
    if pos:
        parts = ax.violinplot([data[k] for k in pos], positions=pos, showextrema=False, widths=0.8)
        for k, body in zip(pos, parts["bodies"]):
            body.set_facecolor(_color(controllers[k]) or "tab:gray")
            body.set_alpha(0.3)
        ax.boxplot([data[k] for k in pos], positions=pos, widths=0.25, showfliers=True)
    ax.set_xticks(range(len(controllers)))
    ax.set_xticklabels([f"{_label(c)}\n(n={d.size})" for c, d in zip(controllers, data)])
    ax.grid(True, axis="y", alpha=0.3)


def fig_campaign_rmse(spec, rows, ax=None):
    """Position RMSE per sample, a violin and box per controller, the success bound dashed."""
    data = _campaign_values(rows, spec.controllers, "position_rmse_m")
    fig, ax, _owned = _one_ax(ax, (6, 4))
    _campaign_box(ax, data, spec.controllers)
    ax.axhline(spec.success_rmse_m, color="k", ls="--", lw=1, label=f"success bound {spec.success_rmse_m:g} m")
    ax.set_ylabel("position RMSE [m]")
    ax.legend(loc="best", fontsize=8)
    ax.set_title(f"{spec.name}: position RMSE per sample ({spec.base.name}, {spec.n_samples} samples)")
    return fig


def fig_campaign_clearance(spec, rows, ax=None):
    """Worst obstacle clearance per sample, a violin and box per controller."""
    data = _campaign_values(rows, spec.controllers, "min_obstacle_clearance_m")
    fig, ax, _owned = _one_ax(ax, (6, 4))
    _campaign_box(ax, data, spec.controllers)
    ax.axhline(0.0, color="k", lw=1, label="collision")
    ax.set_ylabel("worst obstacle clearance [m]")
    ax.legend(loc="best", fontsize=8)
    ax.set_title(f"{spec.name}: minimum clearance per sample")
    return fig


def fig_campaign_success(spec, rows, ax=None):
    """Success rate (no collision, RMSE within the bound) per controller."""
    ctrls = spec.controllers
    n = [sum(r["controller"] == c for r in rows) for c in ctrls]
    ok = [sum(r["controller"] == c and r["success"] == "true" for r in rows) for c in ctrls]
    failed = [sum(r["controller"] == c and r["status"] != "ok" for r in rows) for c in ctrls]
    rate = [o / k if k else 0.0 for o, k in zip(ok, n)]
    fig, ax, _owned = _one_ax(ax, (6, 4))
    bars = ax.bar(range(len(ctrls)), rate, color=[_color(c) or "tab:gray" for c in ctrls])
    for b, o, k, fl in zip(bars, ok, n, failed):
        ax.text(b.get_x() + b.get_width() / 2, b.get_height() + 0.01, f"{o}/{k}" + (f"\n({fl} failed)" if fl else ""),
                ha="center", va="bottom", fontsize=8)
    ax.set_xticks(range(len(ctrls)))
    ax.set_xticklabels([_label(c) for c in ctrls])
    ax.set_ylim(0, 1.15)
    ax.set_ylabel("success rate")
    ax.set_title(f"{spec.name}: no collision and RMSE <= {spec.success_rmse_m:g} m")
    ax.grid(True, axis="y", alpha=0.3)
    return fig


def campaign_figures(spec, rows, out_dir) -> list:
    """Summary figures of a campaign table (rows as read by ``campaign.read_table``); the paths."""
    out_dir = Path(out_dir)
    paths = _save(fig_campaign_rmse(spec, rows), out_dir, "campaign_rmse")
    if spec.base.obstacles:
        paths += _save(fig_campaign_clearance(spec, rows), out_dir, "campaign_clearance")
    paths += _save(fig_campaign_success(spec, rows), out_dir, "campaign_success")
    if getattr(spec, "noise_levels", None):
        paths += _save(fig_campaign_noise(spec, rows), out_dir, "campaign_noise")
    return paths


def fig_campaign_noise(spec, rows, ax=None):
    """Position RMSE against the sensor-noise level (``noise_levels`` campaigns): median and the
    10-90 % range per controller."""
    fig, ax, _owned = _one_ax(ax, (6, 4))
    levels = sorted(set(spec.noise_levels))
    for c in spec.controllers:
        med, lo, hi = [], [], []
        for lv in levels:
            v = np.array([float(r["position_rmse_m"]) for r in rows if r["controller"] == c and r["status"] == "ok"
                          and r.get("position_rmse_m", "") != "" and float(r["noise_scale"]) == lv])
            v = v[np.isfinite(v)]
            med.append(np.median(v) if v.size else np.nan)
            lo.append(np.percentile(v, 10) if v.size else np.nan)
            hi.append(np.percentile(v, 90) if v.size else np.nan)
        ax.plot(levels, med, "o-", color=_color(c), label=_label(c))
        ax.fill_between(levels, lo, hi, color=_color(c) or "tab:gray", alpha=0.15, lw=0)
    ax.set_xscale("log")
    ax.set_xlabel("sensor noise (x the realistic preset)")
    ax.set_ylabel("position RMSE [m] (median, 10-90 %)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    ax.set_title(f"{spec.name}: tracking against sensor noise ({spec.base.name})")
    return fig

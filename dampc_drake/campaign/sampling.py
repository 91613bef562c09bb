"""Seeded sampling of a campaign: sample i's parameters (disturbance, plant mismatch, obstacle
field along a straight-line reference) and its scenario. Determinism: ``campaign/__init__.py``."""
from __future__ import annotations

import numpy as np

from dampc_drake.scenario import Scenario


def sample_params(spec, i: int) -> dict:
    """The random parameters of sample ``i`` (ordered dict of floats; the table's columns)."""
    rng = np.random.default_rng(np.random.SeedSequence(spec.seed, spawn_key=(int(i),)))
    # Always the same draws in the same order (determinism does not depend on the spec's keys).
    u_mass = rng.uniform(-1.0, 1.0)
    u_inertia = rng.uniform(-1.0, 1.0, 3)
    u_kappa = rng.uniform(-1.0, 1.0)
    u_gain = rng.uniform(0.0, 1.0, 4)
    u_com = rng.uniform(-1.0, 1.0, 3)
    u_delay = rng.uniform(0.0, 1.0)
    u_off = rng.uniform(0.0, 1.0)
    u_amp = rng.uniform(0.0, 1.0)
    n_dir = rng.normal(size=3)
    u_omega = rng.uniform(0.0, 1.0, 3)
    u_phase = rng.uniform(0.0, 2.0 * np.pi, 6)
    out = {}
    m, nom = spec.mismatch, spec.base.vehicle
    if m:
        out["mass_kg"] = nom.mass * (1.0 + m.get("mass_rel", 0.0) * u_mass)
        # Perturb the second moments S_k = int x_k^2 dm (J_x = S_y + S_z, ...): any J_i then stays
        # within +-inertia_rel of nominal and J_i + J_j >= J_k holds (the nominal J is almost a
        # flat plate, J_x + J_y = 1.01 J_z, so independent +-20 % on J_i would be unphysical).
        J = np.diag(nom.J)
        S = 0.5 * np.array([J[1] + J[2] - J[0], J[0] + J[2] - J[1], J[0] + J[1] - J[2]])
        S = S * (1.0 + m.get("inertia_rel", 0.0) * u_inertia)
        for k, a in enumerate("xyz"):
            out[f"inertia_{a}"] = float(S.sum() - S[k])
        out["kappa_m"] = nom.kappa * (1.0 + m.get("kappa_rel", 0.0) * u_kappa)
        lo, hi = m.get("thrust_gain", (1.0, 1.0))
        for k in range(4):
            out[f"thrust_gain_{k + 1}"] = lo + (hi - lo) * u_gain[k]
        c = m.get("com_offset_max", 0.0)
        for k, a in enumerate("xyz"):
            out[f"com_offset_{a}_m"] = c * u_com[k]
        ch = m.get("input_delay_s", (0.0,))
        out["input_delay_s"] = float(ch[min(int(u_delay * len(ch)), len(ch) - 1)])
    d = spec.disturbance
    if d:
        w = spec.base.disturbance
        off = np.array(w.offset) * (d["offset_scale"][0] + (d["offset_scale"][1] - d["offset_scale"][0]) * u_off)
        amp = np.array(w.amplitude) * (d["amplitude_scale"][0]
                                       + (d["amplitude_scale"][1] - d["amplitude_scale"][0]) * u_amp)
        if d["random_direction"]:
            off[:3] = np.linalg.norm(off[:3]) * n_dir / np.linalg.norm(n_dir)
        omega = np.array(w.omega)
        if d["omega"] is not None:
            omega[:3] = d["omega"][0] + (d["omega"][1] - d["omega"][0]) * u_omega
        phase = u_phase if d["random_phase"] else np.array(w.phase)
        for name, v in (("offset", off), ("amplitude", amp), ("omega", omega), ("phase", phase)):
            for k, a in enumerate(("fx", "fy", "fz", "tx", "ty", "tz")):
                out[f"dist_{name}_{a}"] = float(v[k])
    f = spec.obstacle_field
    if f:  # drawn after everything else, so campaigns without a field keep their samples
        out.update(_field_params(spec, f, rng))
    if spec.noise_levels:
        out["noise_scale"] = spec.noise_levels[int(i) % len(spec.noise_levels)]
        out["sensor_seed"] = int(rng.integers(0, 2 ** 31 - 1))
    if not d and _gusts(spec.base.disturbance):  # drawn last: other campaigns keep their samples
        out["gust_seed"] = int(rng.integers(0, 2 ** 31 - 1))
    return {k: float(v) for k, v in out.items()}


def _gusts(profile) -> bool:
    """Whether the base disturbance has Dryden turbulence (directly or as a term of a sum)."""
    from dampc_drake.core import profiles

    return isinstance(profile, profiles.DrydenGust) or (
        isinstance(profile, profiles.SumWrench) and any(isinstance(p, profiles.DrydenGust) for p in profile.sum))


def _reseeded(profile, seed: int):
    """The base disturbance with each Dryden term's seed replaced by ``seed`` + its index in the
    sum, so that every sample of a campaign flies its own turbulence."""
    from dataclasses import replace

    from dampc_drake.core import profiles

    if isinstance(profile, profiles.DrydenGust):
        return replace(profile, seed=seed)
    return profiles.SumWrench(sum=tuple(replace(p, seed=seed + k) if isinstance(p, profiles.DrydenGust) else p
                                        for k, p in enumerate(profile.sum)))

def _field_params(spec, f: dict, rng) -> dict:
    """Obstacle columns ``obs{k}_kind`` (1 sphere, 2 pillar, 0 none), ``obs{k}_x/_y/_z/_r``, for
    k < n_spheres max + n_pillars max; an obstacle too close to p(0) is dropped (kind 0)."""
    ref = spec.base.reference
    p0, p1 = np.asarray(ref.p0, float), np.asarray(ref.p1, float)
    n_max = f["n_spheres"][1] + f["n_pillars"][1]
    ns = int(rng.integers(f["n_spheres"][0], f["n_spheres"][1] + 1))
    npil = int(rng.integers(f["n_pillars"][0], f["n_pillars"][1] + 1))
    u = rng.uniform(0.0, 1.0, (n_max, 4))  # always n_max draws: the table keeps its columns
    rv = spec.base.resolved_vehicle_radius()
    start = np.asarray(spec.base.p0, float)
    out = {}
    for k in range(n_max):
        if k < f["n_spheres"][1]:  # sphere slots first, then pillar slots
            kind = 1 if k < ns else 0
        else:
            kind = 2 if k - f["n_spheres"][1] < npil else 0
        s = f["along"][0] + (f["along"][1] - f["along"][0]) * u[k, 0]
        c = p0 + s * (p1 - p0)
        c[1] += f["lateral"] * (2.0 * u[k, 1] - 1.0)
        if kind == 1:
            c[2] += f["lateral"] * (2.0 * u[k, 2] - 1.0)
        r = f["radius"][0] + (f["radius"][1] - f["radius"][0]) * u[k, 3]
        d = start - c
        dist = np.linalg.norm(d[:2]) if kind == 2 else np.linalg.norm(d)
        if kind and dist < r + rv + f["start_clearance"]:
            kind = 0
        out.update({f"obs{k}_kind": kind, f"obs{k}_x": c[0], f"obs{k}_y": c[1], f"obs{k}_z": c[2],
                    f"obs{k}_r": r})
    return out

def sample_scenario(spec, i: int) -> Scenario:
    """Sample ``i``'s scenario: the base with its random disturbance and plant mismatch."""
    from dampc_drake.core import profiles
    from dampc_drake.mismatch import PlantMismatch

    p = sample_params(spec, i)
    changes = {"name": f"{spec.base.name}-s{i:04d}"}
    if spec.mismatch:
        mm = PlantMismatch(
            mass=p["mass_kg"], inertia=tuple(p[f"inertia_{a}"] for a in "xyz"), kappa=p["kappa_m"],
            thrust_gain=tuple(p[f"thrust_gain_{k}"] for k in range(1, 5)),
            com_offset=tuple(p[f"com_offset_{a}_m"] for a in "xyz"),
            input_delay_s=p["input_delay_s"])
        changes["plant_mismatch"] = mm
    if spec.obstacle_field:
        from dampc_drake.scenario import Obstacle

        n_max = spec.obstacle_field["n_spheres"][1] + spec.obstacle_field["n_pillars"][1]
        changes["obstacles"] = tuple(
            Obstacle("sphere" if p[f"obs{k}_kind"] == 1 else "cylinder",
                     (p[f"obs{k}_x"], p[f"obs{k}_y"], p[f"obs{k}_z"]), p[f"obs{k}_r"])
            for k in range(n_max) if p[f"obs{k}_kind"] > 0)
    if spec.noise_levels:
        changes["realism"] = spec.base.realism.model_copy(
            update={"noise_scale": p["noise_scale"], "seed": int(p["sensor_seed"])})
    if "gust_seed" in p:
        changes["disturbance"] = _reseeded(spec.base.disturbance, int(p["gust_seed"]))
    if spec.disturbance:
        ax = ("fx", "fy", "fz", "tx", "ty", "tz")
        changes["disturbance"] = profiles.SinusoidalWrench(
            **{k: tuple(p[f"dist_{k}_{a}"] for a in ax) for k in ("offset", "amplitude", "omega", "phase")})
    try:
        return spec.base.replace(**changes)
    except ValueError as exc:
        raise ValueError(f"campaign spec: sample {i} is not a valid scenario: {exc}") from None

"""Monte Carlo campaigns: N seeded samples of a scenario family, every (sample, controller) one
independent task on Dask distributed, one table of metrics, summary figures.

    dampc campaign spec.yaml [--out DIR] [--workers N] [--scheduler ADDRESS] [--serial]

Spec (YAML or JSON; unknown, mistyped, non-finite or out-of-range fields are one-line errors)::

    base: scenario2              # a built-in scenario name, or
    # scenario: {...}            #   an inline scenario (the fields of a scenario file)
    n_samples: 100
    seed: 2024
    controllers: [vanilla-mpc, l1-nmpc, da-mpc]   # default: the scenario's
    duration: 10.0               # s, optional override (disturbance intervals are clipped)
    fast: false                  # true: Scenario.fast() (MPC at 100 Hz), then the duration override
    success_rmse_m: 0.15         # "bounded error": position RMSE norm <= this [m]
    max_solver_failure_frac: 0.1 # more failed MPC solves than this fraction -> status solver_failed
    save_logs: false             # true: DIR/samples/<sample>_<controller>.npz (needs a shared filesystem)
    disturbance:                 # only for a SinusoidalWrench base disturbance; all keys optional
      offset_scale: [0.5, 1.5]   # the base offset times U(lo, hi) (one factor per sample)
      amplitude_scale: [0.5, 1.5]# the base amplitudes times U(lo, hi)
      random_direction: true     # the force offset keeps its norm, points along a uniform random unit vector
      omega: [0.5, 6.0]          # rad/s, each force component's omega ~ U(lo, hi)
      random_phase: true         # each phase ~ U(0, 2 pi)
    mismatch:                    # the plant's parameters around the nominal ones; all keys optional
      mass_rel: 0.2              # mass = m0 (1 + U(-0.2, 0.2))
      inertia_rel: 0.2           # each principal second moment S_k (1 + U(-0.2, 0.2)), independently;
                                 # J_x = S_y + S_z etc., so each J_i stays within +-20 % and physical
      kappa_rel: 0.0             # kappa (1 + U(-k, k))
      thrust_gain: [0.8, 1.0]    # each rotor's gain ~ U(lo, hi), independently
      com_offset_max: 0.01       # m, each axis of the CoM offset ~ U(-c, c)
      input_delay_s: [0.0, 0.002]# s, one of these (uniformly), multiples of plant_dt
    obstacle_field:              # random obstacles along a LinearReference base (e.g. scenario3); all keys optional
      n_spheres: [2, 4]          # number of spheres ~ uniform integer in [lo, hi]
      n_pillars: [0, 2]          # number of vertical pillars (cylinders) ~ uniform integer in [lo, hi]
      radius: [0.2, 0.5]         # m, each radius ~ U(lo, hi)
      along: [0.2, 0.8]          # each centre at the fraction U(lo, hi) of the line from p0 to p1 ...
      lateral: 0.3               # ... plus U(-l, l) [m] in y (and in z for a sphere)
      start_clearance: 0.1       # m; an obstacle closer than radius + vehicle radius + this to p(0) is dropped
    fail_samples: []             # testing aid: the tasks of these samples raise (recorded as failed)

Determinism: sample i's random numbers come from ``default_rng(SeedSequence(seed, spawn_key=(i,)))``
and are always drawn in the same order (whether or not a range is given), so the same spec gives
the same samples and the same table, bit for bit (floats are written with ``repr``), whatever the
number of workers or the order tasks finish in. Wall-clock columns (``WALL_COLUMNS``) differ.

Output in DIR (default ``campaigns/<spec stem>``): ``campaign.csv`` (one row per (sample,
controller): sample parameters, controller, status ``ok|solver_failed|failed``, error, metrics),
appended and flushed as tasks finish, rewritten sorted at the end; ``spec.json`` (the resolved
spec); ``summary.json`` / ``summary.md``; figures ``campaign_rmse``, ``campaign_clearance`` (with
obstacles), ``campaign_success`` (PNG + PDF). Re-running resumes: (sample, controller) rows already
in campaign.csv are not recomputed (a different spec in the same DIR is an error; a larger
``n_samples`` extends the campaign). Each row carries ``input_hash``, a hash of the spec (without
``n_samples``), the sample's index and parameters and the controller: a row that does not match
the spec being run refuses the resume (exit 2), even when ``spec.json`` is gone. Corrupt lines
(an interrupted write, a damaged cell) are reported by line number on stderr and redone. The
summary and figures are rewritten only once the table is complete and consistent. A task that raises is recorded with status ``failed`` and its
error; the campaign goes on.
"""
from __future__ import annotations

import csv
import hashlib
import json
import math
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dampc_drake import schema
from dampc_drake.scenario import Scenario

CSV_NAME = "campaign.csv"
KEY_COLUMNS = ("sample", "controller")
#: per row: hash of the spec (without n_samples), the sample index and its parameters and the
#: controller; resume refuses a table whose rows do not match the spec being run
HASH_COLUMN = "input_hash"
RESULT_COLUMNS = ("status", "error")
METRIC_COLUMNS = (
    "success", "position_rmse_m", "position_rmse_x_m", "position_rmse_y_m", "position_rmse_z_m",
    "min_obstacle_clearance_m", "collided", "estimate_rmse_N", "mean_total_thrust_N", "bound_max_ratio",
    "solves", "solver_failures", "solve_time_median_ms", "solve_time_max_ms", "wall_time_s", "realtime_factor",
    "fallback_fraction", "cold_restarts", "time_inside_margin_s", "vehicle_radius_m",
)
#: columns that depend on the machine's speed (excluded when comparing tables)
WALL_COLUMNS = ("solve_time_median_ms", "solve_time_max_ms", "wall_time_s", "realtime_factor")
STATUSES = ("ok", "solver_failed", "failed")
FAILED_SOLVE_CODE = 3  # core.mpc.STATUS_CODES: >= 3 is "failed" / "unsafe_state"



# ----------------------------------------------------------------------------------------------
# Spec (field types and limits: schema.CampaignDoc)
# ----------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class CampaignSpec:
    """A validated campaign spec (module docstring); build with ``from_dict`` / ``load_spec``."""

    name: str
    base: Scenario  # the scenario family's base (duration override and fast applied)
    n_samples: int
    seed: int
    controllers: tuple
    success_rmse_m: float
    max_solver_failure_frac: float
    save_logs: bool
    disturbance: dict  # normalised ranges (module docstring), {} = the base disturbance
    mismatch: dict  # normalised ranges, {} = no mismatch
    fail_samples: tuple
    raw: dict  # the resolved spec as plain data (spec.json)
    obstacle_field: dict | None = None  # normalised ranges (module docstring), None = the base's obstacles

    @classmethod
    def from_dict(cls, data, default_name: str = "campaign") -> "CampaignSpec":
        from dampc_drake import builtin_scenarios

        if not isinstance(data, dict):
            raise ValueError(f"campaign spec: must be a mapping of fields (got {type(data).__name__})")
        doc = schema.validate(schema.CampaignDoc, schema.plain(data), "campaign spec")
        if doc.base is not None:
            base = builtin_scenarios.get(doc.base)
        else:
            try:
                base = Scenario.from_dict(doc.scenario)
            except ValueError as exc:
                raise ValueError(f"campaign spec: {exc}") from None
        name = doc.name or default_name
        if doc.fast:
            base = base.fast()
        if doc.duration is not None:
            base = with_duration(base, doc.duration)
        ctrls = list(doc.controllers) if doc.controllers is not None else list(base.controllers)
        dist = cls._disturbance(doc.disturbance, base)
        mism = cls._mismatch(doc.mismatch, base)
        fails = tuple(sorted(set(doc.fail_samples)))
        field = None
        if doc.obstacle_field is not None:
            if type(base.reference).__name__ != "LinearReference":
                raise ValueError("campaign spec: obstacle_field needs a LinearReference base reference, got "
                                 f"{type(base.reference).__name__}")
            field = doc.obstacle_field.model_dump()
        raw = {"name": name, "base_scenario": base.to_dict(), "seed": doc.seed, "controllers": ctrls,
               "success_rmse_m": doc.success_rmse_m, "max_solver_failure_frac": doc.max_solver_failure_frac,
               "save_logs": doc.save_logs, "disturbance": dist,
               "mismatch": {k: list(v) if isinstance(v, tuple) else v for k, v in mism.items()},
               "fail_samples": list(fails), "n_samples": doc.n_samples}
        if field is not None:  # only when given, so that older campaigns keep their spec hash
            raw["obstacle_field"] = field
        spec = cls(name=name, base=base, n_samples=doc.n_samples, seed=doc.seed, controllers=tuple(ctrls),
                   success_rmse_m=doc.success_rmse_m, max_solver_failure_frac=doc.max_solver_failure_frac,
                   save_logs=doc.save_logs, disturbance=dist, mismatch=mism, fail_samples=fails, raw=raw,
                   obstacle_field=field)
        spec.sample_scenario(0)  # a range that makes an invalid scenario fails here, as bad input
        return spec

    @staticmethod
    def _disturbance(d, base) -> dict:
        if d is None or not d.model_fields_set:
            return {}
        if type(base.disturbance).__name__ != "SinusoidalWrench":
            raise ValueError("campaign spec: disturbance ranges need a SinusoidalWrench base disturbance, got "
                             f"{type(base.disturbance).__name__}")
        return {
            "offset_scale": list(d.offset_scale or [1.0, 1.0]),
            "amplitude_scale": list(d.amplitude_scale or [1.0, 1.0]),
            "random_direction": d.random_direction,
            "omega": None if d.omega is None else list(d.omega),
            "random_phase": d.random_phase,
        }

    @staticmethod
    def _mismatch(m, base) -> dict:
        if m is None:
            return {}
        out = {}
        for k in ("mass_rel", "inertia_rel", "kappa_rel", "com_offset_max"):
            if getattr(m, k) is not None:
                out[k] = float(getattr(m, k))
        if m.thrust_gain is not None:
            out["thrust_gain"] = tuple(m.thrust_gain)
        if m.input_delay_s is not None:
            out["input_delay_s"] = tuple(m.input_delay_s)
            for v in out["input_delay_s"]:
                ratio = v / base.plant_dt
                if abs(ratio - round(ratio)) > 1e-6:
                    raise ValueError(f"campaign spec: mismatch.input_delay_s item {v!r} must be a multiple of "
                                     f"plant_dt = {base.plant_dt!r}")
        return out

    # ------------------------------------------------------------------------------------------
    def sample_params(self, i: int) -> dict:
        """The random parameters of sample ``i`` (ordered dict of floats; the table's columns)."""
        rng = np.random.default_rng(np.random.SeedSequence(self.seed, spawn_key=(int(i),)))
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
        m, nom = self.mismatch, self.base.vehicle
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
        d = self.disturbance
        if d:
            w = self.base.disturbance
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
        f = self.obstacle_field
        if f:  # drawn after everything else, so campaigns without a field keep their samples
            out.update(self._field_params(f, rng))
        return {k: float(v) for k, v in out.items()}

    def _field_params(self, f: dict, rng) -> dict:
        """Obstacle columns ``obs{k}_kind`` (1 sphere, 2 pillar, 0 none), ``obs{k}_x/_y/_z/_r``, for
        k < n_spheres max + n_pillars max; an obstacle too close to p(0) is dropped (kind 0)."""
        ref = self.base.reference
        p0, p1 = np.asarray(ref.p0, float), np.asarray(ref.p1, float)
        n_max = f["n_spheres"][1] + f["n_pillars"][1]
        ns = int(rng.integers(f["n_spheres"][0], f["n_spheres"][1] + 1))
        npil = int(rng.integers(f["n_pillars"][0], f["n_pillars"][1] + 1))
        u = rng.uniform(0.0, 1.0, (n_max, 4))  # always n_max draws: the table keeps its columns
        rv = self.base.resolved_vehicle_radius()
        start = np.asarray(self.base.p0, float)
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

    def param_columns(self) -> tuple:
        return tuple(self.sample_params(0))

    def columns(self) -> tuple:
        return KEY_COLUMNS + self.param_columns() + (HASH_COLUMN,) + RESULT_COLUMNS + METRIC_COLUMNS

    def spec_hash(self) -> str:
        """Hash of the resolved spec without ``n_samples`` (a larger n_samples extends a campaign)."""
        mine = {k: v for k, v in self.raw.items() if k != "n_samples"}
        return hashlib.sha256(json.dumps(mine, sort_keys=True).encode()).hexdigest()[:16]

    def row_hash(self, i: int, controller: str, params: dict | None = None) -> str:
        """Hash of (spec, sample i, its parameters, controller): the ``input_hash`` column."""
        params = self.sample_params(i) if params is None else params
        text = json.dumps([self.spec_hash(), int(i), controller, {k: _cell(v) for k, v in params.items()}],
                          sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    def sample_scenario(self, i: int) -> Scenario:
        """Sample ``i``'s scenario: the base with its random disturbance and plant mismatch."""
        from dampc_drake.core import profiles
        from dampc_drake.mismatch import PlantMismatch

        p = self.sample_params(i)
        changes = {"name": f"{self.base.name}-s{i:04d}"}
        if self.mismatch:
            mm = PlantMismatch(
                mass=p["mass_kg"], inertia=tuple(p[f"inertia_{a}"] for a in "xyz"), kappa=p["kappa_m"],
                thrust_gain=tuple(p[f"thrust_gain_{k}"] for k in range(1, 5)),
                com_offset=tuple(p[f"com_offset_{a}_m"] for a in "xyz"),
                input_delay_s=p["input_delay_s"])
            changes["plant_mismatch"] = mm
        if self.obstacle_field:
            from dampc_drake.scenario import Obstacle

            n_max = self.obstacle_field["n_spheres"][1] + self.obstacle_field["n_pillars"][1]
            changes["obstacles"] = tuple(
                Obstacle("sphere" if p[f"obs{k}_kind"] == 1 else "cylinder",
                         (p[f"obs{k}_x"], p[f"obs{k}_y"], p[f"obs{k}_z"]), p[f"obs{k}_r"])
                for k in range(n_max) if p[f"obs{k}_kind"] > 0)
        if self.disturbance:
            ax = ("fx", "fy", "fz", "tx", "ty", "tz")
            changes["disturbance"] = profiles.SinusoidalWrench(
                **{k: tuple(p[f"dist_{k}_{a}"] for a in ax) for k in ("offset", "amplitude", "omega", "phase")})
        try:
            return self.base.replace(**changes)
        except ValueError as exc:
            raise ValueError(f"campaign spec: sample {i} is not a valid scenario: {exc}") from None


def with_duration(s: Scenario, duration: float) -> Scenario:
    """``s`` with another duration; disturbance intervals clipped (dropped when they start after it)."""
    return s.with_duration(duration)


def load_spec(path) -> CampaignSpec:
    """Read and validate a campaign spec file (.yaml/.yml/.json); ValueError with one line otherwise."""
    from dampc_drake.io_yaml import display_name, load_document

    path = Path(path)
    if not path.is_file():
        raise ValueError(f"campaign spec file {display_name(path)!r} does not exist")
    data = load_document(path, "campaign spec")
    try:
        return CampaignSpec.from_dict(data, default_name=path.stem)
    except ValueError as exc:
        raise ValueError(f"{display_name(path)}: {exc}") from None


# ----------------------------------------------------------------------------------------------
# One task (runs on a Dask worker, or in-process with --serial)
# ----------------------------------------------------------------------------------------------
def run_task(task: dict) -> dict:
    """Simulate one (sample, controller); never raises: failures become ``status = failed`` rows.

    ``task``: sample, controller, scenario (``Scenario.to_dict()``), fail (bool), log_path (str or
    None), max_solver_failure_frac, success_rmse_m. Returns the row's result and metric fields.
    """
    row = {"status": "failed", "error": ""}
    try:
        from dampc_drake.lifecycle import silence_mujoco_log

        silence_mujoco_log()  # no MUJOCO_LOG.TXT in the worker's working directory
        if task.get("fail"):
            raise RuntimeError(f"injected failure (fail_samples) in sample {task['sample']}")
        from dampc_drake.closed_loop import simulate
        from dampc_drake.metrics import compute_metrics, normalize_log

        scenario = Scenario.from_dict(task["scenario"])
        t0 = time.perf_counter()
        log = normalize_log(dict(simulate(scenario, task["controller"])))
        if not np.isfinite(log["wall_time_s"]):
            log["wall_time_s"] = time.perf_counter() - t0
        m = compute_metrics(scenario, log)
        codes = np.asarray(log.get("solver_status", np.zeros(0)), dtype=int)
        nfail = int(np.sum(codes >= FAILED_SOLVE_CODE))
        st = m["solve_time_ms"] or {}
        rm = m["position_rmse_m"]
        row.update({
            "position_rmse_m": rm["norm"], "position_rmse_x_m": rm["x"], "position_rmse_y_m": rm["y"],
            "position_rmse_z_m": rm["z"], "min_obstacle_clearance_m": m["min_obstacle_clearance_m"],
            "collided": m["collided"], "estimate_rmse_N": m["estimate_rmse_N"],
            "mean_total_thrust_N": m["mean_total_thrust_N"], "bound_max_ratio": m["bound_max_ratio"],
            "solves": int(codes.size), "solver_failures": nfail, "solve_time_median_ms": st.get("median"),
            "solve_time_max_ms": st.get("max"), "wall_time_s": m["wall_time_s"],
            "realtime_factor": m["realtime_factor"], "fallback_fraction": m.get("fallback_fraction"),
            "cold_restarts": m.get("cold_restarts"), "time_inside_margin_s": m.get("time_inside_margin_s"),
            "vehicle_radius_m": m.get("vehicle_radius_m"),
        })
        if codes.size and nfail / codes.size > task["max_solver_failure_frac"]:
            row["status"] = "solver_failed"
            row["error"] = f"MPC solve failed in {nfail} of {codes.size} solves"
        else:
            row["status"] = "ok"
        if task.get("log_path"):
            path = Path(task["log_path"])
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_name(path.name + ".tmp.npz")
            np.savez_compressed(tmp, **log, controller=task["controller"], scenario_json=json.dumps(task["scenario"]))
            os.replace(tmp, path)
    except (Exception, SystemExit) as exc:  # recorded, the campaign goes on (SystemExit: Drake internals)
        text = str(exc).strip().splitlines()
        row["status"] = "failed"
        row["error"] = f"{type(exc).__name__}: {text[0] if text else ''}".strip()
    row["success"] = bool(row["status"] == "ok" and not row.get("collided", False)
                          and row.get("position_rmse_m") is not None
                          and row["position_rmse_m"] <= task["success_rmse_m"])
    return row


# ----------------------------------------------------------------------------------------------
# Table
# ----------------------------------------------------------------------------------------------
def _cell(v) -> str:
    if v is None:
        return ""
    if isinstance(v, (bool, np.bool_)):
        return "true" if v else "false"
    if isinstance(v, (float, np.floating)):
        return repr(float(v)) if math.isfinite(v) else ""
    return str(v)


def read_table(path) -> list:
    """Rows (dicts of strings) of a campaign.csv; incomplete or corrupt lines are dropped
    (``check_table`` reports them by line number)."""
    return check_table(path)[0]


def check_table(path, spec: "CampaignSpec | None" = None) -> tuple:
    """(rows, problems) of a campaign.csv: ``problems`` lists ``"line N: reason"`` for each line
    dropped (wrong cell count, bad sample / controller / status / number). With ``spec``, a row
    whose ``input_hash`` differs from the spec's raises ValueError (the table is another campaign's).
    """
    path = Path(path)
    if not path.exists():
        return [], []
    with path.open(newline="", errors="replace") as f:
        reader = csv.reader(f)
        try:
            header = next(reader)
        except (StopIteration, csv.Error):
            return [], []
        rows, problems = [], []
        while True:
            try:
                r = next(reader)
            except StopIteration:
                break
            except csv.Error as exc:
                problems.append(f"line {reader.line_num}: {exc}")
                continue
            line = reader.line_num
            if len(r) != len(header):
                problems.append(f"line {line}: {len(r)} cells, expected {len(header)}")
                continue
            row = dict(zip(header, r))
            why = _row_problem(row, spec)
            if why:
                problems.append(f"line {line}: {why}")
                continue
            if spec is not None and HASH_COLUMN in row:
                i, c = int(row["sample"]), row["controller"]
                if i < spec.n_samples and row[HASH_COLUMN] != spec.row_hash(i, c):
                    raise ValueError(f"{path.name} line {line} was made by a different spec, seed or sample "
                                     f"(input_hash differs); use another --out to start a new campaign")
            rows.append(row)
    return rows, problems


def _row_problem(row: dict, spec) -> str:
    if not row.get("sample", "").isdigit():
        return f"bad sample {schema.short_repr(row.get('sample'))}"
    if row.get("status") not in STATUSES:
        return f"bad status {schema.short_repr(row.get('status'))}"
    if spec is not None and row.get("controller") not in spec.controllers:
        return f"bad controller {schema.short_repr(row.get('controller'))}"
    for k in ("position_rmse_m", "min_obstacle_clearance_m", "wall_time_s"):
        v = row.get(k, "")
        if v != "":
            try:
                float(v)
            except ValueError:
                return f"bad number in {k} ({schema.short_repr(v)})"
    if row.get("success") not in ("true", "false") or row.get("collided", "") not in ("true", "false", ""):
        return "bad success / collided flag"
    return ""


def _write_table(path: Path, columns, rows) -> None:
    tmp = path.with_name(path.name + ".tmp")
    with tmp.open("w", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(columns)
        for r in rows:
            w.writerow([r.get(c, "") for c in columns])
    os.replace(tmp, path)


def _float(s):
    try:
        return float(s) if s != "" else float("nan")
    except (TypeError, ValueError):
        return float("nan")


def summarize(spec: CampaignSpec, rows) -> dict:
    """Per controller: counts, success rate, RMSE and clearance statistics (from table rows)."""
    out = {}
    for c in spec.controllers:
        rs = [r for r in rows if r["controller"] == c]
        ok = [r for r in rs if r["status"] == "ok"]
        rmse = np.array([_float(r["position_rmse_m"]) for r in ok])
        clear = np.array([_float(r["min_obstacle_clearance_m"]) for r in ok])
        clear = clear[np.isfinite(clear)]
        wall = np.array([_float(r["wall_time_s"]) for r in ok])

        def stat(a, fn):
            a = a[np.isfinite(a)]
            return float(fn(a)) if a.size else None

        out[c] = {
            "tasks": len(rs), "ok": len(ok), "solver_failed": sum(r["status"] == "solver_failed" for r in rs),
            "failed": sum(r["status"] == "failed" for r in rs),
            "collided": sum(r["collided"] == "true" for r in rs),
            "success": sum(r["success"] == "true" for r in rs),
            "success_rate": (sum(r["success"] == "true" for r in rs) / len(rs)) if rs else None,
            "rmse_median_m": stat(rmse, np.median), "rmse_p90_m": stat(rmse, lambda a: np.percentile(a, 90)),
            "rmse_max_m": stat(rmse, np.max), "clearance_min_m": stat(clear, np.min),
            "clearance_median_m": stat(clear, np.median), "wall_time_median_s": stat(wall, np.median),
        }
    return out


def summary_markdown(spec: CampaignSpec, summary: dict, wall_s: float | None) -> str:
    b = spec.base
    lines = [f"# campaign {spec.name}", "",
             f"- base scenario {b.name}{' (fast)' if b.is_fast else ''}, {b.duration:g} s, MPC {b.mpc_rate_hz:g} Hz, "
             f"plant {b.plant}; {spec.n_samples} samples, seed {spec.seed}",
             f"- success = status ok, no collision, position RMSE <= {spec.success_rmse_m:g} m",
             f"- mismatch ranges: {json.dumps(spec.raw['mismatch'])}",
             f"- disturbance ranges: {json.dumps(spec.disturbance)}"]
    if wall_s is not None:
        lines.append(f"- wall time of this invocation: {wall_s:.1f} s")
    lines += ["", "| controller | tasks | ok | failed | solver_failed | collided | success rate | RMSE median [m] "
              "| RMSE p90 [m] | min clearance [m] |", "|---|" + "---|" * 9]

    def f(v, spec_=".4f"):
        return "–" if v is None else format(v, spec_)

    for c, s in summary.items():
        lines.append(f"| {c} | {s['tasks']} | {s['ok']} | {s['failed']} | {s['solver_failed']} | {s['collided']} | "
                     f"{f(s['success_rate'], '.1%')} | {f(s['rmse_median_m'])} | {f(s['rmse_p90_m'])} | "
                     f"{f(s['clearance_min_m'])} |")
    return "\n".join(lines) + "\n"


# ----------------------------------------------------------------------------------------------
# Campaign
# ----------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class CampaignResult:
    out_dir: Path
    table: Path
    rows: list  # final rows (dicts of strings), sorted by (sample, controller order)
    executed: int  # tasks computed by this invocation
    skipped: int  # tasks found already done in campaign.csv
    summary: dict
    files: tuple
    wall_s: float


class _Bar:
    def __init__(self, total_samples, enabled, stream=None):
        self.total, self.enabled, self.stream = total_samples, enabled, stream or sys.stderr
        self.t0 = time.perf_counter()

    def show(self, samples_done, tasks_done, tasks_total, failed, final=False):
        if not self.enabled:
            return
        width = 30
        frac = samples_done / self.total if self.total else 1.0
        bar = "#" * int(round(width * frac)) + "." * (width - int(round(width * frac)))
        self.stream.write(f"\r[campaign] [{bar}] {samples_done}/{self.total} samples  tasks {tasks_done}/{tasks_total}"
                          f"  failed {failed}  {time.perf_counter() - self.t0:7.1f} s")
        if final:
            self.stream.write("\n")
        self.stream.flush()


def _check_out_dir(spec: CampaignSpec, out: Path) -> None:
    from dampc_drake.runner import prepare_out_dir

    prepare_out_dir(out)
    saved = out / "spec.json"
    mine = {k: v for k, v in spec.raw.items() if k != "n_samples"}
    if saved.exists():
        try:
            theirs = json.loads(saved.read_text())
            theirs = {k: v for k, v in theirs.items() if k != "n_samples"} if isinstance(theirs, dict) else None
        except (OSError, ValueError):
            theirs = None
        if theirs is not None and json.loads(json.dumps(mine)) != theirs:
            diff = sorted(k for k in set(mine) | set(theirs) if json.loads(json.dumps(mine.get(k))) != theirs.get(k))
            raise ValueError(f"{out} holds a campaign with a different spec (field {diff[0]!r} differs); "
                             "use another --out to start a new one")


def run_campaign(spec: CampaignSpec, out_dir, workers: int | None = None, scheduler: str | None = None,
                 serial: bool = False, progress: bool = True, max_tasks: int | None = None,
                 figures: bool = True) -> CampaignResult:
    """Run (or resume) ``spec`` into ``out_dir``; see the module docstring.

    ``workers``: LocalCluster process workers (default ``os.cpu_count()``, one thread each);
    ``scheduler``: address of a running Dask scheduler (used unchanged; its workers must have
    ``dampc_drake`` installed); ``serial``: no Dask, tasks in this process, in order;
    ``max_tasks``: stop after submitting this many new tasks (an interrupted campaign, for tests).
    """
    wall0 = time.perf_counter()
    out = Path(out_dir)
    _check_out_dir(spec, out)
    table = out / CSV_NAME
    columns = spec.columns()
    if table.exists():
        with table.open(newline="", errors="replace") as fh:
            header = next(csv.reader(fh), None)
        if header is not None and header != list(columns):
            raise ValueError(f"{table.name} in {out} has other columns than this spec's (another campaign); "
                             "use another --out")
    existing, problems = check_table(table, spec)  # ValueError (bad input) before anything is written
    for problem in problems:
        print(f"dampc: warning: {table.name} {problem}; the row is redone", file=sys.stderr)
    (out / "spec.json").write_text(json.dumps(spec.raw, indent=2) + "\n")
    done = {}
    for r in existing:
        done.setdefault((int(r["sample"]), r["controller"]), r)
    _write_table(table, columns, list(done.values()))  # drops partial / corrupt lines before appending
    todo = [(i, c) for i in range(spec.n_samples) for c in spec.controllers if (i, c) not in done]
    skipped = spec.n_samples * len(spec.controllers) - len(todo)
    if max_tasks is not None:
        todo = todo[:max(0, int(max_tasks))]
    params = {i: spec.sample_params(i) for i in sorted({i for i, _ in todo})}
    scen = {i: spec.sample_scenario(i).to_dict() for i in params}

    def task(i, c):
        return {"sample": i, "controller": c, "scenario": scen[i], "fail": i in spec.fail_samples,
                "log_path": str((out / "samples" / f"{i:05d}_{c}.npz").resolve()) if spec.save_logs else None,
                "max_solver_failure_frac": spec.max_solver_failure_frac, "success_rmse_m": spec.success_rmse_m}

    rows = dict(done)
    per_sample = {}
    for (i, c) in rows:
        per_sample[i] = per_sample.get(i, 0) + 1
    n_ctrl = len(spec.controllers)
    bar = _Bar(spec.n_samples, progress)
    counts = {"tasks": 0, "failed": sum(r["status"] == "failed" for r in existing)}

    f = table.open("a", newline="")
    writer = csv.writer(f, lineterminator="\n")

    def record(i, c, result):
        row = {"sample": str(i), "controller": c, **{k: _cell(v) for k, v in params[i].items()},
               HASH_COLUMN: spec.row_hash(i, c, params[i]),
               **{k: _cell(result.get(k)) for k in RESULT_COLUMNS + METRIC_COLUMNS}}
        writer.writerow([row.get(k, "") for k in columns])
        f.flush()
        os.fsync(f.fileno())
        rows[(i, c)] = row
        per_sample[i] = per_sample.get(i, 0) + 1
        counts["tasks"] += 1
        counts["failed"] += row["status"] == "failed"
        bar.show(sum(1 for v in per_sample.values() if v >= n_ctrl), skipped + counts["tasks"],
                 spec.n_samples * n_ctrl, counts["failed"])

    try:
        bar.show(sum(1 for v in per_sample.values() if v >= n_ctrl), skipped, spec.n_samples * n_ctrl,
                 counts["failed"])
        if todo and serial:
            for i, c in todo:
                record(i, c, run_task(task(i, c)))
        elif todo:
            _run_dask(todo, task, record, workers, scheduler)
    finally:
        f.close()
        bar.show(sum(1 for v in per_sample.values() if v >= n_ctrl), skipped + counts["tasks"],
                 spec.n_samples * n_ctrl, counts["failed"], final=True)
    order = {c: k for k, c in enumerate(spec.controllers)}
    final = sorted((r for (i, c), r in rows.items() if i < spec.n_samples and c in order),
                   key=lambda r: (int(r["sample"]), order[r["controller"]]))
    _write_table(table, columns, final)
    summary = summarize(spec, final)
    wall = time.perf_counter() - wall0
    files = [table, out / "spec.json", out / "summary.json", out / "summary.md"]
    (out / "summary.json").write_text(json.dumps({"spec": spec.raw, "controllers": summary,
                                                  "executed_tasks": counts["tasks"], "skipped_tasks": skipped},
                                                 indent=2) + "\n")
    (out / "summary.md").write_text(summary_markdown(spec, summary, wall))
    if figures and final:
        from dampc_drake.plotting import campaign_figures

        files += campaign_figures(spec, final, out)
    return CampaignResult(out_dir=out, table=table, rows=final, executed=counts["tasks"], skipped=skipped,
                          summary=summary, files=tuple(files), wall_s=wall)


def _run_dask(todo, task, record, workers, scheduler) -> None:
    import logging

    from dask.distributed import Client, LocalCluster, as_completed

    cluster = None
    if scheduler:
        client = Client(scheduler)
    else:
        n = int(workers or os.cpu_count() or 1)
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None,
                               silence_logs=logging.ERROR)
        client = Client(cluster)
    try:
        futures = {}
        for i, c in todo:
            fut = client.submit(run_task, task(i, c), pure=False, key=f"dampc-task-{i}-{c}-{os.urandom(4).hex()}")
            futures[fut] = (i, c)
        for fut in as_completed(futures):
            i, c = futures[fut]
            try:
                result = fut.result()
            except Exception as exc:  # a worker died (KilledWorker), a cancelled task, ...
                text = str(exc).strip().splitlines()
                result = {"status": "failed", "error": f"{type(exc).__name__}: {text[0] if text else ''}",
                          "success": False}
            record(i, c, result)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def compare_tables(a, b, ignore=WALL_COLUMNS) -> list:
    """Differences [(row index, column, a value, b value)] between two campaign tables (row dicts)."""
    diffs = []
    if len(a) != len(b):
        return [(-1, "rows", len(a), len(b))]
    for k, (ra, rb) in enumerate(zip(a, b)):
        for col in ra:
            if col not in ignore and ra.get(col) != rb.get(col):
                diffs.append((k, col, ra.get(col), rb.get(col)))
    return diffs


"""Campaign spec: ``CampaignSpec`` (fields and limits: ``schema.CampaignDoc``), ``load_spec``."""
from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path

from dampc_drake import schema
from dampc_drake.scenario import Scenario

from .table import HASH_COLUMN, KEY_COLUMNS, METRIC_COLUMNS, RESULT_COLUMNS, _cell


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
    noise_levels: tuple | None = None  # realistic loop: sample i flies noise_levels[i % len] (module docstring)

    @classmethod
    def from_dict(cls, data, default_name: str = "campaign", base_dir=None) -> "CampaignSpec":
        from dampc_drake import builtin_scenarios

        if not isinstance(data, dict):
            raise ValueError(f"campaign spec: must be a mapping of fields (got {type(data).__name__})")
        doc = schema.validate(schema.CampaignDoc, schema.plain(data), "campaign spec")
        if doc.base is not None:
            base = builtin_scenarios.get(doc.base)
        else:
            try:
                base = Scenario.from_dict(doc.scenario, base_dir=base_dir)  # waypoint files: beside the spec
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
        levels = None
        if doc.noise_levels is not None:
            levels = tuple(float(v) for v in doc.noise_levels)
            if base.realism is None:
                from dampc_drake.realism import REALISTIC

                base = base.replace(realism=REALISTIC)
                raw["base_scenario"] = base.to_dict()
            raw["noise_levels"] = list(levels)
        spec = cls(name=name, base=base, n_samples=doc.n_samples, seed=doc.seed, controllers=tuple(ctrls),
                   success_rmse_m=doc.success_rmse_m, max_solver_failure_frac=doc.max_solver_failure_frac,
                   save_logs=doc.save_logs, disturbance=dist, mismatch=mism, fail_samples=fails, raw=raw,
                   obstacle_field=field, noise_levels=levels)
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
        """The random parameters of sample ``i`` (``campaign/sampling.py``)."""
        from .sampling import sample_params

        return sample_params(self, i)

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
        """Sample ``i``'s scenario (``campaign/sampling.py``)."""
        from .sampling import sample_scenario

        return sample_scenario(self, i)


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
        return CampaignSpec.from_dict(data, default_name=path.stem, base_dir=path.parent)
    except ValueError as exc:
        raise ValueError(f"{display_name(path)}: {exc}") from None


# ----------------------------------------------------------------------------------------------
# One task (runs on a Dask worker, or in-process with --serial)
# ----------------------------------------------------------------------------------------------

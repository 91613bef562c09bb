"""Monte Carlo campaigns (package: ``spec``, ``sampling``, ``execution`` (Dask), ``table`` (journal,
resume, integrity), ``summary``; figures in ``dampc_drake/plotting.py``): N seeded samples of a scenario family, every (sample, controller) one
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
    noise_levels: [0.3, 1.0, 3.0]  # realistic loop: sample i flies noise_levels[i % 3] x the sensor noise of
                                 # the base's realism block (the --realistic preset if it has none), with
                                 # its own sensor seed (columns noise_scale, sensor_seed)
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
from .execution import CampaignResult, run_campaign, run_task
from .sampling import sample_params, sample_scenario
from .spec import CampaignSpec, load_spec, with_duration
from .summary import summarize, summary_markdown
from .table import (CSV_NAME, FAILED_SOLVE_CODE, HASH_COLUMN, KEY_COLUMNS, METRIC_COLUMNS, RESULT_COLUMNS,
                    STATUSES, WALL_COLUMNS, check_table, compare_tables, read_table)

__all__ = ["CampaignResult", "CampaignSpec", "check_table", "compare_tables", "load_spec", "read_table",
           "run_campaign", "run_task", "sample_params", "sample_scenario", "summarize", "summary_markdown",
           "with_duration", "CSV_NAME", "FAILED_SOLVE_CODE", "HASH_COLUMN", "KEY_COLUMNS", "METRIC_COLUMNS",
           "RESULT_COLUMNS", "STATUSES", "WALL_COLUMNS"]

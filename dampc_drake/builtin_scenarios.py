"""The paper's four scenarios (Sec. V-B, V-C) as ``Scenario`` data.

They live inside the package so that an installed ``dampc`` finds them; ``scenarios/scenarioN.py``
in the repository are thin runnable scripts that import them from here.

Obstacle layouts (not given numerically in the paper; chosen so that the straight reference
line (0, 0, 2) -> (5, 0, 2) itself collides). The disturbance of scenarios 3 and 4,
sin(pi t / 7) [0.5, 0.5, -0.5, ...], pushes the vehicle towards world +y and -z while
t < 7 s (x < 3.5 m along the reference), so obstacles that the path must pass *over*
(centre below the line) or on their -y side (centre at +y) are the ones the disturbance pushes
the quadrotor into.

Scenario 3 (Fig. 10), two spheres in the xz plane (y = 0), drawn as circles in Fig. 10b:
    A: sphere, centre (1.5, 0, 1.8), radius 0.4 -- the line runs 0.2 m above its centre, so
       the way round is over the top, where the -z force pushes the vehicle down into it;
    B: sphere, centre (3.2, 0, 2.2), radius 0.4 -- the line runs 0.2 m below its centre.
Scenario 4 (Fig. 1), twelve obstacles: six vertical pillars (cylinders, infinite height) and
six spheres between x = 0.9 and 4.4 m; the line collides with five of them (pillars 1, 3, 5,
spheres 3, 5). A voxel search (tests/test_scenarios.py) confirms a collision-free
corridor from start to goal whose clearance is at least 0.45 m everywhere, so a 0.3 m tube fits.
"""
from __future__ import annotations

import math

from dampc_drake.core import profiles
from dampc_drake.scenario import CONTROLLERS, Obstacle, Scenario

_SCENARIO3_DISTURBANCE = profiles.SinusoidalWrench(
    offset=(0.0,) * 6,
    amplitude=(0.5, 0.5, -0.5, 0.1, 0.1, 0.1),
    omega=(math.pi / 7.0,) * 6,
    phase=(0.0,) * 6,
)
_LINE = profiles.LinearReference(p0=(0.0, 0.0, 2.0), p1=(5.0, 0.0, 2.0), duration=10.0)

SCENARIO1 = Scenario(
    name="scenario1",
    description=(
        "Regulation under a constant disturbance (paper Fig. 6-8): from p(0) = (1, 0, 1) to "
        "p_des = (0, 0, 0.5), p_des = (1, 0, 1) from t = 4 s; 3 N along world -z for t < 4 s, "
        "3 N along world +x for 4 <= t <= 8 s."
    ),
    duration=8.0,
    p0=(1.0, 0.0, 1.0),
    reference=profiles.PiecewiseConstantReference(
        times=(0.0, 4.0), positions=((0.0, 0.0, 0.5), (1.0, 0.0, 1.0))
    ),
    disturbance=profiles.PiecewiseConstantWrench(
        times=(0.0, 4.0),
        wrenches=((0.0, 0.0, -3.0, 0.0, 0.0, 0.0), (3.0, 0.0, 0.0, 0.0, 0.0, 0.0)),
    ),
    obstacles=(),
    controllers=CONTROLLERS,
    disturbance_intervals=((0.0, 4.0, "3 N along -z"), (4.0, 8.0, "3 N along +x")),
)

SCENARIO2 = Scenario(
    name="scenario2",
    description=(
        "Circle tracking under a sinusoidal disturbance (paper Fig. 9): horizontal circle of "
        "radius 1 m at z = 1 m centred at the origin, starting at (1, 0, 1), counter-clockwise "
        "seen from above, period 10 s (two turns in 20 s); d(t) = [1.2 + 0.15 sin(0.4 pi t), "
        "0.5 + 0.2 sin(2 pi t), 2 + 0.4 sin(pi t), 0, 0, 0] (world force, N)."
    ),
    duration=20.0,
    p0=(1.0, 0.0, 1.0),
    reference=profiles.CircleReference(center=(0.0, 0.0), radius=1.0, period=10.0, z=1.0, ccw=True),
    disturbance=profiles.SinusoidalWrench(
        offset=(1.2, 0.5, 2.0, 0.0, 0.0, 0.0),
        amplitude=(0.15, 0.2, 0.4, 0.0, 0.0, 0.0),
        omega=(0.4 * math.pi, 2.0 * math.pi, math.pi, 0.0, 0.0, 0.0),
        phase=(0.0,) * 6,
    ),
    obstacles=(),
    controllers=CONTROLLERS,
    disturbance_intervals=((0.0, 20.0, "sinusoidal force"),),
)

SCENARIO3 = Scenario(
    name="scenario3",
    description=(
        "Obstacle avoidance (paper Fig. 10): straight-line reference (0, 0, 2) -> (5, 0, 2) over "
        "10 s through two spheres, d(t) = sin(pi t / 7) [0.5, 0.5, -0.5, 0.1, 0.1, 0.1] (world "
        "force N, torque N m); DA-MPC tightens the obstacle constraints by the bound of eq. 45."
    ),
    duration=10.0,
    p0=(0.0, 0.0, 2.0),
    reference=_LINE,
    disturbance=_SCENARIO3_DISTURBANCE,
    obstacles=(
        Obstacle("sphere", (1.5, 0.0, 1.8), 0.4),
        Obstacle("sphere", (3.2, 0.0, 2.2), 0.4),
    ),
    controllers=("vanilla-mpc", "da-mpc"),
    disturbance_intervals=((0.0, 10.0, "sinusoidal wrench"),),
)

_C, _S = "cylinder", "sphere"
SCENARIO4 = Scenario(
    name="scenario4",
    description=(
        "Cluttered obstacles (paper Fig. 1): as scenario 3 with six vertical pillars and six "
        "spheres around the reference line, five of which the line itself hits."
    ),
    duration=10.0,
    p0=(0.0, 0.0, 2.0),
    reference=_LINE,
    disturbance=_SCENARIO3_DISTURBANCE,
    obstacles=(
        Obstacle(_C, (0.9, 0.2, 0.0), 0.35),
        Obstacle(_C, (1.0, -1.2, 0.0), 0.35),
        Obstacle(_C, (2.2, -0.2, 0.0), 0.35),
        Obstacle(_C, (2.3, 1.1, 0.0), 0.35),
        Obstacle(_C, (3.6, 0.2, 0.0), 0.35),
        Obstacle(_C, (3.5, -1.1, 0.0), 0.35),
        Obstacle(_S, (1.6, 0.7, 2.0), 0.35),
        Obstacle(_S, (1.7, -0.5, 1.3), 0.4),
        Obstacle(_S, (2.9, 0.0, 2.3), 0.4),
        Obstacle(_S, (3.0, 0.6, 1.5), 0.4),
        Obstacle(_S, (4.2, -0.3, 2.1), 0.4),
        Obstacle(_S, (4.4, 0.8, 2.5), 0.35),
    ),
    controllers=("vanilla-mpc", "da-mpc"),
    disturbance_intervals=((0.0, 10.0, "sinusoidal wrench"),),
)

BUILTIN = {s.name: s for s in (SCENARIO1, SCENARIO2, SCENARIO3, SCENARIO4)}


def names() -> tuple:
    return tuple(BUILTIN)


def get(name: str) -> Scenario:
    """The built-in scenario called ``name``; ValueError listing the known names otherwise."""
    from dampc_drake.robots.scenarios import ROBOT_SCENARIOS  # generic robots (not in "all")

    try:
        return BUILTIN[name] if name in BUILTIN else ROBOT_SCENARIOS[name]
    except KeyError:
        raise ValueError(f"unknown scenario {name!r} (known: {', '.join(BUILTIN)}, all, "
                         f"{', '.join(ROBOT_SCENARIOS)})") from None

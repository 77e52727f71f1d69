"""Planners by name: `make_planner("ctppa", profile)`.

`ctppa` is the paper's ACS-CTPPA, implemented faithfully; `lgvf` and `mpc` are the
comparison planners; further names are measured variants of our own. `side-vf`, the
default of `fly`, is the one that keeps a chosen viewing side (planner.side): its
`side` parameter; `planner_has_side` says which planners take one.
"""

from __future__ import annotations

import importlib

from planner.api import Planner
from planner.errors import BadInputError
from planner.models import VehicleProfile

#: name -> "module:Class"
PLANNERS: dict[str, str] = {
    "ctppa": "planner.ctppa:CtppaPlanner",
    "ctppa-plus": "planner.ctppa:CtppaPlusPlanner",
    "lgvf": "planner.lgvf:LgvfPlanner",
    "mpc": "planner.mpc:MpcPlanner",
    "acs-vf": "planner.acs_vf:AcsVfPlanner",
    "side-vf": "planner.side_vf:SideVfPlanner",
}


#: Planners that take a viewing side (`side=` of planner.side); the others keep whatever
#: side their own method gives (ctppa's circles beside the target, lgvf's orbit).
SIDE_PLANNERS: frozenset[str] = frozenset({"side-vf"})

#: The planner `fly` and `simulate` fly by default: acs-vf, which holds the band in every
#: flight measured (and orbits the target). side-vf keeps a viewing side in every pure
#: simulation of the standard suite (seeds 0-2) and, since its band barrier, held the
#: band in the loaded test suite's flights too, but it leaves the band when a fast
#: target (a cyclist, a runner) speeds up from rest (0.926-1.000 in band over 10 seeds,
#: where acs-vf holds 1.000), and in wind a fixed wing's view widens: it is the default
#: as soon as a side is asked for (`side_default`), not before (README, "Why acs-vf is
#: still fly's default").
DEFAULT_PLANNER = "acs-vf"

#: The planner flown when a viewing side is asked for and no planner is named.
SIDE_PLANNER = "side-vf"


def side_default(side: str) -> str:
    """The planner to fly for viewing side `side` when none is named: SIDE_PLANNER for
    a side other than auto, else DEFAULT_PLANNER (BadInputError for a side not
    understood)."""
    from planner.side import AUTO, parse_side
    return DEFAULT_PLANNER if parse_side(side).kind == AUTO else SIDE_PLANNER


def planner_names() -> tuple[str, ...]:
    return tuple(PLANNERS)


def planner_has_side(name: str) -> bool:
    """Whether planner `name` takes a viewing side."""
    return name in SIDE_PLANNERS


def side_params(name: str, side: str, params: dict | None = None) -> dict:
    """The planner parameters of `name` with the viewing side `side` (planner.side text):
    `params` plus side=... for a planner that takes one. `auto` is every planner's own
    behaviour, so a planner without a side accepts it (and nothing else: BadInputError);
    a side given both here and in `params` must agree."""
    from planner.side import parse_side
    out = dict(params or {})
    spec = parse_side(side)
    if not planner_has_side(name):
        if spec.kind != "auto":
            raise BadInputError(
                f"planner {name} cannot keep a viewing side ({side!r}); use "
                f"{', '.join(sorted(SIDE_PLANNERS))}, or side auto")
        return out
    if "side" in out and parse_side(str(out["side"])) != spec and spec.kind != "auto":
        raise BadInputError(f"planner {name}: side {side!r} and planner.params.side "
                            f"{out['side']!r} disagree")
    if spec.kind != "auto" or "side" not in out:
        out["side"] = spec.text
    return out


def make_planner(name: str, profile: VehicleProfile, **params: object) -> Planner:
    """A new planner `name` for `profile`; `params` override its defaults."""
    try:
        target = PLANNERS[name]
    except KeyError:
        raise BadInputError(
            f"unknown planner {name!r}; choose one of: {', '.join(PLANNERS)}") from None
    modname, clsname = target.split(":")
    cls = getattr(importlib.import_module(modname), clsname)
    try:
        return cls(profile, **params)
    except TypeError as exc:
        raise BadInputError(f"planner {name}: {exc}") from None

"""Planners by name: `make_planner("ctppa", profile)`.

`ctppa` is the paper's ACS-CTPPA, implemented faithfully; `lgvf` and `mpc` are the
comparison planners; further names are measured variants of our own. `side-vf`, the
default of `fly` and `simulate`, keeps a chosen viewing side (planner.side): its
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

#: The planner `fly` and `simulate` fly by default: side-vf, which keeps the band and one
#: viewing side (issue 12). It held the band and the side in every pure simulation of the
#: standard suite (seeds 0-2, both profiles) and follows a cyclist and a runner (issue 15:
#: 0.9963-1.000 in band over seeds 0-39, since its chase leads the estimate). acs-vf, the
#: default before it, orbits the target (its view sweeps 360°) and stays for those who want
#: that (`--planner acs-vf`, or `--side around` with side-vf).
DEFAULT_PLANNER = "side-vf"

#: The planner that keeps a viewing side (the default itself).
SIDE_PLANNER = "side-vf"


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

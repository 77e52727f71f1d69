"""The seeded fault-injection campaign (issue 7): real flights through the real MAVSDK 4
and UDP to the simulated PX4-like vehicle, one process per flight, two at a time.

Every injection must be safe by the kind's own judgement and the common checks
(`t3p_mission.qa.faults.classify`): the vehicle ends in one of the kind's safe modes (or
still tracking, back in band), offboard is never resumed, the vehicle is never left in
OFFBOARD with the app hands off, no exception escaped, the recording reads back whole with
the fault's event, and the time from the fault to the safe state is under the kind's
bound (`t3p_mission.qa.faults.kinds`: 1.0 s for the position-loss failsafe, 2.0 s for the
app's watchdog and MAVSDK's re-sending, 2.5 s for the vehicle's 1 s offboard-loss
failsafe, 10 s from a timed-out arm to the disarm, 10 s from the end of a camera or
detector fault back to tracking in band; each
several times what the mechanism needs, for a loaded 2-core machine).

CI flies once each kind that no other test flies for real (`CI_KINDS`: the test suite
must stay under 15 minutes on 2 cores), and four fixed-wing kinds (`FW_CI_KINDS`); `--runslow` flies every kind once, twice and 6
times with another seed. The pilot takeover and
the GPS loss come either while tracking or in the climb (the takeoff), as the vehicle
passes a seeded height; the climb cases are also held by the mission's own tests
(tests/t3p_mission/test_mission_logic.py), the real flights of both phases with
--runslow.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from t3p_mission.qa.faults.campaign import injection_rows, run_campaign, summarize, summary_rows, text_table
from t3p_mission.qa.faults.kinds import KINDS
from t3p_mission.qa.faults.schedule import make_schedule

pytestmark = [pytest.mark.integration]

#: The CI campaign's seed (fixed: the same injections every run); twice every kind, the
#: pilot takeover and the GPS loss each come once in the climb and once while tracking.
CI_SEED = 11


#: The kinds CI flies: those no other test flies for real. The link losses, the refused
#: offboard, the GPS loss, the pilot, the loop stall and the radio have integration tests
#: of their own (test_link_faults, test_mission_flight, test_radio_link); --runslow
#: flies every kind in the campaign.
CI_KINDS = ("link_loss_climb", "link_loss_finish", "offboard_loss_posctl", "param_change",
            "ekf_reset", "ack_delay", "ack_delay_start", "camera_dropout", "detector_raise",
            "garbage_frames", "compound")


#: The fixed-wing kinds CI flies (the fixed wing's own ways out: an offboard loss that
#: PX4 ends in Position mode, flying straight on, a pilot's switch, a GPS loss, a pilot
#: flying Position mode after the failsafe); `faults --profile fixedwing` flies them all.
FW_CI_KINDS = ("link_loss_5s", "pilot_takeover", "gps_loss", "offboard_loss_posctl")


def _campaign(seed: int, count: int, tmp_path: Path, *, both_phases: bool = True,
              kinds: tuple[str, ...] | None = None, profile: str = "multicopter") -> None:
    schedule = make_schedule(seed, count, list(kinds) if kinds else None, profile)
    assert {i.kind for i in schedule} == set(kinds or KINDS), "every kind must be flown"
    assert {i.profile for i in schedule} == {profile}
    phases = {(i.kind, KINDS[i.kind].phase(i.params)) for i in schedule}
    for k in ("pilot_takeover", "gps_loss") if both_phases else ():
        assert {(k, "climb"), (k, "track")} <= phases, f"{k} in both phases"
    outcomes = run_campaign(schedule, tmp_path, workers=2)
    print()
    print(text_table(injection_rows(outcomes)))
    print(text_table(summary_rows(summarize(outcomes))))
    bad = [o for o in outcomes if not o.ok]
    assert not bad, "\n".join(f"#{o.index} {o.kind} {o.params}: {'; '.join(o.problems)}"
                              for o in bad)
    for o in outcomes:
        # the kinds' judgement already bounds it; say it here too, in one place
        assert o.time_to_safe_s <= KINDS[o.kind].bound_s, o
        assert not o.exceptions and o.recording_intact, o
    assert len(outcomes) == count


@pytest.mark.timeout(600)
def test_fault_campaign_ci_kinds_once(tmp_path: Path) -> None:
    assert set(CI_KINDS) <= set(KINDS)
    _campaign(CI_SEED, len(CI_KINDS), tmp_path, both_phases=False, kinds=CI_KINDS)


@pytest.mark.timeout(600)
def test_fault_campaign_fixedwing_ci_kinds_once(tmp_path: Path) -> None:
    _campaign(CI_SEED, len(FW_CI_KINDS), tmp_path, both_phases=False, kinds=FW_CI_KINDS,
              profile="fixedwing")


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_fault_campaign_every_kind_once(tmp_path: Path) -> None:
    _campaign(CI_SEED, len(KINDS), tmp_path, both_phases=False)


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_fault_campaign_every_kind_twice(tmp_path: Path) -> None:
    _campaign(CI_SEED, 2 * len(KINDS), tmp_path)


@pytest.mark.slow
@pytest.mark.timeout(1800)
def test_fault_campaign_every_kind_six_times(tmp_path: Path) -> None:
    _campaign(CI_SEED + 1, 6 * len(KINDS), tmp_path)

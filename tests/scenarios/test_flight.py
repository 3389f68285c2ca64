"""docking_flight under the cases of issue 25 (tests/scenarios/flight_cases.py), judged on the
true error to the target: it docks in every one, within 1 s and at about the paper's time and
peak torques; and the flight parameters of the scenario are the ones the analysis studies."""
import pytest

from fsr.robot import RobotParameters
from fsr_cosim import sensitivity
from tests.scenarios.flight_cases import CASES, FLIGHT, ISSUE_CASES, PAPER, run_cases
from tests.scenarios.generator import make_scenarios


@pytest.mark.slow
def test_the_flight_variant_docks_in_every_case_on_the_true_error(archives, tmp_path):
    """Ten 5 s runs at 1 ms (two at a time) and the paper's nominal run for scale; in the
    issue's cases the peaks stay at the paper's nominal ones (the first sample's)."""
    results = run_cases(archives, tmp_path, scenarios=(FLIGHT,))
    nominal = run_cases(archives, tmp_path / "paper", scenarios=(PAPER,), cases=CASES[:1])[CASES[0].name, PAPER]
    for case in CASES:
        row = results[case.name, FLIGHT]
        assert row["docked"], (case.name, row["status"])
        assert row["settling_time"] < 1.0, case.name
    for case in ISSUE_CASES:
        row = results[case.name, FLIGHT]
        assert row["F_peak"] < 1.01 * nominal["F_peak"] and row["tau_peak"] < 1.05 * nominal["tau_peak"], case.name


def test_the_scenario_is_the_design_the_analysis_studies():
    """ssp/docking_flight's LQR is fsr_cosim.sensitivity's FLIGHT_LQR on FLIGHT_EI_FACTOR, and
    its tracker's band is stable held over its command period (delta_i = 20)."""
    lqr = make_scenarios.FLIGHT_LQR
    assert (lqr["compensation"], lqr["design_model"]) == (sensitivity.FLIGHT_LQR.compensation,
                                                          sensitivity.FLIGHT_LQR.design_model)
    nominal = RobotParameters()
    assert lqr["EI1"] == sensitivity.FLIGHT_EI_FACTOR * nominal.EI1
    assert lqr["EI2"] == sensitivity.FLIGHT_EI_FACTOR * nominal.EI2
    tracker = make_scenarios.FLIGHT_TRACKER  # its band held over its period: near deadbeat
    assert sensitivity.scheduled_band_radius(20.0, tracker["eps_sat"], 5.5, 1e-3, tracker["command_period"]) < 0.1

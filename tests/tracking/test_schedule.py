"""The tracker's command schedule of the flight variant (fsr.tracking.CommandSchedule,
ScheduledLaw): the paper's law by default, the lead that hands the LQR each command a sample
before the plant gets it, the hold of a command over P samples, the prediction over the
commands in flight; and the same through the tracker FMU with FMPy."""
import numpy as np
import pytest

from fsr.robot import Robot, paper_initial_state
from fsr.target import Eq66Trajectory
from fsr.tracking import (MAX_SCHEDULE, CommandSchedule, Measurement, ScheduledLaw,
                          TrackerParameterError, TrackerSettings, TrackingLaw, predicted)
from tests.support.slaves import Loaded

T = 1e-3
SETTINGS = TrackerSettings(algorithm=2, case=2, eps_sat=0.04, tip_acceleration=0)


def measurements(n):
    """n measurements of a robot moving near Eq. (67) with the Eq. (66) target."""
    q, qd = paper_initial_state()
    rng = np.random.default_rng(5)
    target = Eq66Trajectory()
    return [Measurement(*target(k * T), q[:6] + 0.01 * k * rng.normal(size=6), qd[:6] + rng.normal(size=6),
                        np.zeros(2), np.zeros(2), np.zeros(2)) for k in range(n)]


def run(schedule, samples):
    law = ScheduledLaw(TrackingLaw(Robot(), SETTINGS), schedule)
    return [law.step(k * T, T, m) for k, m in enumerate(samples)]


def test_the_default_schedule_is_the_paper_law():
    samples = measurements(5)
    law = TrackingLaw(Robot(), SETTINGS)
    for k, (on_F, ahead) in enumerate(run(CommandSchedule(), samples)):
        expected = law.step(k * T, samples[k])
        assert on_F is ahead
        np.testing.assert_array_equal(on_F.F, expected.F)


def test_a_lead_puts_each_command_on_F_one_sample_after_the_ahead_output():
    """lead 1: F(k) = ahead(k - 1), F(0) = 0; the law predicts over the command in flight."""
    samples = measurements(6)
    out = run(CommandSchedule(lead=1), samples)
    assert not np.any(out[0][0].F) and np.any(out[0][1].F)
    for k in range(1, len(out)):
        np.testing.assert_array_equal(out[k][0].F, out[k - 1][1].F)
        np.testing.assert_array_equal(out[k][0].u_r, out[k - 1][1].u_r)
    law = TrackingLaw(Robot(), SETTINGS)
    law.rates = law.initial_rates(law.errors(predicted(samples[0], [np.zeros(6)], T))[2])
    expected = law.command(4 * T, predicted(samples[3], [out[2][1].u_r], T), law.rates)
    np.testing.assert_allclose(out[3][1].F, expected.F, rtol=1e-12)


def test_a_period_holds_each_command_until_the_next_multiple():
    """period 2: a new command at even samples, the same one at the odd sample after."""
    out = run(CommandSchedule(period=2), measurements(6))
    for k in range(0, 6, 2):
        assert out[k + 1][1] is out[k][1]
        if k:
            assert not np.array_equal(out[k][1].F, out[k - 1][1].F)


def test_the_prediction_covers_delay_and_lead_with_the_commands_sent():
    """delay 1 and lead 1: the law runs on the measurement carried over the two commands in
    flight (the ahead commands of the two samples before), at t_k + 2 T."""
    samples = measurements(5)
    out = run(CommandSchedule(delay=1, lead=1), samples)
    law = TrackingLaw(Robot(), SETTINGS)
    law.rates = law.initial_rates(law.errors(predicted(samples[0], [np.zeros(6)] * 2, T))[2])
    flight = [out[1][1].u_r, out[2][1].u_r]
    expected = law.command(5 * T, predicted(samples[3], flight, T), law.rates)
    np.testing.assert_allclose(out[3][1].F, expected.F, rtol=1e-12)


@pytest.mark.parametrize("field, value", [("delay", -1), ("lead", MAX_SCHEDULE + 1), ("period", 0),
                                          ("period", 2.0)])
def test_a_schedule_out_of_range_is_refused(field, value):
    with pytest.raises(TrackerParameterError, match=field):
        CommandSchedule(**{field: value})


def tracker(built_fmus, tmp_path, parameters):
    loaded = Loaded(built_fmus["tracker"], {"algorithm": 2, "case": 2, "tip_acceleration": 0, **parameters},
                    instance="tracker", unzip_dir=tmp_path / "tracker")
    loaded.fmu.exitInitializationMode()
    return loaded


def test_the_fmu_leads_and_holds_its_commands(built_fmus, tmp_path):
    """Through FMPy: with command_lead = 1 and command_period = 2, F is F_ahead of the sample
    before, u_r is u_r_ahead of the sample before, and F_ahead changes at even samples only."""
    fmu = tracker(built_fmus, tmp_path, {"command_lead": 1, "command_period": 2})
    q, qd = paper_initial_state()
    target = Eq66Trajectory()
    seen = []
    for k in range(6):
        yt, ytd, ytdd = target(k * T)
        for name, value in (("yt", yt), ("ytd", ytd), ("ytdd", ytdd), ("q", q[:6] + 0.001 * k),
                            ("qd", qd[:6] + 0.1 * k)):
            fmu.set(name, value)
        fmu.fmu.doStep(k * T, T)
        seen.append({name: fmu.get(name, 6) for name in ("F", "u_r", "F_ahead", "u_r_ahead")})
    assert not np.any(seen[0]["F"]) and np.any(seen[0]["F_ahead"])
    for k in range(1, 6):
        np.testing.assert_array_equal(seen[k]["F"], seen[k - 1]["F_ahead"])
        np.testing.assert_array_equal(seen[k]["u_r"], seen[k - 1]["u_r_ahead"])
        held = k % 2 == 1
        assert np.array_equal(seen[k]["F_ahead"], seen[k - 1]["F_ahead"]) == held
    fmu.fmu.terminate()
    fmu.fmu.freeInstance()


def test_the_fmu_refuses_a_bad_schedule_at_exit_initialization(built_fmus, tmp_path, fmu_messages):
    loaded = Loaded(built_fmus["tracker"], {"command_period": 0}, instance="tracker",
                    unzip_dir=tmp_path / "tracker")
    with pytest.raises(Exception):
        loaded.fmu.exitInitializationMode()
    assert "period" in fmu_messages()
    loaded.fmu.freeInstance()

"""Why the flight variant (ssp/docking_flight, docs/flight-variant.md) docks where the paper's
scheme does not: its means on the linearised sampled loop (fsr_cosim.sensitivity, the
functions after "the flight variant"). Eq. (67), T = 1 ms unless a test says otherwise."""
import numpy as np
import pytest

from fsr.robot import Robot
from fsr_cosim.sensitivity import (FLIGHT_LQR, delayed_elastic_radius,
                                   delayed_saturation_radius, design_model_rate,
                                   elastic_loop_radius, flight_design, late_command_residuals,
                                   predictor_loop_radius, robot_with, scheduled_band_radius,
                                   start_point)

PAPER_DESIGN = Robot()
#: the issue's plants: EI factor (of 1e4 N m^2) and payload m3 [kg]
PLANTS = [(0.8, None), (1.0, None), (3.0, None), (1.0, 1.0), (1.0, 4.0), (0.8, 4.0)]
# a rigid state of docking_case2 at t = 1.799 s (plant q_r, qd_r; tracker u_r)
AT_1_799 = (np.array([4.950812715, -7.730397623, 0.2147657938, 1.882302578, 1.296289077, 0.8477588175]),
            np.array([5.034948452, 3.844047846, 0.2374217404, 0.3502089536, -0.2283418149, 0.471244558]),
            np.array([0.4225629764, 2.638310319, 0.1308996939, 0.1963495408, -0.1308996939, -0.005978782927]))
ALPHA = 5.5  # [1/s] about the alpha_i of Eq. (67)'s start (ERRATA 13)


@pytest.mark.parametrize("factor, m3", PLANTS)
def test_the_design_on_the_softest_arm_keeps_every_plant_of_the_cases_stable(factor, m3):
    """The paper's gain leaves 0.5 % of the stiffness: a plant 20 % softer grows 9.6 % per
    sample. The flight gain, on arms at 0.8 of the nominal EI with Eq. (62)-(63), keeps the
    elastic loop below 1 on every plant of the cases, at 1 ms and at the LQR's half rate."""
    plant = robot_with(factor, m3)
    for T in (1e-3, 2e-3):
        assert elastic_loop_radius(plant, flight_design(), T=T, settings=FLIGHT_LQR) < 0.9995
    if factor < 1.0:
        assert elastic_loop_radius(plant, PAPER_DESIGN) > 1.09


def test_the_flight_margin_ends_just_below_its_design_arm():
    """The margin stays one-sided: the flight gain too crosses 1 half a percent below its
    design EI (0.795 of nominal), which is why it is designed on the softest arm expected;
    stiffer arms keep it below 1 up to 8 times the nominal EI."""
    design = flight_design()
    assert elastic_loop_radius(robot_with(0.79), design, settings=FLIGHT_LQR) > 1.0
    assert elastic_loop_radius(robot_with(0.8), design, settings=FLIGHT_LQR) < 1.0
    assert elastic_loop_radius(robot_with(8.0), design, settings=FLIGHT_LQR) < 0.9995


@pytest.mark.parametrize("factor, m3", PLANTS)
def test_the_delay_augmented_gain_is_stable_with_one_sample_of_delay(factor, m3):
    """Moments one sample late: the undelayed flight gain grows 3 % per sample on the nominal
    plant; the gain on the state predicted over the force in flight (lqr.delay_samples = 1)
    is below 1 on every plant of the cases."""
    plant = robot_with(factor, m3)
    assert predictor_loop_radius(plant, flight_design(), 1, settings=FLIGHT_LQR) < 0.9995
    if (factor, m3) == (1.0, None):
        assert delayed_elastic_radius(plant, flight_design(), settings=FLIGHT_LQR) > 1.03


def test_the_paper_gain_with_a_predictor_still_fails_softer_arms():
    """The predictor alone does not buy the stiffness margin: the paper's design with it
    grows 14 % per sample on arms 20 % softer."""
    assert predictor_loop_radius(robot_with(0.8), PAPER_DESIGN, 1) > 1.1


def test_the_held_band_needs_twice_the_width():
    """The band of Eq. (71) with delta_i = 20: at eps_sat = 0.02 and T = 1 ms the sampled
    channel is deadbeat (g T = 1); held over two samples (tracker.command_period = 2, for the
    LQR at half rate) it is 2 g T = 2: a root at -1, marginal and, with alpha, growing.
    eps_sat = 0.04 brings the held channel back to deadbeat (0.074 per sample)."""
    assert scheduled_band_radius(20.0, 0.02, ALPHA, 1e-3) < 0.01
    assert scheduled_band_radius(20.0, 0.02, ALPHA, 1e-3, period=2) > 1.0
    assert scheduled_band_radius(20.0, 0.04, ALPHA, 1e-3, period=2) == pytest.approx(0.0742, abs=1e-3)


def test_the_prediction_makes_the_band_indifferent_to_the_delay():
    """Two samples in flight (one of host delay, one of lead): unpredicted, the held channel is
    marginal (1.0014 per sample, as the paper's band with one sample of delay,
    delayed_saturation_radius); predicted over the commands in flight (exact on the design
    model) it is the undelayed channel's."""
    assert scheduled_band_radius(20.0, 0.02, ALPHA, 1e-3, delay=1) == pytest.approx(
        delayed_saturation_radius(20.0, 0.02, ALPHA, 1e-3), rel=1e-9)
    assert scheduled_band_radius(20.0, 0.04, ALPHA, 1e-3, period=2, delay=2) > 1.0
    for period in (1, 2):
        assert scheduled_band_radius(20.0, 0.04, ALPHA, 1e-3, period=period, delay=2, predicted=True) == \
            pytest.approx(scheduled_band_radius(20.0, 0.04, ALPHA, 1e-3, period=period), rel=1e-9)


def test_compensation_from_the_realised_acceleration_cancels_a_command_formed_on_a_prediction():
    """A late tracker forms its command on predicted rates; off by 1e-3 rad/s in the joint
    rates, Eq. (59) with u_r leaves an elastic force that grows with the rates (2000 times
    the one at rest by t = 1.8 s of case 2: the late tracker's failure as the rates build
    up); formed from the acceleration the command gives (compensation 3) it leaves rounding."""
    off = np.array([0.0, 0.0, 0.0, 1e-3, 1e-3, 1e-3])
    q_r, qd_r = start_point()
    at_rest = late_command_residuals(PAPER_DESIGN, q_r, qd_r, AT_1_799[2], off)
    moving = late_command_residuals(PAPER_DESIGN, *AT_1_799, off)
    assert moving[2] > 1000.0 * at_rest[2] and moving[2] > 0.05
    assert moving[3] < 1e-9 * moving[2] and at_rest[3] < 1e-9


def test_the_eq_62_63_design_model_has_no_spurious_fast_eigenvalue():
    """At the case-2 rates of t = 1.8 s, Eq. (64) (the clamped-base C_e with M_e*) has a real
    eigenvalue of 740 /s that the plant does not; Eqs. (62)-(63) have none above 3 /s."""
    assert design_model_rate(flight_design(), *AT_1_799, design_model=1) > 700.0
    assert design_model_rate(flight_design(), *AT_1_799, design_model=2) < 3.0

"""Why the final scheme fails under model error, delay and a slower LQR (fsr_cosim.sensitivity).

The numbers are the model's (Eq. 65 design robot, Eq. 67 start, T = 1 ms); each test states
what it shows. The whole-loop linearisations take a few seconds each.
"""
import numpy as np
import pytest
import scipy.linalg

from fsr.partition import partition
from fsr.robot import Robot
from fsr.vibration import LqrSettings, design_matrices, state_space, zero_order_hold
from fsr_cosim.sensitivity import (JACOBI, Coupling, SampledLoop, cancellation_residual,
                                   closed_loop_rates, critical_ei_factor, delayed_elastic_radius,
                                   delayed_saturation_radius, design_frequencies, design_gain,
                                   design_model_rate, elastic_loop_radius, plant_elastic_pair,
                                   radius_along, robot_with, start_point, stiffness_left)

T = 1e-3
DESIGN = Robot()

# rigid states measured in runs of docking_case2 (plant q_r, qd_r; tracker u_r)
AT_1_799 = (np.array([4.950812715, -7.730397623, 0.2147657938, 1.882302578, 1.296289077, 0.8477588175]),
            np.array([5.034948452, 3.844047846, 0.2374217404, 0.3502089536, -0.2283418149, 0.471244558]),
            np.array([0.4225629764, 2.638310319, 0.1308996939, 0.1963495408, -0.1308996939, -0.005978782927]))
# --delay tracker=1, the sample at which the Riccati solve failed (t = 1.744 s)
DELAYED_AT_1_744 = (
    np.array([4.683539168, -7.940007999, 0.2013628712, 1.867588499, 1.296855683, 0.8217670065]),
    np.array([5.028678297, 3.918413841, 0.2166433817, 8.514430438, -33.57941558, -0.7996033667]),
    np.array([-90.6612664, -273.6404524, 0.1308996939, 0.1963495408, -0.1308996939, -20.62476141]))

pytestmark = pytest.mark.slow  # linearisations of the whole sampled loop: tens of seconds


# ---------------------------------------------------------------------------- model error, EI
def test_softer_arms_than_designed_cross_the_unit_circle_half_a_percent_below_the_design():
    """Design-model gain on the plant's elastic pair at Eq. (67): the radius crosses 1 at
    EI = 0.9952 of the design value; 2.5 % softer grows 0.52 % per sample (x 45 over the
    0.74 s the sweep measured), 10 % and 20 % softer grow 3.8 % and 9.6 %."""
    critical = critical_ei_factor(0.98, 1.0)
    assert 0.994 < critical < 0.996
    assert elastic_loop_radius(robot_with(0.975), DESIGN) == pytest.approx(1.00518, abs=2e-4)
    assert elastic_loop_radius(robot_with(0.9), DESIGN) == pytest.approx(1.0376, abs=1e-3)
    assert elastic_loop_radius(robot_with(0.8), DESIGN) == pytest.approx(1.0962, abs=2e-3)
    assert elastic_loop_radius(DESIGN, DESIGN) == pytest.approx(0.99898, abs=2e-5)


def test_stiffer_arms_keep_the_elastic_loop_stable():
    """Stiffer is not a problem for the elastic loop: the radius stays near 0.994 up to 10x
    (the 3.05x failure is not this loop: see test_three_times_stiffer_arms...)."""
    for factor in (1.01, 1.5, 2.942, 3.05, 10.0):
        assert elastic_loop_radius(robot_with(factor), DESIGN) < 0.9995


def test_the_lqr_cancels_all_but_half_a_percent_of_the_stiffness_in_two_directions():
    """Why the margin is 0.5 %: the gain's position block nearly cancels K_e (the cheap
    moments kill the fast modes' rates and the spring along with them), leaving 0.48 % and
    0.59 % of the stiffness in two directions; a plant softer than that has a negative
    closed-loop stiffness there: a real eigenvalue above 1, a drift, no oscillation."""
    mu = stiffness_left(DESIGN)
    assert mu[0] == pytest.approx(0.0048, abs=2e-4) and mu[1] == pytest.approx(0.0059, abs=2e-4)
    assert 1.0 - critical_ei_factor(0.98, 1.0) == pytest.approx(mu[0], abs=3e-4)
    q_r, qd_r = start_point()
    gain = design_gain(DESIGN, q_r, qd_r, np.zeros(6), T)[0]
    Ahat, Bhat = plant_elastic_pair(robot_with(0.975), q_r, qd_r, np.zeros(6), T)
    eigenvalues = np.linalg.eigvals(Ahat - Bhat @ gain)
    worst = eigenvalues[np.argmax(np.abs(eigenvalues))]
    assert abs(worst.imag) < 1e-12 and worst.real > 1.0


def test_the_design_closed_loop_has_four_slow_overdamped_poles():
    """Four real rates near -1 to -1.7 /s paired with four near -5e3 to -1.5e4 /s: the
    overdamped pairs whose slow member is (residual stiffness) / (damping)."""
    s = closed_loop_rates(DESIGN)
    real = s[np.abs(s.imag) < 1e-9].real
    assert np.sum((real > -2.0) & (real < -0.9)) == 4
    assert np.sum(real < -4000.0) == 4


def test_the_frequencies_stay_far_from_the_sampling_limit():
    """omega T is 0.81 at the design EI and sqrt(EI) times that: pi only at about 15x."""
    assert design_frequencies(DESIGN)[-1] == pytest.approx(805.5, abs=1.0)
    assert design_frequencies(DESIGN)[0] == pytest.approx(11.39, abs=0.05)
    assert design_frequencies(robot_with(3.05))[-1] * T == pytest.approx(0.805 * np.sqrt(3.05), rel=1e-3)
    assert design_frequencies(robot_with(10.0))[-1] * T < 0.85 * np.pi


def test_the_payload_mass_does_not_move_the_elastic_loop_at_rest():
    """m3 from 0.5 to 4 kg changes the elastic radius at Eq. (67) by less than 1e-6: the
    light-payload divergence (0.99 kg at 2.0 s) is not this loop at the start."""
    radii = [elastic_loop_radius(robot_with(1.0, m3), DESIGN) for m3 in (0.5, 0.99, 2.0, 4.0)]
    assert max(radii) - min(radii) < 1e-6 and max(radii) < 1.0


# ---------------------------------------------------------------------------- the whole loop
@pytest.fixture(scope="module")
def loops():
    made = {}

    def get(**kwargs):
        key = tuple(sorted((k, repr(v)) for k, v in kwargs.items()))
        if key not in made:
            made[key] = SampledLoop(**kwargs)
        return made[key]
    return get


def test_the_python_loop_is_the_masters_run(loops):
    """The tip deflections of `master run docking_case2` at 1 and 6 ms (u_tip[1], u_tip[2])."""
    loop = loops()
    state = loop.run(loop.initial_state(), 1)
    assert loop.plant_robot.tip_deflections(state.q) == pytest.approx([1.782427e-2, 1.695002e-2], rel=1e-5)
    state = loop.run(state, 5)
    assert loop.plant_robot.tip_deflections(state.q) == pytest.approx([2.11319e-3, -2.20368e-3], rel=1e-4)


def test_the_whole_loop_confirms_the_ei_margin(loops):
    """Linearised whole loop at Eq. (67): at the design EI only the rigid double integrators
    (prescribed joint angles, 1 +- 1e-4) reach 1; 2.5 % softer an elastic eigenvalue is 1.0036."""
    base = loops()
    assert base.radius(base.initial_state()) < 1.0005
    soft = loops(plant=robot_with(0.975))
    assert soft.radius(soft.initial_state()) > 1.003


def test_three_times_stiffer_arms_fail_through_the_start_transient(loops):
    """3.05x: the joint rates after the first sample are 6x the design run's, the Eq. (64)
    model's spurious real eigenvalue (it grows with the rates) reaches thousands per second,
    and the whole loop's radius grows sample after sample (to 3.9 at 6 ms); at 2.94x it
    falls back (1.02 at 6 ms)."""
    stiff, fine = loops(plant=robot_with(3.05)), loops(plant=robot_with(2.942))
    s_stiff = stiff.run(stiff.initial_state(), 6)
    s_fine = fine.run(fine.initial_state(), 6)
    assert stiff.radius(s_stiff) > 3.0
    assert fine.radius(s_fine) < 1.1
    base = loops()
    rates = lambda loop: np.abs(loop.run(loop.initial_state(), 1).qd[2:6]).max()
    assert rates(stiff) > 6 * rates(base)


# ---------------------------------------------------------------------------- computation delay
def test_a_late_lqr_leaves_the_joint_torque_changes_uncancelled(loops):
    """--delay lqr=1: the whole loop grows by far more than 1 per sample at the start
    (divergence in 2 ms; 1.6 to 19 by the difference step: the first sample, without
    vibration control, is far from linear); with only the feedback late (compensation
    formed from the torques the plant gets: `resynchronised`) 1.03; the elastic loop alone
    with a late gain 1.0006."""
    late = loops(coupling=Coupling(lqr_delay=1))
    for relative_step in (1e-5, 1e-6, 1e-7):
        assert late.radius(late.initial_state(), relative_step) > 1.5
    resynchronised = loops(coupling=Coupling(lqr_delay=1), resynchronised=True)
    # a difference step of 1e-6: converged here (1.029 at 1e-5, 1.026 at 1e-6; 1e-7 is rounding)
    assert 1.0 < resynchronised.radius(resynchronised.initial_state(), 1e-6) < 1.03
    assert 1.0 < delayed_elastic_radius(DESIGN, DESIGN) < 1.001


def test_jacobi_is_the_late_compensation_too(loops):
    jacobi = loops(coupling=JACOBI)
    for relative_step in (1e-5, 1e-6, 1e-7):
        assert jacobi.radius(jacobi.initial_state(), relative_step) > 1.3
    resynchronised = loops(coupling=JACOBI, resynchronised=True)
    assert resynchronised.radius(resynchronised.initial_state(), 1e-6) < 1.03


def test_a_late_tracker_keeps_the_cancellation_and_the_loop_at_the_start(loops):
    """--delay tracker=1: its readers (plant and LQR) both get the late command, so Eq. (59)
    still cancels: no fast growth at the start."""
    late = loops(coupling=Coupling(tracker_delay=1))
    assert late.radius(late.initial_state()) < 1.0005


def test_one_sample_of_lag_leaves_two_percent_of_the_joint_load():
    """The Eq. (59) cancellation residual along the first samples of the run: in step, 4e-4
    of the joint torques' load on the elastic coordinates (second-order terms); lagging or
    leading by one sample, about 2 %: 330-470 N m-like generalised force every sample."""
    loop = SampledLoop()
    states = [loop.initial_state()]
    loop.run(states[0], 11, states.append)
    for k in (1, 5, 10):
        synced, load = cancellation_residual(loop, states[k], states[k])
        lag = cancellation_residual(loop, states[k], states[k - 1])[0]
        lead = cancellation_residual(loop, states[k], states[k + 1])[0]
        scale = np.linalg.norm(load)
        assert np.linalg.norm(synced) < 1e-3 * scale
        for residual in (lag, lead):
            assert 0.01 * scale < np.linalg.norm(residual) < 0.03 * scale


def test_two_percent_of_the_joint_load_moves_the_tips_more_than_a_sample_of_the_run():
    """The free-floating elastic masses are small (M_e* down to 5.5e-5, functions 2/3 and
    4/5 nearly alike): the one-sample lag residual of the second sample, through the plant's
    Bhat, moves the tips by 14 and 20 mm, three to four times what they move in that
    sample of the run (-4.4, -5.3 mm)."""
    loop = SampledLoop()
    states = [loop.initial_state()]
    loop.run(states[0], 2, states.append)
    s = states[1]
    lag = cancellation_residual(loop, s, states[0])[0]
    Bhat = plant_elastic_pair(loop.plant_robot, s.q[:6], s.qd[:6], np.zeros(6), T)[1]
    kick = loop.plant_robot.tip_deflections(np.concatenate([np.zeros(6), (Bhat @ lag)[:10]]))
    run = loop.plant_robot.tip_deflections(states[2].q) - loop.plant_robot.tip_deflections(s.q)
    assert kick == pytest.approx([0.01426, 0.02037], rel=0.02)
    assert np.all(np.abs(kick) > 2.5 * np.abs(run))


def test_the_late_tracker_chatters_inside_the_saturation_band():
    """Delayed by one sample, a channel of the modified tracker inside |z| < eps_sat has
    r^2 - r + g T = 0, g = alpha/2 + delta_i/eps_sat: with delta_i T = eps_sat (the paper's
    20 and 0.02 at 1 ms) |r| = 1 at exp(+-i pi/3), period 6 samples (the run's z repeats
    every 6 samples at |z| ~ eps_sat); any alpha > 0 puts it outside; eps_sat = 0.04 would
    give 0.71; undelayed, the band is deadbeat."""
    assert delayed_saturation_radius(20.0, 0.02, 0.0, T) == pytest.approx(1.0, abs=1e-12)
    roots = np.roots([1.0, -1.0, 1.0])
    assert np.allclose(np.sort(np.abs(np.angle(roots))), np.pi / 3)
    assert delayed_saturation_radius(20.0, 0.02, 5.0, T) > 1.001
    assert delayed_saturation_radius(20.0, 0.04, 0.0, T) == pytest.approx(np.sqrt(0.5))


def test_eq64_has_a_spurious_instability_that_grows_with_the_angular_rates():
    """Eq. (64) pairs the clamped-base C_e with the free-floating M_e*: at the run's state at
    1.799 s its A has a real eigenvalue at 712 /s (Eq. 62-63: 2.7 /s; Eq. 51: 0.04 /s), none
    at zero rates, about twice it at twice the rates."""
    q_r, qd_r, u_r = AT_1_799
    assert design_model_rate(DESIGN, q_r, qd_r, u_r, 1) == pytest.approx(712.3, abs=2.0)
    assert design_model_rate(DESIGN, q_r, qd_r, u_r, 2) < 5.0
    assert design_model_rate(DESIGN, q_r, qd_r, u_r, 0) < 0.1
    assert abs(design_model_rate(DESIGN, q_r, 0 * qd_r, u_r, 1)) < 1e-6
    assert design_model_rate(DESIGN, q_r, 2 * qd_r, u_r, 1) > 2 * 712.0


def test_the_riccati_failure_is_that_eigenvalue_times_T_reaching_50():
    """At the sample where the late-tracker run's Riccati solve failed the joint rates had
    reached 8.5 and -34 rad/s: Eq. (64)'s eigenvalue is 5e4 /s, e^(lambda T) ~ 1e22, and
    scipy rejects the pencil; the same state with the Eq. (62)-(63) model solves. (The
    failed solve is the symptom: the late-tracker run with the Eq. 62-63 model diverges
    too, at 1.58 s.)"""
    q_r, qd_r, u_r = DELAYED_AT_1_744
    assert design_model_rate(DESIGN, q_r, qd_r, u_r, 1) * T > 45.0
    Q, R = LqrSettings().weights()
    blocks = partition(DESIGN, q_r, qd_r, u_r)
    Ahat, Bhat = zero_order_hold(*state_space(*design_matrices(blocks, 1)), T)
    with pytest.raises((np.linalg.LinAlgError, ValueError)):
        scipy.linalg.solve_discrete_are(Ahat, Bhat, Q, R)
    Ahat, Bhat = zero_order_hold(*state_space(*design_matrices(blocks, 2)), T)
    assert np.all(np.isfinite(scipy.linalg.solve_discrete_are(Ahat, Bhat, Q, R)))


# ---------------------------------------------------------------------------- LQR rate
def test_a_half_rate_lqr_fails_by_its_held_compensation(loops):
    """--rate lqr=2: over two samples the whole loop grows 1.4-1.6x (divergence at 7 ms); with
    the compensation formed every sample and only the feedback held, 1.0017 (the rigid
    integrators); the LQR alone at 2 ms on the elastic subsystem is stable (0.9979)."""
    half = loops(coupling=Coupling(lqr_rate=2))
    for relative_step in (1e-5, 1e-6, 1e-7):
        assert half.radius(half.initial_state(), relative_step) > 1.35
    resynchronised = loops(coupling=Coupling(lqr_rate=2), resynchronised=True)
    assert resynchronised.radius(resynchronised.initial_state()) < 1.003
    assert elastic_loop_radius(DESIGN, DESIGN, T=2e-3) < 0.999


# ---------------------------------------------------------------------------- along the manoeuvre
def test_a_light_payload_over_accelerates_the_open_loop_joints_and_eq64_follows():
    """Case 2 prescribes th0..th2 open loop (Eq. 70); the tracker's computed torque assumes
    m3 = 2 kg, so with 0.99 kg the arms turn faster (th2' at 2.0 s: -0.35 against -0.25
    rad/s) and Eq. (64)'s spurious eigenvalue at 2.0 s is about 1560 /s against 970 /s (the
    run fails at 2.03 s, just after the switch of Eq. 70 at t_f / 2; with the Eq. 62-63
    model the same plant runs on)."""
    states = {}
    for m3 in (2.0, 0.99):
        loop = SampledLoop(plant=robot_with(1.0, m3))
        states[m3] = loop.run(loop.initial_state(), 2000)
    rate = {m3: design_model_rate(DESIGN, s.q[:6], s.qd[:6], np.zeros(6), 1) for m3, s in states.items()}
    assert states[2.0].qd[4] == pytest.approx(-0.255, abs=0.01)
    assert states[0.99].qd[4] == pytest.approx(-0.352, abs=0.01)
    assert rate[2.0] == pytest.approx(973.0, rel=0.03)
    assert rate[0.99] == pytest.approx(1558.0, rel=0.03)


def test_the_late_tracker_loop_grows_as_the_manoeuvre_speeds_up():
    """--delay tracker=1: the whole loop's local radius is 1.016 per sample at 1.5 s (the
    bounded chatter of the saturation band) and 2.8 at 1.74 s, where the run fails."""
    loop = SampledLoop(coupling=Coupling(tracker_delay=1))
    (_, early), (_, late) = radius_along(loop, [1.5, 1.74])
    assert 1.005 < early < 1.03
    assert late > 2.0

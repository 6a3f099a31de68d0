"""make identify's lockstep run (benchmarks/identify.py).

The plant, the drives' velocity loops (with the emulated firmware's line to each target)
and dynamics_node's feedforward stepped together, without ROS or a scheduler, one setpoint
per SYNC period as ``identify excite`` sends them.

What it must show, each against a figure derived apart from it:

- drives in cyclic synchronous velocity follow a line to each target, and the feedforward
  is that line's torque: with the plant's own parameters the torque is predicted to the
  fit's filter edges and finite differences (measured 0.006 N·m; bound 0.02 N·m), while
  the configured model misses the plant's Coulomb friction alone by 0.04 N·m at every
  roller that turns (bound: over 0.03 N·m); and the velocity error, which the loop's PI
  leaves where the feedforward is wrong, is at most half the configured model's (the
  criterion of `make identify`; measured 0.02×);
- drives in profile velocity take each target as a step (ẇ × 10 ms) that the velocity
  loop closes within its own ~12 ms, whatever feedforward comes with it: the plant's own
  parameters leave the velocity error within a fifth of the configured model's (measured
  0.90×), far from halving it;
- one setpoint in twenty a period late (a command the scheduler delayed) leaves a SYNC
  period holding its target. The driver gives an interpolating drive one setpoint a SYNC,
  so the next takes the late one and each later one comes a period late: every period is
  still one setpoint's line with its own torque, and the velocity error is that of the run
  without late setpoints (measured equal; bound 1.5×, against the target each SYNC took).
  Run through two setpoints instead, as the driver did before, the velocity loop answers
  a period of twice the planned acceleration whatever the torque: with the torque of the
  line really drawn, composed from each setpoint's hold and line torques, 30× the error
  of one setpoint a SYNC (bound: over 5×), still within half of what the newest line
  torque leaves (measured 0.21×). That torque, sent alone, accelerates a roller whose
  target holds, by H Δw / T for a whole period, and then gives a two-line period one
  line's torque.
"""

from __future__ import annotations

from benchmarks.identify import lockstep_figures, model_from, plant_model
from omniball_driver.shared_config import shared_config_path

#: [s] of excitation: past the two 3 s fades, 6 s at full amplitude.
DURATION = 12.0


def test_interpolating_drives_let_the_model_decide_the_errors() -> None:
    plant = lockstep_figures(plant_model(), DURATION, interpolate=True)
    configured = lockstep_figures(model_from(shared_config_path()), DURATION, interpolate=True)
    assert plant['torque_rms'] < 0.02, plant
    assert configured['torque_rms'] > 0.03, configured
    assert plant['velocity_rms'] <= 0.5 * configured['velocity_rms'], (plant, configured)


def test_target_steps_set_the_velocity_error() -> None:
    plant = lockstep_figures(plant_model(), DURATION, interpolate=False)
    configured = lockstep_figures(model_from(shared_config_path()), DURATION,
                                  interpolate=False)
    assert plant['velocity_rms'] > 0.8 * configured['velocity_rms'], (plant, configured)


def test_late_setpoints_cost_nothing_taken_one_a_sync() -> None:
    plant = plant_model()
    on_time = lockstep_figures(plant, DURATION, interpolate=True)
    one_a_sync = lockstep_figures(plant, DURATION, interpolate=True, late_every=20)
    assert one_a_sync['velocity_rms'] <= 1.5 * on_time['velocity_rms'], (one_a_sync, on_time)
    through_two = lockstep_figures(plant, DURATION, interpolate=True, late_every=20,
                                   one_per_sync=False)
    assert through_two['velocity_rms'] > 5.0 * one_a_sync['velocity_rms'], \
        (through_two, one_a_sync)


def test_late_setpoints_run_through_two_cost_less_with_the_torque_of_the_line_drawn() -> None:
    plant = plant_model()
    composed = lockstep_figures(plant, DURATION, interpolate=True, late_every=20,
                                one_per_sync=False)
    newest = lockstep_figures(plant, DURATION, interpolate=True, late_every=20,
                              compose=False, one_per_sync=False)
    assert composed['velocity_rms'] <= 0.5 * newest['velocity_rms'], (composed, newest)

"""make identify's lockstep run (benchmarks/identify.py).

The plant, the drives' velocity loops and dynamics_node's feedforward stepped together,
without ROS or a scheduler.

What it must show, each against a figure derived apart from it:

- on a reference refreshed at every 1 ms step, the feedforward with the plant's own
  parameters predicts the plant's torque exactly, up to the 8 Hz filter's edges and the
  finite differences (measured 0.0008 N·m; bound 0.005 N·m), while the configured model
  misses the plant's Coulomb friction alone by 0.04 N·m at every roller that turns
  (bound: over 0.03 N·m);
- on cmd_vel_node's 50 Hz setpoints taken at the 100 Hz SYNC, the velocity error is the
  staircase's: each setpoint step ẇ × 20 ms is closed by the velocity loop within its own
  ~12 ms, whatever feedforward comes with it, so the plant's own parameters leave it
  within a fifth of the configured model's (measured 0.97×), far from halving it.
"""

from __future__ import annotations

from benchmarks.identify import lockstep_figures, model_from, plant_model
from omniball_driver.shared_config import shared_config_path

#: [s] of excitation: the shortest it allows (two 3 s ramps and a second between).
DURATION = 7.0


def test_stepless_reference_plant_parameters_predict_the_torque() -> None:
    plant = lockstep_figures(plant_model(), DURATION, None)
    configured = lockstep_figures(model_from(shared_config_path()), DURATION, None)
    assert plant['torque_rms'] < 0.005, plant
    assert configured['torque_rms'] > 0.03, configured


def test_setpoint_staircase_sets_the_velocity_error() -> None:
    plant = lockstep_figures(plant_model(), DURATION, 50.0)
    configured = lockstep_figures(model_from(shared_config_path()), DURATION, 50.0)
    assert plant['velocity_rms'] > 0.8 * configured['velocity_rms'], (plant, configured)

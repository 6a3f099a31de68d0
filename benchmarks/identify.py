"""``make identify``: identify a simulated robot that is not the configured model.

It also shows that the identified model serves it better (issue 21). Also the fit's speed
for ``make bench``.

1. The suite (bringup, the emulated drives in ``sim_node``, the control loop in a process
   of its own: :data:`ROBOT_LAYOUT`; the plant's IMU and ground truth at 1 Hz:
   :data:`QUIET_PLANT`) runs with the configured model (the paper's 11 kg, no
   friction) on a plant that differs: ``plant_table1_friction.yaml`` (Table 1's 15 kg and
   drive-train friction) as the simulator's ``plant_params_file``.
2. ``identify excite`` drives and records it; ``identify fit --mass 15`` identifies it, and
   its values are printed beside the plant's true ones.
3. The suite runs again on the same plant with the identified parameter file, and the same
   excitation is recorded again.
   A run that something else on the machine disturbed (:func:`disturbance`) is said and
   run again (:func:`measured_run`).
4. For both runs (:func:`tracking_figures`): the RMS of the velocity tracking error (the
   target each drive took, from the run's CAN log, minus the measured speed), of the
   torque prediction error of the run's model, and of the torque the velocity loops add to
   the feedforward, and the rate at which joint_states came: a suite that did not keep up
   with its control_rate measures the scheduler's delays, not the model.
5. The same figures from :func:`lockstep_figures`: the same excitation, plant, drive loops
   and feedforward, stepped together without a scheduler. ``identify excite`` commands
   once per SYNC period, so each period brings one setpoint. In cyclic synchronous
   velocity (the shared file's ``velocity_mode``) the drives go to it in a line over the
   period, and the feedforward is that line's torque: the model decides the error. In
   profile velocity each target is a step that the velocity loop closes in its own ~12 ms
   whatever the feedforward, and the steps (ẇ × 10 ms) set the error. ``--other-mode``
   adds the lockstep run in the other mode.

    .venv/bin/python -m benchmarks.identify [--duration 90] [--workdir out/identify]
    .venv/bin/python -m benchmarks.identify --other-mode     # and the other velocity mode
    .venv/bin/python -m benchmarks.identify --fit-speed     # the 10-minute bag alone
"""

from __future__ import annotations

import argparse
import math
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import yaml

from omniball_common import cia402
from omniball_common.parameter_spec import defaults
from omniball_driver.controller.line_torques import LineTorques
from omniball_driver.drive.units import DEFAULT_TORQUE_OFFSET_LIMIT, DriveUnits
from omniball_driver.shared_config import shared_config_path
from omniball_dynamics.feedforward import SetpointFeedforward
from omniball_dynamics.identification import zero_phase
from omniball_dynamics.identification.bag_io import read_joint_states
from omniball_dynamics.identification.excitation import Excitation, Limits
from omniball_dynamics.identification.fit import stacked
from omniball_dynamics.identification.parameter_file import yaml_float
from omniball_dynamics.identification.regressor import Regressor
from omniball_dynamics.identification.samples import JointSamples, prepare
from omniball_dynamics.platform_model import PlatformModel, PlatformParameters
from omniball_dynamics.ros.excite_node import EXCITE_PARAMETERS
from omniball_kinematics.roller_kinematics import RollerKinematics
from omniball_sim.firmware.cia402_state_machine import TargetRamp
from omniball_sim.physics.platform_simulator import PlatformSimulator
from omniball_sim.robot.parameters import simulator_config_from

from benchmarks.drive_lines import drive_lines, periods_off
from benchmarks.ros_probe import REPO, DomainLease
from benchmarks.suite import (LOCAL_BUS, RUN_PARAMETERS, Layout, Suite,
                              add_run_parameter_option, take_run_parameters)

VENV_BIN = Path(sys.executable).parent
PLANT_FILE = REPO / 'src/omniball_sim/config/plant_table1_friction.yaml'
#: The plant's weighed mass: Table 1's 15 kg.
PLANT_MASS = 15.0
EXCITE_TIMEOUT_MARGIN = 60.0
#: [s] the recorder waits for both drives: on a loaded machine the driver's SDO
#: configuration of the emulated drives retries for 20 s and more.
EXCITE_START_TIMEOUT = 120.0
#: The round trip waits (up to QUIET_WAIT seconds) for the load average to fall below one
#: per core: the suite's 100 Hz loop on a machine busy with more starves, and drops samples.
QUIET_WAIT = 300.0
#: The embedded simulator's integration step [s] (VirtualRobot's physics_step).
LOCKSTEP_STEP = 0.001
#: Of max_linear_accel the excitation uses. At excite's default 0.6 the plant (15 kg, the
#: rotor inertia geared up: H_ii 0.0235 kg·m²) needs up to 1.08 N·m at a roller, beyond
#: the 0.96 N·m torque offset the driver sends at most (2× rated): the feedforward is
#: clipped there and the velocity loop makes up the rest, whatever the model. At 0.4 the
#: peak is 0.76 N·m (p99 0.63).
EXCITE_ACCEL_SHARE = 0.4
#: The traction margin ``identify excite`` keeps by default.
EXCITE_MARGIN = defaults(EXCITE_PARAMETERS)['excite_traction_margin']
#: SYNC periods after a broken one whose samples still show it: the velocity loop's ~12 ms.
RECOVERY_PERIODS = 4
#: [s] the feedforward filter a profile-velocity suite ran with (its steps need it).
PROFILE_VELOCITY_FILTER = 0.02
#: A run whose joint_states came at less than this share of control_rate was starved.
STARVED_SHARE = 0.9
#: [s] a SYNC period this far off the median leaves the drives' line early or late by it: an
#: error of ẇ × that at the sample, whatever the model (doc/identify.md).
JITTER_LIMIT = 0.001
#: A run with more than this share of its SYNC periods off by :data:`JITTER_LIMIT`, or of
#: its samples after a broken period (:func:`after_broken`), or with a SYNC period
#: :data:`STALL_PERIODS` long, measured what else ran on the machine (its scheduler), not the
#: model: it is run again, :data:`RUN_ATTEMPTS` times in all, and the least disturbed
#: attempt counts. On a quiet 2-core VM a run has 0.1-0.7 %, beside a test suite 3-17 %.
UNDISTURBED_SHARE = 0.01
#: A SYNC period this many median periods long: the drives went a period without SYNC,
#: holding their target while the line's torque offset accelerated the rollers on. One
#: such stall of 34 ms (a fresh clone's run, 2026-12-24) cost more velocity error than the
#: model's (0.45 rad/s at its peak); the quiet runs' longest periods were 10.4-14.6 ms.
STALL_PERIODS = 2.0
RUN_ATTEMPTS = 3
#: The suite as on a robot (``--set`` overrides each): the emulated drives in ``sim_node`` on
#: a local CAN bus, apart from the driver, whose control loop runs in a process of its own
#: at SCHED_FIFO 50, as ``omniball.launch.py`` starts it on a bus. In bringup with the
#: embedded simulator the drives share the control thread's interpreter lock: on this VM's
#: loaded evening of 2026-12-24, 16-48 % of its SYNC periods were more than 1 ms off there,
#: against 0-2.1 % in this layout (doc/identify.md).
ROBOT_LAYOUT = {'can_interface': LOCAL_BUS, 'control_process': 'true',
                'control_thread_priority': 50}
#: The plant's IMU and ground truth at their slowest (``--set`` overrides each). Each
#: reading brings the emulated drives' physics up to now from its own thread, also while a
#: SYNC waits for the drives' thread, which then meets it late: it samples and starts its
#: line late, an error of ẇ × the wait whatever the model, that a robot's drives do not
#: have (a retry to hold the readers back broke the slip detector: doc/identify.md). Four
#: 40 s runs with the identified model, alternating, 2026-12-24: velocity error 0.0034 and
#: 0.0042 rad/s at 1 Hz, 0.0103 and 0.0101 rad/s at the defaults (200 Hz, 50 Hz). The fit
#: reads /joint_states only.
QUIET_PLANT = {'imu_rate': 1.0, 'ground_truth_rate': 1.0}


def wait_for_quiet() -> None:
    cores = os.cpu_count() or 1
    deadline = time.monotonic() + QUIET_WAIT
    while os.getloadavg()[0] >= cores and time.monotonic() < deadline:
        print(f'[identify] load average {os.getloadavg()[0]:.1f} ≥ {cores} cores: waiting',
              flush=True)
        time.sleep(15.0)


def _env(domain_id: int) -> dict[str, str]:
    env = dict(os.environ)
    env['ROS_DOMAIN_ID'] = str(domain_id)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env.pop('ROS_STATIC_PEERS', None)
    env['PYTHONUNBUFFERED'] = '1'
    return env


def layout_parameters() -> dict[str, object]:
    """Return :data:`ROBOT_LAYOUT` and :data:`QUIET_PLANT` less what ``--set`` gives."""
    return {name: value for name, value in {**ROBOT_LAYOUT, **QUIET_PLANT}.items()
            if name not in RUN_PARAMETERS}


def layout_words() -> str:
    """Return where the drives and the control loop run, as the runs have them."""
    values = {**ROBOT_LAYOUT, **RUN_PARAMETERS}
    drives = {LOCAL_BUS: 'drives in sim_node', 'virtual': 'embedded simulator'}.get(
        values['can_interface'], f'drives on {values["can_interface"]}')
    loop = 'control loop in its own process' if str(values['control_process']) == 'true' \
        else 'control loop in bringup'
    readers = {**QUIET_PLANT, **RUN_PARAMETERS}
    return (f'bringup, {drives}, {loop}, imu {float(readers["imu_rate"]):g} Hz, ground truth '
            f'{float(readers["ground_truth_rate"]):g} Hz')


def excite_on_plant(bag: Path, duration: float, overrides: dict[str, object],
                    workdir: Path) -> None:
    """One run of the suite on the plant, with ``overrides`` over the shared file."""
    wait_for_quiet()
    lease = DomainLease()
    env = _env(lease.domain_id)
    workdir.mkdir(parents=True, exist_ok=True)
    suite = Suite(Layout.ONE_PROCESS, env,
                  {**layout_parameters(), 'plant_params_file': str(PLANT_FILE), **overrides},
                  workdir)
    try:
        result = subprocess.run(
            [str(VENV_BIN / 'identify'), 'excite', '--duration', str(duration), '--output',
             str(bag), '--accel-share', str(EXCITE_ACCEL_SHARE), '--ros-args', '--params-file',
             str(shared_config_path()), '-p',
             f'excite_start_timeout:={yaml_float(EXCITE_START_TIMEOUT)}'],
            env=env, cwd=REPO, capture_output=True, text=True,
            timeout=EXCITE_START_TIMEOUT + duration + EXCITE_TIMEOUT_MARGIN)
        (workdir / 'excite.out').write_text(result.stdout + result.stderr)
        if result.returncode != 0:
            print(suite.output_tail())
            raise RuntimeError(f'identify excite failed ({result.returncode}):\n'
                               f'{result.stdout}{result.stderr}')
    finally:
        suite.stop()
        lease.release()


def _held(stamps: np.ndarray, source_stamps: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Return the value of ``values`` in force at each of ``stamps`` (the latest not after)."""
    index = np.searchsorted(source_stamps, stamps, side='right') - 1
    held = values[np.clip(index, 0, None)]
    held[index < 0] = np.nan
    return held


def drive_units() -> tuple[DriveUnits, tuple[int, ...]]:
    """Return the drives' units and node ids, as the suite's shared file gives the driver."""
    values = yaml.safe_load(shared_config_path().read_text())['/**']['ros__parameters']
    units = DriveUnits(values['encoder_increments_per_rev'], values['gear_ratio'],
                       values['rated_torque'])
    return units, tuple(values['node_ids'])


def tracking_figures(bag: Path, model: PlatformModel, can_log: Path,
                     cutoff: float = zero_phase.DEFAULT_CUTOFF) -> dict[str, float]:
    """Return a run's errors (:func:`errors_of`), its rate and its SYNC periods' regularity.

    The errors are of both rollers, from the run's first setpoint on, the velocity demand
    the target each drive took at the SYNC before each sample, from the run's CAN log
    (:mod:`benchmarks.drive_lines`): a command that came after its SYNC is not counted as
    the model's tracking error; ``joint_rate`` is the rate at which /joint_states came,
    which shows whether the suite kept up with its control_rate on this machine; of its SYNC
    periods (on the bus, from the CAN log), ``jittered_share`` is the share more than
    :data:`JITTER_LIMIT` off their median, and ``longest_period`` and ``median_period`` [s]
    are what they say.
    """
    joints = read_joint_states(bag).samples
    setpoints = read_joint_states(bag, '/roller_setpoints', require_effort=False).samples
    feedforward = read_joint_states(bag, '/feedforward_torque', require_effort=False).samples
    moving = joints.stamps_ns >= setpoints.stamps_ns[0]
    run = JointSamples(joints.stamps_ns[moving], joints.positions[moving],
                       joints.velocities[moving], joints.efforts[moving])
    span = (run.stamps_ns[-1] - run.stamps_ns[0]) * 1e-9
    # A starved run's bag can be too sparse for the fit's cut-off: half its Nyquist rate
    # then (the joint_states rate printed beside the figures shows such a run).
    rate = len(run.stamps_ns) / span
    units, node_ids = drive_units()
    lines = drive_lines(can_log, run, setpoints, units, node_ids, JITTER_LIMIT,
                        interpolating(_plant_values()))
    figures = errors_of(run, lines.demand, after_broken(lines.broken), feedforward, model,
                        min(cutoff, rate / 4.0))
    # The SYNCs on the bus, where the drives met them: a sample lost on its way to the bag
    # (a feedback set the drives completed after the next SYNC) is no missed SYNC.
    syncs = lines.syncs[(lines.syncs >= run.stamps_ns[0] * 1e-9)
                        & (lines.syncs <= run.stamps_ns[-1] * 1e-9)]
    periods = np.diff(syncs)
    return {**figures, 'joint_rate': float(rate),
            'jittered_share': jittered_share(syncs * 1e9),
            'longest_period': float(periods.max()), 'median_period': float(np.median(periods))}


def jittered_share(stamps: np.ndarray) -> float:
    """Return the share of the SYNC periods between ``stamps`` [ns] off their median.

    Off by more than :data:`JITTER_LIMIT`.
    """
    return float(np.mean(periods_off(stamps, JITTER_LIMIT)))


def errors_of(joints: JointSamples, demand: np.ndarray, disturbed: np.ndarray,
              feedforward: JointSamples, model: PlatformModel, cutoff: float
              ) -> dict[str, float]:
    """Return the RMS of three errors of a run.

    - ``velocity_rms`` [rad/s]: the drives' velocity ``demand`` at each joint sample (one
      column per roller; NaN: unknown) − measured; ``velocity_rms_in_time`` the same
      without the samples ``disturbed`` marks, whose number is ``disturbed``;
    - ``torque_rms`` [N·m]: measured torque − what ``model`` (the one the run used)
      predicts from the measured motion, both filtered alike as the fit does;
    - ``feedforward_rms`` [N·m]: measured torque − the feedforward in force, raw: that is
      the torque the drives' velocity loops add, which also answers the setpoint steps
      and the feedforward's timing, whatever the model.
    """
    t = joints.stamps_ns
    speed_error = demand - joints.velocities
    loop_torque = joints.efforts - _held(t, feedforward.stamps_ns, feedforward.efforts)
    keep = np.all(np.isfinite(speed_error), axis=1) & np.all(np.isfinite(loop_torque), axis=1)
    in_time = keep & ~disturbed
    regressor = Regressor(model.kinematics)
    _, rows, torques = stacked(regressor, prepare(joints, cutoff))
    prediction_error = torques - rows @ regressor.parameters_of(model)
    return {
        'velocity_rms': float(np.sqrt(np.mean(speed_error[keep] ** 2))),
        'velocity_rms_in_time': float(np.sqrt(np.mean(speed_error[in_time] ** 2))),
        'disturbed': int(np.count_nonzero(keep & ~in_time)),
        'torque_rms': float(np.sqrt(np.mean(prediction_error ** 2))),
        'feedforward_rms': float(np.sqrt(np.mean(loop_torque[keep] ** 2))),
        'samples': int(np.count_nonzero(keep)),
    }


def after_broken(broken: np.ndarray) -> np.ndarray:
    """Return which samples end a broken SYNC period or one of the :data:`RECOVERY_PERIODS` after.

    The drives' line was then not the excitation's (:mod:`benchmarks.drive_lines`), and
    their velocity loops still answer it for a few periods, whatever the model.
    """
    disturbed = broken.copy()
    for shift in range(1, RECOVERY_PERIODS + 1):
        disturbed[shift:] |= broken[:-shift]
    return disturbed


def interpolating(values: dict[str, object]) -> bool:
    """Return whether the parameters have the drives interpolate (cyclic synchronous velocity)."""
    return cia402.VELOCITY_MODES[values['velocity_mode']] == cia402.CYCLIC_SYNC_VELOCITY_MODE


def lockstep_figures(model: PlatformModel, duration: float, interpolate: bool,
                     late_every: int = 0, compose: bool = True, one_per_sync: bool = True
                     ) -> dict[str, float]:
    """Return the errors of the run of :func:`excite_on_plant` without its scheduler.

    The same excitation, plant and drive velocity loops (1 ms steps, as the embedded
    simulator integrates), and dynamics_node's :class:`SetpointFeedforward` with ``model``,
    advanced in lockstep, so no stalled thread delays a setpoint or a sample. Its errors are
    what the model and the drive loop make of the excitation, on any machine.

    As in the suite, one setpoint per SYNC period (``identify excite`` commands once per
    SYNC), taken by the drives at the next SYNC. ``interpolate``: the drives run
    cyclic synchronous velocity, a line to each target over the SYNC period (the emulated
    firmware's :class:`TargetRamp`), with the feedforward of that line; else profile
    velocity, each target a step, with the feedforward of the shared file's filter.

    ``late_every``: one setpoint in so many comes a period late, just before the next one
    (a command the scheduler delayed): the SYNC between holds its target. With
    ``one_per_sync`` the next takes the late one and each later setpoint a period late, as
    the driver gives them (:meth:`~omniball_driver.controller.line_torques.LineTorques.
    due`); without, it runs through both, as the driver did before. The torque offset each
    SYNC takes is then, with ``compose``, the one the driver composes for the line the
    drives really draw (:class:`~omniball_driver.controller.line_torques.LineTorques`);
    without, the newest line torque, as the driver sent before it had hold torques. The
    velocity demand at each sample is the target its drives took at the SYNC before, as
    the suite's runs measure it.
    """
    values = _plant_values()
    kinematics = RollerKinematics(values['roller_radius'], values['roller_angle'])
    excitation = Excitation(duration, Limits(values['max_linear_speed'],
                                             values['max_linear_accel'],
                                             values['max_roller_speed'], EXCITE_MARGIN),
                            PlatformParameters.from_values(values), kinematics,
                            accel_share=EXCITE_ACCEL_SHARE)
    simulator = PlatformSimulator(simulator_config_from(values))
    period = 1.0 / values['control_rate']
    feedforward = SetpointFeedforward(model, 0.0, period) if interpolate else \
        SetpointFeedforward(model, PROFILE_VELOCITY_FILTER)
    ramps = (TargetRamp(), TargetRamp())
    # The driver clamps the torque offset to the drives' peak (units.py): so does this.
    peak = DEFAULT_TORQUE_OFFSET_LIMIT / 1000.0 * values['rated_torque'] * values['gear_ratio']
    steps = round(excitation.total / LOCKSTEP_STEP)
    sync = round(period / LOCKSTEP_STEP)
    # The setpoint of a SYNC period is sent this long after its SYNC (the chain's latency).
    setpoint_phase = sync // 3
    taken_speeds, taken_torque = np.zeros(2), np.zeros(2)
    demand = np.zeros(2)
    setpoints, samples, taken = {}, [], []
    lines = (LineTorques(), LineTorques())
    newest_stamp = taken_stamp = late = None

    def deliver(stamp: int, setpoint: np.ndarray) -> None:
        nonlocal newest_stamp
        result = feedforward.update(stamp, tuple(setpoint), 0.0)
        newest_stamp = stamp
        torque = np.clip(result.torque, -peak, peak)
        for axis, axis_lines in enumerate(lines):
            axis_lines.setpoint(stamp, float(setpoint[axis]))
            axis_lines.torque(stamp, line=float(torque[axis]),
                              hold=float(np.clip(result.hold_torque[axis], -peak, peak)))
        setpoints[stamp] = (setpoint, torque)

    for k in range(steps):
        stamp = k * round(LOCKSTEP_STEP * 1e9)
        if k % sync == setpoint_phase:
            setpoint = kinematics.roller_speeds(excitation.velocity(k * LOCKSTEP_STEP))
            if late_every and (k // sync) % late_every == late_every - 1:
                late = setpoint
            else:
                if late is not None:                  # the late one, a step before this one
                    deliver(stamp - round(LOCKSTEP_STEP * 1e9), late)
                    late = None
                deliver(stamp, setpoint)
        if k % sync == 0:
            # SYNC: the drives sample their feedback, then take the RPDOs received since.
            gear = values['gear_ratio']
            samples.append((stamp, simulator.roller_angles.copy(),
                            simulator.roller_speeds.copy(),
                            np.array([simulator.motor_state(a).torque * gear
                                      for a in range(2)])))
            taken.append(taken_speeds)
            stamp_taken = newest_stamp
            due = lines[0].due(taken_stamp, newest_stamp) if interpolate and one_per_sync \
                else None
            if due is not None:
                stamp_taken = due[0]
            if stamp_taken is not None:
                taken_speeds, taken_torque = setpoints[stamp_taken]
            if compose and interpolate:
                composed = [axis_lines.offset(taken_stamp, stamp_taken)
                            for axis_lines in lines]
                if None not in composed:
                    taken_torque = np.clip(composed, -peak, peak)
            taken_stamp = stamp_taken
        if interpolate:
            demand = np.array([ramp.demand(d, w, period, LOCKSTEP_STEP)
                               for ramp, d, w in zip(ramps, demand, taken_speeds)])
        else:
            demand = taken_speeds
        simulator.set_roller_speed_targets(*demand, tuple(taken_torque))
        simulator.step(LOCKSTEP_STEP)
    stamps = np.array(list(setpoints))
    nothing = np.full((len(stamps), 2), np.nan)
    joints = JointSamples(*(np.array([s[i] for s in samples]) for i in range(4)))
    # A target taken at SYNC n is reached at SYNC n + 1 when interpolated, at once stepped.
    if interpolate:
        demand = np.array(taken)
    else:
        demand = _held(joints.stamps_ns, stamps,
                       np.array([setpoint for setpoint, _ in setpoints.values()]))
    return errors_of(joints, demand, np.zeros(len(joints.stamps_ns), dtype=bool),
                     JointSamples(stamps, nothing, nothing,
                                  np.array([torque for _, torque in setpoints.values()])),
                     model, zero_phase.DEFAULT_CUTOFF)


def model_from(path: Path, overrides: dict[str, object] | None = None) -> PlatformModel:
    """Return the model a parameter file (and overrides over it) gives the suite."""
    values = yaml.safe_load(path.read_text())['/**']['ros__parameters']
    values = {**values, **(overrides or {})}
    return PlatformModel(RollerKinematics(values['roller_radius'], values['roller_angle']),
                         PlatformParameters.from_values(values))


def _plant_values() -> dict[str, object]:
    """Return the suite's shared file with the plant file over it, as the simulator reads them."""
    shared = yaml.safe_load(shared_config_path().read_text())['/**']['ros__parameters']
    plant = yaml.safe_load(PLANT_FILE.read_text())['/**']['ros__parameters']
    return {**shared, **plant}


def plant_model() -> PlatformModel:
    """Return the simulator's plant as a model.

    The plant file over the suite's shared file, the rotor inertia reflected to the roller
    (gear² J_rotor added to I_W) as the simulator adds it.
    """
    values = _plant_values()
    reflected = values['gear_ratio'] ** 2 * values['motor_rotor_inertia']
    parameters = PlatformParameters.from_values(
        {**values, 'inertia_roller': values['inertia_roller'] + reflected})
    return PlatformModel(RollerKinematics(values['roller_radius'], values['roller_angle']),
                         parameters)


def plant_truth() -> dict[str, float]:
    """Return the identifiable quantities of the simulator's plant (:func:`plant_model`)."""
    model = plant_model()
    parameters = model.parameters
    return {'roller_inertia': float(model.inertia_matrix[0, 0]),
            'rolling_force': parameters.rolling_resistance * model.total_mass * 9.80665,
            'viscous_friction': parameters.roller_viscous_friction,
            'coulomb_friction': parameters.roller_coulomb_friction}


def disturbance(figures: dict[str, float]) -> float:
    """Return how far the machine disturbed a run: at most 1 where it was left to the suite.

    The largest of its share of SYNC periods off by :data:`JITTER_LIMIT` and of samples
    after a broken period, each over :data:`UNDISTURBED_SHARE`, and of its longest SYNC
    period in median periods over :data:`STALL_PERIODS`.
    """
    return max(figures['jittered_share'] / UNDISTURBED_SHARE,
               figures['disturbed'] / figures['samples'] / UNDISTURBED_SHARE,
               figures['longest_period'] / figures['median_period'] / STALL_PERIODS)


def regularity(figures: dict[str, float]) -> str:
    """Return a run's SYNC regularity as :func:`disturbance` judges it, in words."""
    return (f'{100 * figures["jittered_share"]:.1f} % of its SYNC periods more than '
            f'{JITTER_LIMIT * 1e3:g} ms off, '
            f'{100 * figures["disturbed"] / figures["samples"]:.1f} % of its samples after a '
            f'broken period, its longest period on the bus {figures["longest_period"] * 1e3:.1f} '
            'ms')


def measured_run(name: str, bag: Path, duration: float, overrides: dict[str, object],
                 workdir: Path, model: PlatformModel) -> dict[str, object]:
    """Return the figures of one run on the plant (:func:`tracking_figures`), and its bag.

    A run the machine disturbed (:func:`disturbance` over 1) is run again, up to
    :data:`RUN_ATTEMPTS` in all, each attempt said; the least disturbed one counts, and
    ``attempts`` lists every attempt's disturbance.
    """
    attempts = []
    for attempt in range(1, RUN_ATTEMPTS + 1):
        path = bag if attempt == 1 else bag.with_name(f'{bag.stem}-{attempt}{bag.suffix}')
        if path.exists():
            subprocess.run(['rm', '-r', str(path)], check=True)
        attempt_dir = workdir / f'{name}-{attempt}'
        can_log = attempt_dir / 'can.log'
        excite_on_plant(path, duration, {**overrides, 'can_log_file': str(can_log)},
                        attempt_dir)
        figures = {**tracking_figures(path, model, can_log), 'bag': str(path)}
        attempts.append(figures)
        if disturbance(figures) <= 1.0:
            break
        print(f'[identify] the {name} run was disturbed: {regularity(figures)} (limits '
              f'{100 * UNDISTURBED_SHARE:g} %, {STALL_PERIODS:g} periods): what else ran on '
              'this machine, not the model' +
              ('; running it again' if attempt < RUN_ATTEMPTS else ''), flush=True)
    chosen = min(attempts, key=disturbance)
    return {**chosen, 'attempts': [round(disturbance(a), 2) for a in attempts]}


def round_trip(duration: float, workdir: Path, other_mode: bool = False
               ) -> dict[str, object]:
    """Run steps 1-5 of the module docstring; print as it goes, return the figures.

    ``other_mode`` adds the lockstep run with the drives in the other velocity mode.
    """
    workdir.mkdir(parents=True, exist_ok=True)
    identified = workdir / 'identified.yaml'
    shared = shared_config_path()
    plant_values = _plant_values()
    print(f'[identify] run 1: configured model on the plant {PLANT_FILE.name}, '
          f'{duration:.0f} s excitation', flush=True)
    configured = measured_run('configured', workdir / 'configured.bag', duration, {},
                              workdir, model_from(shared))
    fit = subprocess.run([str(VENV_BIN / 'identify'), 'fit', configured['bag'], '--mass',
                          str(PLANT_MASS), '--output', str(identified), '--report',
                          str(workdir / 'report'), '--params-file', str(shared)],
                         capture_output=True, text=True, cwd=REPO)
    print(fit.stdout + fit.stderr, flush=True)
    if fit.returncode != 0:
        raise RuntimeError(f'identify fit failed ({fit.returncode})')
    truth = plant_truth()
    print('[identify] plant (true) values: ' + ', '.join(
        f'{name} {value:.5g}' for name, value in truth.items()))
    values = yaml.safe_load(identified.read_text())['/**']['ros__parameters']
    print(f'[identify] run 2: identified model ({identified}) on the same plant', flush=True)
    # As `-p name:=value`, which ROS 2 reads as YAML: a float keeps its point.
    overrides = {name: yaml_float(value) if isinstance(value, float) else value
                 for name, value in values.items()}
    models = {'configured': model_from(shared), 'identified': model_from(shared, values)}
    figures = {'configured': configured,
               'identified': measured_run('identified', workdir / 'identified.bag', duration,
                                          overrides, workdir, models['identified'])}
    print_figures(f'the suite on the simulator ({layout_words()}), as recorded', figures)
    rate = plant_values['control_rate']
    for name, run in figures.items():
        if run['joint_rate'] < STARVED_SHARE * rate:
            print(f'[identify] the {name} run sent joint_states at {run["joint_rate"]:.0f} Hz '
                  f'of {rate:g}: the suite did not keep up on this machine, and its '
                  'velocity figure measures the delays, not the model')
    print('[identify] the same excitation, plant, drive loops and feedforward in lockstep '
          '(no scheduler; a minute or two):', flush=True)
    interpolate = interpolating(plant_values)
    lockstep = {name: lockstep_figures(model, duration, interpolate)
                for name, model in {**models, 'plant': plant_model()}.items()}
    print_figures(f'lockstep, a setpoint each {rate:g} Hz SYNC, {plant_values["velocity_mode"]}',
                  lockstep)
    # The model the fit aims at: what no fit can better on this reference.
    print_figures('lockstep, the same, with the plant\'s own parameters as "identified"',
                  {'configured': lockstep['configured'], 'identified': lockstep['plant']})
    if other_mode:
        steps = {name: lockstep_figures(model, duration, not interpolate)
                 for name, model in {**models, 'plant': plant_model()}.items()}
        other = 'profile_velocity' if interpolate else 'cyclic_sync_velocity'
        print_figures(f'lockstep, the drives in {other}', steps)
        print_figures(f'lockstep in {other}, the plant\'s own parameters as "identified"',
                      {'configured': steps['configured'], 'identified': steps['plant']})
    c, i = figures['configured'], figures['identified']
    halved = i['velocity_rms'] <= 0.5 * c['velocity_rms'] and \
        i['torque_rms'] <= 0.5 * c['torque_rms']
    print(f'[identify] both halved on the suite: {"yes" if halved else "NO"}')
    for name, run in figures.items():
        if disturbance(run) > 1.0:
            print(f'[identify] every {name} attempt was disturbed (the least '
                  f'{disturbance(run):.2f}): this machine left the suite no quiet run, and '
                  'its velocity figure measures the machine; run it again when the machine '
                  'is quieter')
    return {'truth': truth, 'figures': figures, 'lockstep': lockstep,
            'halved': halved, 'fit_output': fit.stdout}


def print_figures(title: str, figures: dict[str, dict[str, float]]) -> None:
    """Both runs' figures side by side, with identified / configured."""
    c, i = figures['configured'], figures['identified']
    print(f'{title}\n{"":<44}{"configured":>12}{"identified":>12}{"ratio":>8}')
    for key, label, unit in (('velocity_rms', 'velocity tracking error RMS', 'rad/s'),
                             ('torque_rms', 'torque prediction error RMS (model)', 'N*m'),
                             ('feedforward_rms', 'measured − feedforward RMS (loop)', 'N*m')):
        print(f'{label + " [" + unit + "]":<44}{c[key]:>12.4f}{i[key]:>12.4f}'
              f'{i[key] / c[key]:>8.2f}')
    if 'joint_rate' in c:
        print(f'{"joint_states rate [Hz]":<44}{c["joint_rate"]:>12.0f}'
              f'{i["joint_rate"]:>12.0f}')
        label = 'velocity RMS, SYNC periods kept in time'
        print(f'{label + " [rad/s]":<44}{c["velocity_rms_in_time"]:>12.4f}'
              f'{i["velocity_rms_in_time"]:>12.4f}'
              f'{i["velocity_rms_in_time"] / c["velocity_rms_in_time"]:>8.2f}')
        print(f'{"samples after a broken SYNC period":<44}{c["disturbed"]:>12d}'
              f'{i["disturbed"]:>12d}')
        label = f'SYNC periods on the bus over {JITTER_LIMIT * 1e3:g} ms off [%]'
        print(f'{label:<44}{100 * c["jittered_share"]:>12.1f}'
              f'{100 * i["jittered_share"]:>12.1f}')
        print(f'{"longest SYNC period on the bus [ms]":<44}{1e3 * c["longest_period"]:>12.1f}'
              f'{1e3 * i["longest_period"]:>12.1f}')
        # Each column at least 12 wide, a space apart even when three attempts overflow it.
        print(f'{"disturbance of each attempt (limit 1)":<43}'
              f' {" ".join(f"{a:.2f}" for a in c["attempts"]):>11}'
              f' {" ".join(f"{a:.2f}" for a in i["attempts"]):>11}')
    print(flush=True)


def fit_speed(workdir: Path, minutes: float = 10.0, rate: float = 100.0) -> dict[str, float]:
    """Return the seconds and peak memory of ``identify fit``, in a process of its own.

    The fit is on a bag of ``minutes`` at ``rate``, written by rosbags (MCAP) from the model's
    inverse dynamics.
    """
    bag = workdir / f'fit_speed_{minutes:g}min.bag'
    if not bag.exists():
        _write_speed_bag(bag, minutes, rate)
    started = time.monotonic()
    result = subprocess.run([str(VENV_BIN / 'identify'), 'fit', str(bag)],
                            capture_output=True, text=True)
    seconds = time.monotonic() - started
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    if result.returncode != 0:
        raise RuntimeError(result.stdout + result.stderr)
    return {'seconds': seconds, 'peak_rss_mib': usage.ru_maxrss / 1024.0,
            'messages': int(minutes * 60 * rate)}


def _write_speed_bag(bag: Path, minutes: float, rate: float) -> None:
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    from omniball_dynamics.identification.excitation import Excitation, Limits
    store = get_typestore(Stores.ROS2_JAZZY)
    joint_state = store.types['sensor_msgs/msg/JointState']
    header, stamp = store.types['std_msgs/msg/Header'], store.types['builtin_interfaces/msg/Time']
    kinematics = RollerKinematics(0.025, math.pi / 4)
    plant = PlatformModel(kinematics, PlatformParameters.table1(
        roller_viscous_friction=0.001, roller_coulomb_friction=0.04))
    duration = minutes * 60.0
    t = np.arange(int(duration * rate)) / rate
    excitation = Excitation(duration, Limits(3.0, 2.0, 150.0, 0.3), PlatformParameters(),
                            kinematics)
    w = kinematics.roller_speeds(excitation.velocity(t))
    dw = np.gradient(w, 1.0 / rate, axis=0)
    tau = np.array([plant.inverse_dynamics(a, b) for a, b in zip(w, dw)])
    tau += np.random.default_rng(0).normal(0.0, 0.02, tau.shape)
    position = np.cumsum(w, axis=0) / rate
    with Writer(bag, version=8, storage_plugin=StoragePlugin.MCAP) as writer:
        connection = writer.add_connection('/joint_states', joint_state.__msgtype__,
                                           typestore=store)
        for k in range(len(t)):
            ns = 1_700_000_000_000_000_000 + int(round(t[k] * 1e9))
            msg = joint_state(header=header(stamp=stamp(sec=ns // 10**9, nanosec=ns % 10**9),
                                            frame_id=''),
                              name=['roller_1_joint', 'roller_2_joint'],
                              position=position[k], velocity=w[k], effort=tau[k])
            writer.write(connection, ns, store.serialize_cdr(msg, joint_state.__msgtype__))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--duration', type=float, default=90.0, help='[s] per excitation')
    parser.add_argument('--workdir', type=Path, default=REPO / 'out' / 'identify')
    parser.add_argument('--other-mode', action='store_true',
                        help='also the lockstep run with the drives in the other velocity mode')
    parser.add_argument('--fit-speed', action='store_true',
                        help='only time the fit of a 10-minute 100 Hz bag')
    add_run_parameter_option(parser)
    options = parser.parse_args()
    take_run_parameters(parser, options.set)
    if options.fit_speed:
        options.workdir.mkdir(parents=True, exist_ok=True)
        speed = fit_speed(options.workdir)
        print(f'identify fit, 10 min at 100 Hz ({speed["messages"]} messages): '
              f'{speed["seconds"]:.1f} s, peak RSS {speed["peak_rss_mib"]:.0f} MiB')
        return 0
    result = round_trip(options.duration, options.workdir, options.other_mode)
    return 0 if result['halved'] else 1


if __name__ == '__main__':
    sys.exit(main())

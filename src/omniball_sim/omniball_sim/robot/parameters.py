"""The simulator's parameters as one table, and the configuration built from their values.

``sim_node`` declares :data:`SIM_NODE_PARAMETERS`; a node that embeds the simulator (the
driver's fallback) declares the geometry, platform, drive-train and bus parameters it has
anyway, :data:`DRIVE_EDS_PARAMETER` and :data:`SIMULATOR_ONLY_PARAMETERS`, and builds the
same configuration with :func:`simulator_config_from` (a missing name keeps its default).

The plant may differ from the model the rest of the suite is given: ``plant_params_file``
names a parameter file (``/**:`` ``ros__parameters``, as ``--params-file`` takes) whose
platform values the simulated robot takes instead of the node's own, so that dynamics_node
can run its feedforward on a model that is wrong, as on a real robot. Empty, the default,
the plant is the suite's one configuration.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace
from pathlib import Path

import yaml

from omniball_common.package_files import shipped_file
from omniball_common.parameter_spec import (CAN_BUS_PARAMETERS, DRIVE_TRAIN_PARAMETERS,
                                            FRAME_PARAMETERS, GEOMETRY_PARAMETERS, NODE_IDS,
                                            ParameterSpec, Value, defaults)
from omniball_dynamics.platform_model import (PLATFORM_PARAMETERS, PlatformParameters,
                                              reason_invalid)

from omniball_sim.firmware.eds_files import (GENERIC, SHIPPED_DICTIONARIES, DriveEdsError,
                                             eds_paths_for)
from omniball_sim.physics.dc_motor import MOTOR_PARAMETERS, motor_parameters_from
from omniball_sim.physics.simulator_records import SimulatorConfig
from omniball_sim.physics.velocity_loop import (VELOCITY_LOOP_PARAMETERS,
                                                velocity_loop_parameters_from)

#: The emulated robot has two drives (rollers 1 and 2).
DRIVE_COUNT = NODE_IDS.length


@dataclass(frozen=True)
class DriveEdsSpec(ParameterSpec):
    """``drive_eds``: a string array with none, one or one entry per drive.

    Each entry is a shipped dictionary's name or the path of a file
    (:func:`omniball_sim.firmware.eds_files.eds_paths_for`).

    Whether the files describe drives a node can use is the node's to find: the driver's
    cross-check asks what its master needs, sim_node reports (and retries) a dictionary its
    emulated drives cannot run when it starts them. Loading them here would make the driver
    refuse real drives' dictionaries the emulator could not run.
    """

    def reason_invalid(self, value: Value) -> str | None:
        if not isinstance(value, list) or not all(isinstance(entry, str) for entry in value):
            return f'{value!r} is not a list of strings'
        try:
            eds_paths_for(value, DRIVE_COUNT)
        except DriveEdsError as error:
            return str(error)
        return None


DRIVE_EDS_PARAMETER = DriveEdsSpec(
    'drive_eds', [GENERIC],
    'the drives\' EDS or DCF: one entry for every drive or one per node id; a path, or a '
    f'dictionary shipped with omniball_sim ({", ".join(SHIPPED_DICTIONARIES)}); {GENERIC}: '
    'the generic CiA 402 dictionary')


#: The plant omniball_sim ships (config/): Table 1's 15 kg with drive-train friction.
TABLE1_FRICTION_PLANT = 'plant_table1_friction.yaml'


def shipped_config_file(name: str) -> Path:
    """share/omniball_sim/config/``name``, installed or beside the sources."""
    return shipped_file('omniball_sim', f'config/{name}', Path(__file__).resolve().parents[2])


class PlantFileError(ValueError):
    """A ``plant_params_file`` the plant cannot take, with the reason."""


_PLATFORM_SPECS = {spec.name: spec for spec in PLATFORM_PARAMETERS}


def plant_overrides(path: str) -> dict[str, Value]:
    """Return the platform values of a plant parameter file, each checked against its spec.

    The file is a ROS 2 parameter file with one ``/**:`` section; of its ``ros__parameters``
    the names of :data:`PLATFORM_PARAMETERS` are taken, the others ignored, as every node
    ignores the parameters it does not declare (an ``identify fit`` output may also hold
    geometry). A relative path is taken from the working directory, as ``--params-file``.

    :raises PlantFileError: the file cannot be read, has no ``/**:`` ``ros__parameters``,
        names no platform parameter, or holds a value its spec or the model refuses.
    """
    try:
        document = yaml.safe_load(Path(path).read_text(encoding='utf-8'))
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as error:
        raise PlantFileError(f'plant_params_file {path!r}: {error}') from error
    section = document.get('/**') if isinstance(document, dict) else None
    values = section.get('ros__parameters') if isinstance(section, dict) else None
    if not isinstance(values, dict):
        raise PlantFileError(f'plant_params_file {path!r}: no "/**: ros__parameters:" section')
    taken = {}
    for name, value in values.items():
        spec = _PLATFORM_SPECS.get(name)
        if spec is None:
            continue
        if isinstance(spec.default, float) and isinstance(value, int) and \
                not isinstance(value, bool):
            value = float(value)   # `mass_platform: 14` in YAML means 14.0 kg
        if type(value) is not type(spec.default):
            raise PlantFileError(f'plant_params_file {path!r}: {name} must be a '
                                 f'{type(spec.default).__name__}, got {value!r}')
        reason = spec.reason_invalid(value)
        if reason:
            raise PlantFileError(f'plant_params_file {path!r}: {name}: {reason}')
        taken[name] = value
    if not taken:
        raise PlantFileError(f'plant_params_file {path!r} names no platform parameter '
                             f'({", ".join(_PLATFORM_SPECS)})')
    reason = reason_invalid(replace(PlatformParameters(), **taken))
    if reason:
        raise PlantFileError(f'plant_params_file {path!r}: {reason}')
    return taken


@dataclass(frozen=True)
class PlantParamsFileSpec(ParameterSpec):
    """``plant_params_file``: '' or a file :func:`plant_overrides` takes.

    The file is read when the value is set, so a bad one is refused with its reason at start
    (the plant then stays the suite's model) and at ``ros2 param set``.
    """

    def reason_invalid(self, value: Value) -> str | None:
        if not isinstance(value, str):
            return f'{value!r} is not a path'
        if not value:
            return None
        try:
            plant_overrides(value)
        except PlantFileError as error:
            return str(error)
        return None


PLANT_PARAMS_FILE = PlantParamsFileSpec(
    'plant_params_file', '',
    'parameter file (/**: ros__parameters) whose platform values the simulated robot takes '
    'instead of these, so the plant differs from the model dynamics_node is given; '
    'empty: the same configuration', 'path')

#: What only the simulator needs: the motors, the drives' velocity loop, and the plant file.
SIMULATOR_ONLY_PARAMETERS: tuple[ParameterSpec, ...] = (MOTOR_PARAMETERS +
                                                        VELOCITY_LOOP_PARAMETERS +
                                                        (PLANT_PARAMS_FILE,))

#: Everything the physics reads.
PHYSICS_PARAMETERS: tuple[ParameterSpec, ...] = (GEOMETRY_PARAMETERS + PLATFORM_PARAMETERS +
                                                 DRIVE_TRAIN_PARAMETERS +
                                                 SIMULATOR_ONLY_PARAMETERS)

#: sim_node: the bus, the physics, and the ground-truth output.
SIM_NODE_PARAMETERS: tuple[ParameterSpec, ...] = CAN_BUS_PARAMETERS + (
    DRIVE_EDS_PARAMETER,
    ParameterSpec('ground_truth_rate', 50.0, 'rate of sim/ground_truth', 'Hz', 1.0, 1000.0,
                  runtime=True),
) + FRAME_PARAMETERS + PHYSICS_PARAMETERS

#: The names VirtualRobot.set_platform takes while the robot runs.
PLATFORM_NAMES = frozenset(spec.name for spec in PLATFORM_PARAMETERS)


def simulator_config_from(values: dict[str, object]) -> SimulatorConfig:
    """Return the SimulatorConfig of parameter values named as in :data:`PHYSICS_PARAMETERS`.

    The platform values of a ``plant_params_file`` win over those given beside it (also when
    these change at run time: the plant's floor is then the file's where the file sets it).

    :raises PlantFileError: the plant file has become unreadable since it was set.
    """
    merged = defaults(PHYSICS_PARAMETERS)
    merged.update(values)
    if merged[PLANT_PARAMS_FILE.name]:
        merged.update(plant_overrides(str(merged[PLANT_PARAMS_FILE.name])))
    platform_names = {f.name for f in fields(PlatformParameters)}
    return SimulatorConfig(
        gear_ratio=float(merged['gear_ratio']),
        encoder_increments_per_rev=int(merged['encoder_increments_per_rev']),
        rated_torque=float(merged['rated_torque']),
        roller_radius=float(merged['roller_radius']),
        roller_angle=float(merged['roller_angle']),
        platform=PlatformParameters.from_values(
            {name: value for name, value in merged.items() if name in platform_names}),
        motor=motor_parameters_from(merged),
        velocity_loop=velocity_loop_parameters_from(merged))

"""ROS 2 parameter files: the configured model read from one, the identified one written.

A written file has one ``/**:`` section, so ``--params-file`` gives it to every omniball
node under any name and namespace; each node takes the parameters it declares (all of these
are the model's, DESIGN §1) and ignores the rest.
"""

from __future__ import annotations

import math
from dataclasses import fields
from pathlib import Path

import yaml

from omniball_common.parameter_spec import GEOMETRY_PARAMETERS, Value, defaults
from omniball_dynamics.identification.errors import IdentificationError
from omniball_dynamics.platform_model import PLATFORM_PARAMETERS, PlatformParameters
from omniball_kinematics.roller_kinematics import KinematicsError, RollerKinematics

_UNITS = {spec.name: spec.unit for spec in GEOMETRY_PARAMETERS + PLATFORM_PARAMETERS}


def configured_values(path: str | Path | None) -> dict[str, Value]:
    """Geometry and platform values: the defaults, with those of ``path`` over them.

    Every ``ros__parameters`` section of the file is taken, ``/**`` first and then the
    node sections, as a node named in them would see it.

    :raises IdentificationError: the file cannot be read or has no parameters.
    """
    values = defaults(GEOMETRY_PARAMETERS + PLATFORM_PARAMETERS)
    if path is None:
        return values
    try:
        document = yaml.safe_load(Path(path).read_text(encoding='utf-8'))
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as error:
        raise IdentificationError(f'--params-file {path}: {error}') from error
    sections = []
    if isinstance(document, dict):
        ordered = sorted(document.items(), key=lambda item: item[0] != '/**')
        sections = [section['ros__parameters'] for _, section in ordered
                    if isinstance(section, dict) and
                    isinstance(section.get('ros__parameters'), dict)]
    if not sections:
        raise IdentificationError(f'--params-file {path}: no ros__parameters section')
    for section in sections:
        for name, value in section.items():
            if name in values:
                values[name] = float(value) if isinstance(values[name], float) and \
                    isinstance(value, int) and not isinstance(value, bool) else value
    return values


def configured_model_inputs(values: dict[str, Value]
                            ) -> tuple[RollerKinematics, PlatformParameters]:
    """Return the kinematics and platform parameters named by ``values``.

    :raises IdentificationError: a geometry that gives no roller Jacobian.
    """
    try:
        kinematics = RollerKinematics(values['roller_radius'], values['roller_angle'])
    except KinematicsError as error:
        raise IdentificationError(str(error)) from error
    return kinematics, PlatformParameters.from_values(values)


def yaml_float(value: float) -> str:
    """Format ``value`` as a YAML 1.1 float.

    PyYAML and ROS 2's parameter parser take ``5e-05`` for a string, so the mantissa always
    has a point (``5.0e-05``).
    """
    text = repr(value)
    mantissa, _, exponent = text.partition('e')
    if exponent and '.' not in mantissa:
        return f'{mantissa}.0e{exponent}'
    return text


def write_parameter_file(path: str | Path, kinematics: RollerKinematics,
                         parameters: PlatformParameters, header: list[str]) -> None:
    """Write the geometry and every platform parameter as a ``/**:`` parameter file.

    :param header: comment lines put first (what was identified, from which bag).
    """
    lines = [f'# {line}' if line else '#' for line in header]
    lines += ['/**:', '  ros__parameters:']
    entries: list[tuple[str, Value]] = [
        ('roller_radius', kinematics.roller_radius),
        ('roller_angle', kinematics.roller_angle),
        ('ball_radius', parameters.ball_radius)]
    entries += [(f.name, getattr(parameters, f.name)) for f in fields(parameters)
                if f.name != 'ball_radius']
    for name, value in entries:
        if isinstance(value, float):
            if not math.isfinite(value):
                raise IdentificationError(f'{name} is not finite: no parameter file written')
            text = yaml_float(value)
        else:
            text = str(value)
        unit = _UNITS.get(name, '')
        lines.append(f'    {name}: {text}' + (f'  # {unit}' if unit else ''))
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    temporary = target.with_name(target.name + '.partial')
    temporary.write_text('\n'.join(lines) + '\n', encoding='utf-8')
    temporary.replace(target)

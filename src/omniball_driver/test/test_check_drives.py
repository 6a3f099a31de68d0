"""check_drives run as a user runs it (its ``main`` with argv) on small EDS files written here.

The exit status is the tool's contract (its docstring, --help and the README): 0 every drive
can be driven, 1 one cannot, 2 the bus or a dictionary cannot be opened or an argument is
refused. Each test checks the status and that the message names what was wrong.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from canopen.objectdictionary.datatypes import (INTEGER8, INTEGER16, INTEGER32, UNSIGNED8,
                                                UNSIGNED16, UNSIGNED32)

from omniball_driver.tools.check_drives import main

# The objects of a drive the driver can run, with their CiA 402 / CiA 301 types: the six
# required ones, guarding for the master watch, torque offset and torque actual.
# index: (name, data type, access, PDO-mappable)
VARIABLES = {
    0x100C: ('Guard time', UNSIGNED16, 'rw', False),
    0x100D: ('Life time factor', UNSIGNED8, 'rw', False),
    0x6040: ('Controlword', UNSIGNED16, 'rw', True),
    0x6041: ('Statusword', UNSIGNED16, 'ro', True),
    0x6060: ('Modes of operation', INTEGER8, 'rw', False),
    0x6061: ('Modes of operation display', INTEGER8, 'ro', False),
    0x606C: ('Velocity actual value', INTEGER32, 'ro', True),
    0x6077: ('Torque actual value', INTEGER16, 'ro', True),
    0x60B2: ('Torque offset', INTEGER16, 'rw', True),
    0x60FF: ('Target velocity', INTEGER32, 'rw', True),
}
# PDO 1 each way: communication (COB-ID, transmission type) and a mapping of two entries.
RECORDS = {
    0x1400: ('RPDO1 communication', UNSIGNED32),
    0x1600: ('RPDO1 mapping', UNSIGNED32),
    0x1800: ('TPDO1 communication', UNSIGNED32),
    0x1A00: ('TPDO1 mapping', UNSIGNED32),
}


def write_eds(directory: Path, types: dict[int, int | str] | None = None) -> str:
    """Return a small EDS of the drive above; ``types`` replaces the DataType of some objects."""
    types = types or {}
    lines = ['[DeviceInfo]', 'ProductName=check_drives test drive', '']
    for index, (name, data_type, access, mappable) in VARIABLES.items():
        data_type = types.get(index, data_type)
        text = data_type if isinstance(data_type, str) else f'0x{data_type:04X}'
        lines += [f'[{index:04X}]', f'ParameterName={name}', 'ObjectType=0x7',
                  f'DataType={text}', f'AccessType={access}', f'PDOMapping={int(mappable)}', '']
    for index, (name, data_type) in RECORDS.items():
        lines += [f'[{index:04X}]', f'ParameterName={name}', 'ObjectType=0x9', 'SubNumber=3', '',
                  f'[{index:04X}sub0]', 'ParameterName=Highest sub-index supported',
                  'ObjectType=0x7', 'DataType=0x0005', 'AccessType=rw', 'DefaultValue=2', '']
        for subindex in (1, 2):
            lines += [f'[{index:04X}sub{subindex}]', f'ParameterName=Entry {subindex}',
                      'ObjectType=0x7', f'DataType=0x{data_type:04X}', 'AccessType=rw', '']
    path = directory / 'drive.eds'
    path.write_text('\n'.join(lines))
    return str(path)


def check_drives(capsys: pytest.CaptureFixture, *argv: str) -> tuple[int, str, str]:
    """Return the exit status, stdout and stderr, as the shell would see them."""
    try:
        status = main(list(argv))
    except SystemExit as exit_:   # argparse refuses by exiting
        status = exit_.code
    out, err = capsys.readouterr()
    return status, out, err


def test_check_succeeds_on_the_small_eds(tmp_path, capsys):
    # The baseline of every test below, each of which changes one thing in this file.
    status, out, err = check_drives(capsys, '--offline', '--node-ids', '1',
                                    '--eds', write_eds(tmp_path))
    assert status == 0, out + err
    assert '0x60FF target velocity: in the dictionary (32 bits)\n' in out
    assert '  verdict: can be driven\n1 of 1 drives can be driven' in out


@pytest.mark.parametrize('width', [INTEGER16, INTEGER32])
def test_check_succeeds_on_either_torque_width(tmp_path, capsys, width):
    # CiA 402 types 0x60B2 and 0x6077 INTEGER16; some drives have INTEGER32, which the
    # driver maps with the dictionary's length.
    eds = write_eds(tmp_path, {0x60B2: width, 0x6077: width})
    status, out, err = check_drives(capsys, '--offline', '--node-ids', '1', '--eds', eds)
    assert status == 0, out + err
    bits = 16 if width == INTEGER16 else 32
    assert f'0x60B2 torque offset: in the dictionary ({bits} bits)\n' in out


@pytest.mark.parametrize('index, data_type, problem', [
    # canopen's import reads a DataType above 0x1B that it cannot resolve as DOMAIN.
    (0x60FF, '0x7FFFFFFF', '0x60FF target velocity: data type DOMAIN (or one canopen does not '
                           'know); the driver needs INTEGER32'),
    # 32 bits, as the drive's, but no negative (reverse) velocity fits in it.
    (0x60FF, UNSIGNED32, '0x60FF target velocity: data type UNSIGNED32; the driver needs '
                         'INTEGER32'),
    (0x606C, UNSIGNED32, '0x606C velocity actual: data type UNSIGNED32; the driver needs '
                         'INTEGER32'),
    (0x6040, INTEGER16, '0x6040 controlword: data type INTEGER16; the driver needs '
                        'UNSIGNED16'),
    (0x6041, UNSIGNED32, '0x6041 statusword: data type UNSIGNED32; the driver needs '
                         'UNSIGNED16'),
    (0x6060, UNSIGNED8, '0x6060 modes of operation: data type UNSIGNED8; the driver needs '
                        'INTEGER8'),
    (0x6061, INTEGER16, '0x6061 modes of operation display: data type INTEGER16; the driver '
                        'needs INTEGER8'),
    # Optional objects too: the driver would map them with that type (a negative torque in
    # an UNSIGNED16 cannot be sent).
    (0x60B2, UNSIGNED16, '0x60B2 torque offset: data type UNSIGNED16; the driver needs '
                         'INTEGER16 or INTEGER32'),
    # 0x0017 is reserved in CiA 301 and below 0x1B, so canopen keeps it as it is.
    (0x6077, 0x0017, '0x6077 torque actual: data type 0x0017, which is no CiA 301 data type; '
                     'the driver needs INTEGER16 or INTEGER32'),
], ids=lambda value: f'{value:04X}' if isinstance(value, int) else value.split(':')[0])
def test_check_fails_on_a_data_type_the_driver_cannot_use(tmp_path, capsys, index, data_type,
                                                          problem):
    eds = write_eds(tmp_path, {index: data_type})
    status, out, err = check_drives(capsys, '--offline', '--node-ids', '1', '--eds', eds)
    assert status == 1, out + err
    # The one problem of the file, on the object's line and in the verdict.
    assert f', {problem.split(": ", 1)[1]}\n' in out
    assert f'  verdict: CANNOT BE DRIVEN: {problem}\n0 of 1 drives can be driven' in out


def test_check_fails_on_a_data_type_on_the_bus(tmp_path, capsys):
    # The simulator's drives answer 32 bits for 0x60FF, as the dictionary's UNSIGNED32 says:
    # reading the drive cannot tell, so the type alone must refuse it.
    eds = write_eds(tmp_path, {0x60FF: UNSIGNED32})
    status, out, err = check_drives(capsys, '--sim', 'minimal', '--eds', eds)
    assert status == 1, out + err
    assert '0x60FF target velocity: in the dictionary (32 bits), data type UNSIGNED32; the ' \
        'driver needs INTEGER32; drive: ok\n' in out
    assert out.count('verdict: CANNOT BE DRIVEN: 0x60FF target velocity: data type '
                     'UNSIGNED32; the driver needs INTEGER32\n') == 2
    assert '0 of 2 drives can be driven' in out


@pytest.mark.parametrize('text', ['', '\n; a comment, no section\n',
                                  '[FileInfo]\nFileName=drive.eds\n'])
def test_check_fails_to_open_an_eds_without_objects(tmp_path, capsys, text):
    # canopen reads each of these as an empty dictionary: nothing to tell about a drive.
    eds = tmp_path / 'drive.eds'
    eds.write_text(text)
    status, out, err = check_drives(capsys, '--offline', '--eds', str(eds))
    assert status == 2, out + err
    assert f"check_drives: drive EDS '{eds}' holds no object: it is empty, or no EDS or DCF\n" \
        in err
    assert out == ''


@pytest.mark.parametrize('content, reason', [
    (b'[6040]\nParameterName=\xff\xfe\n', "'utf-8' codec can't decode byte 0xff"),
    (b'[6040]\nParameterName=Controlword\nObjectType=0x7\n',
     "No option 'DataType' in section: '6040'"),
])
def test_check_fails_to_open_an_unreadable_eds(tmp_path, capsys, content, reason):
    eds = tmp_path / 'drive.eds'
    eds.write_bytes(content)
    status, out, err = check_drives(capsys, '--offline', '--eds', str(eds))
    assert status == 2, out + err
    assert f'check_drives: cannot read the drive dictionary {eds}: ' in err
    assert reason in err


@pytest.mark.parametrize('name', ['drives', 'drive.eds'])
@pytest.mark.parametrize('option', ['--eds', '--sim'])
def test_check_fails_naming_a_directory(tmp_path, capsys, monkeypatch, name, option):
    # 'drives' looks like a shipped name and 'drive.eds' like a file; both are directories.
    # (--offline checks --eds alone; --sim, the simulator's drives on the bus.)
    (tmp_path / name).mkdir()
    monkeypatch.chdir(tmp_path)
    argv = ['--offline', option, name] if option == '--eds' else [option, name]
    status, out, err = check_drives(capsys, *argv)
    assert status == 2, out + err
    assert f"check_drives: drive EDS '{name}' is a directory, not an EDS or DCF file\n" in err


@pytest.mark.parametrize('ids, refused', [(['0', '200'], '0'), (['1', '200'], '200'),
                                          (['128'], '128'), (['-1'], '-1')])
def test_arguments_fail_on_a_node_id_outside_canopen(capsys, ids, refused):
    # CANopen node ids are 1..127 (0 addresses every node in NMT; 7 bits in a COB-ID).
    status, out, err = check_drives(capsys, '--offline', '--node-ids', *ids)
    assert status == 2
    assert f'check_drives: error: argument --node-ids: {refused} is outside 1..127, the ' \
        'CANopen node ids\n' in err
    assert out == ''


def test_arguments_fail_on_a_node_id_given_twice(capsys):
    status, out, err = check_drives(capsys, '--offline', '--node-ids', '3', '3')
    assert status == 2
    assert 'check_drives: error: --node-ids: 3 given more than once\n' in err


@pytest.mark.parametrize('bitrate', ['-5', '0', '9999', '1000001', '1e6'])
def test_arguments_fail_on_a_bitrate_the_driver_refuses(capsys, bitrate):
    # driver_node's can_bitrate range is 10 kbit/s to 1 Mbit/s, CiA 301's slowest and fastest.
    status, out, err = check_drives(capsys, '--offline', '--bitrate', bitrate)
    assert status == 2
    reason = f"'{bitrate}' is not an integer" if bitrate == '1e6' else \
        f"{bitrate} is outside 10000..1000000, can_bitrate's range"
    assert f'check_drives: error: argument --bitrate: {reason}\n' in err
    assert out == ''


@pytest.mark.parametrize('argv', [['--node-ids', '1', '127'], ['--bitrate', '10000'],
                                  ['--bitrate', '1000000'], ['--bitrate', '83333']])
def test_arguments_succeed_at_the_bounds(capsys, argv):
    # The bounds are inclusive, and a rate between CiA 301's (83.3 kbit/s) is the driver's too.
    status, out, err = check_drives(capsys, '--offline', *argv)
    assert status == 0, out + err
    assert 'drives can be driven' in out

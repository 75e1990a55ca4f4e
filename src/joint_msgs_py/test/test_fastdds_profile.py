"""The graph's Fast DDS profile: named where the installed Fast DDS looks, and what it sets."""
import os
from pathlib import Path
import xml.etree.ElementTree as ET

import pytest

from joint_msgs_py.interface import (
    FASTDDS_PROFILE_VARIABLES, FASTDDS_PROFILES, use_fastdds_profiles,
)

NS = {'d': 'http://www.eprosima.com'}


def test_both_fast_dds_generations_are_pointed_at_the_profile():
    env = {}
    assert use_fastdds_profiles(env) == FASTDDS_PROFILES
    assert env == {v: FASTDDS_PROFILES for v in FASTDDS_PROFILE_VARIABLES}


@pytest.mark.parametrize('var', FASTDDS_PROFILE_VARIABLES)
def test_a_profile_the_user_names_is_kept_and_named_for_both(var):
    env = {var: '/etc/my_fastdds.xml', 'OTHER': 'x'}
    assert use_fastdds_profiles(env) == '/etc/my_fastdds.xml'
    assert {v: env[v] for v in FASTDDS_PROFILE_VARIABLES} == \
        dict.fromkeys(FASTDDS_PROFILE_VARIABLES, '/etc/my_fastdds.xml')
    assert env['OTHER'] == 'x'


def _fastdds_libraries() -> list[Path]:
    dirs = [Path(p) / 'lib' for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep)
            if p]
    dirs += [Path(p) for p in os.environ.get('LD_LIBRARY_PATH', '').split(os.pathsep) if p]
    venv = os.environ.get('VIRTUAL_ENV')
    if venv:
        dirs.append(Path(venv) / 'lib')
    out = []
    for d in dirs:
        if d.is_dir():
            out += [p for p in d.glob('libfast*.so*') if p.name.startswith(('libfastrtps.so',
                                                                           'libfastdds.so'))]
    return out


def test_the_installed_fast_dds_reads_a_variable_the_nodes_set():
    """Fast DDS 2.14 (Jazzy) reads FASTRTPS_DEFAULT_PROFILES_FILE only: a node that set the
    3.x name alone ran without its profile (the 3 s heartbeat, the small port)."""
    libs = _fastdds_libraries()
    if not libs:
        pytest.skip('no Fast DDS library found on AMENT_PREFIX_PATH / LD_LIBRARY_PATH')
    for lib in libs:
        data = lib.read_bytes()
        read = [v for v in FASTDDS_PROFILE_VARIABLES if v.encode() in data]
        assert read, f'{lib} reads none of {FASTDDS_PROFILE_VARIABLES}'


def test_the_profile_sets_the_port_and_the_heartbeat():
    root = ET.parse(FASTDDS_PROFILES).getroot()
    shm = [t for t in root.iterfind('.//d:transport_descriptor', NS)
           if t.findtext('d:type', namespaces=NS) == 'SHM']
    assert shm and int(shm[0].findtext('d:port_queue_capacity', namespaces=NS)) >= 4096
    assert int(shm[0].findtext('d:segment_size', namespaces=NS)) >= 8 << 20
    part = root.find('.//d:participant', NS)
    assert part.get('is_default_profile') == 'true'
    used = [e.text for e in part.iterfind('.//d:userTransports/d:transport_id', NS)]
    assert shm[0].findtext('d:transport_id', namespaces=NS) in used
    writer = root.find('.//d:data_writer', NS)
    assert writer.get('is_default_profile') == 'true'
    hb = writer.find('d:times/d:heartbeatPeriod', NS)
    period_s = int(hb.findtext('d:sec', namespaces=NS)) + \
        int(hb.findtext('d:nanosec', namespaces=NS)) * 1e-9
    assert period_s == pytest.approx(0.1)

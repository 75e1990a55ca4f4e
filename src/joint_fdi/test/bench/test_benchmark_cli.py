"""fdi_benchmark refuses bad options with a message and exit code 2, before any work."""
from __future__ import annotations

import pytest

from joint_fdi.bench import replay_throughput


@pytest.mark.parametrize('argv', [['--bag-duration', '0'], ['--duration', 'inf'],
                                  ['--sim-duration', 'nan'], ['--step-duration', '-1'],
                                  ['--repeat', '0']])
def test_bad_options_exit_2_with_a_message(argv, capsys):
    assert replay_throughput.main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith('fdi_benchmark: error:') and 'Traceback' not in err


@pytest.mark.parametrize('argv', [['--seeds', '0'], ['--duration-s', '1'], ['--link-cpr', '0']])
def test_spring_relation_refuses_bad_options(argv, capsys):
    from joint_fdi.bench import spring_relation
    assert spring_relation.main(argv) == 2
    assert 'Traceback' not in capsys.readouterr().err


def test_the_link_encoder_reads_half_a_count_low_in_the_spring_relation():
    """An edge-counting encoder reads on average half a count below the position, so q^ - q
    carries +pi/cpr: taking it off the fault-free spring relation must shrink its RMS (it is
    the relation's largest single error on the reference joint)."""
    from joint_fdi.bench.spring_relation import spring_errors
    e = spring_errors('thesis', 0, 2.0, 36000.0)
    assert e['with mid-count'][1] < 0.7 * e['as computed'][1]
    assert set(e) == {'as computed', 'with hysteresis', 'with mid-count', 'with both'}

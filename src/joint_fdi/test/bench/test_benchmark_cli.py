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

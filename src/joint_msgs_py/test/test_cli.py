"""The console tools' error convention: ``<prog>: error: <reason>`` on stderr, exit code 2."""
from pathlib import Path

from joint_msgs_py.cli import EXIT_BAD_INPUT, fail, write_outputs


def test_fail_prints_the_reason_and_returns_2(capsys):
    assert fail('replay', ValueError('no such bag')) == EXIT_BAD_INPUT == 2
    out = capsys.readouterr()
    assert out.err == 'replay: error: no such bag\n' and out.out == ''


def test_write_outputs_reports_the_path_it_cannot_write(tmp_path: Path, capsys):
    target = tmp_path / 'missing' / 'out.yaml'
    assert write_outputs('identify', target, lambda: target.write_text('x')) == 2
    err = capsys.readouterr().err
    assert err.startswith(f'identify: error: cannot write {target}: ') and 'No such file' in err
    assert not target.exists()


def test_write_outputs_writes_and_says_so(tmp_path: Path, capsys):
    target = tmp_path / 'out.yaml'
    assert write_outputs('identify', target, lambda: target.write_text('x')) == 0
    assert target.read_text() == 'x' and capsys.readouterr().out == f'wrote {target}\n'
    assert write_outputs('compare', tmp_path, lambda: None, done='done') == 0
    assert capsys.readouterr().out == 'done\n'

"""The per-message cost table of graph_benchmark: every operation measured, figures finite."""
from __future__ import annotations

import math

import pytest

from joint_bringup.message_costs import main, measure

DOMAIN = 227


def test_every_operation_is_measured_with_a_finite_positive_cost():
    rows = measure(n=50, repeats=1, domain_id=DOMAIN)
    labels = [label for label, _ in rows]
    assert len(labels) == len(set(labels)) == 8
    for word in ('publish(msg)', 'publish(bytes)', 'take, typed', 'take, raw',
                 'SingleThreadedExecutor.spin_once', 'EventsExecutor.spin_once', 'ping-pong'):
        assert any(word in label for label in labels), word
    assert all(math.isfinite(us) and us > 0.0 for _, us in rows)


@pytest.mark.parametrize('args', [['--n', '0'], ['--repeats', '0']])
def test_bad_counts_are_refused(args, capsys):
    assert main(args) == 2
    assert 'must be >= 1' in capsys.readouterr().err

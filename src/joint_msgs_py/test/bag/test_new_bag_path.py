"""A run's default bag folder: never one another run uses."""
from joint_msgs_py.bag import new_bag_path

NOW = 1_800_000_000.0      # one instant for every call


def test_runs_of_the_same_second_get_their_own_folder(tmp_path):
    a = new_bag_path('lockstep', tmp_path, now=NOW, pid=101)
    b = new_bag_path('lockstep', tmp_path, now=NOW, pid=102)
    assert a != b and a.parent == b.parent == tmp_path
    assert a.name.endswith('_101_lockstep') and not a.exists()


def test_a_folder_that_exists_is_never_chosen(tmp_path):
    first = new_bag_path('realtime', tmp_path, now=NOW, pid=7)
    first.mkdir()
    second = new_bag_path('realtime', tmp_path, now=NOW, pid=7)
    assert second == first.with_name(first.name + '_2')
    second.mkdir()
    assert new_bag_path('realtime', tmp_path, now=NOW, pid=7) == \
        first.with_name(first.name + '_3')

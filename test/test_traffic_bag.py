"""traffic_bag CLI: NGSIM .txt and sequential recordings to a labelled bag; clear errors."""

from lc_predictor.bag.convert import read_traffic_bag
from lc_predictor.maneuvers import LANE_CHANGE_LEFT
from lc_predictor.traffic import ngsim
from lc_predictor.traffic.traffic_bag import main, one_after_another
from lc_predictor.traffic.trajectories import Trajectories
import numpy as np


def _lane_changer(vid: int, frames: int = 80) -> Trajectories:
    f = np.arange(frames)
    lane = np.where(f < 50, 3, 2)  # a change to the left at frame 50
    return Trajectories(vehicle_id=np.full(frames, vid), frame=f, time_s=f * 0.1,
                        s=20.0 * f * 0.1, d=(lane - 0.5) * 3.66, v=np.full(frames, 20.0),
                        a=np.zeros(frames), length=np.full(frames, 4.5),
                        width=np.full(frames, 1.8), lane=lane)


def test_ngsim_txt_to_bag_keeps_the_left_change(tmp_path, capsys):
    ngsim.write_txt(_lane_changer(5), tmp_path / 'traj.txt')
    assert main([str(tmp_path / 'bag'), '--ngsim-txt', str(tmp_path / 'traj.txt')]) == 0
    traj, labels = read_traffic_bag(tmp_path / 'bag')
    assert len(traj) == 80
    left = traj.frame[labels.label == LANE_CHANGE_LEFT]
    assert left.size and left.max() < 50 <= left.max() + 31  # the 3 s before the change
    assert 'LCL=' in capsys.readouterr().out


def test_malformed_input_is_one_line_naming_the_file(tmp_path, capsys):
    bad = tmp_path / 'bad.txt'
    bad.write_text('1 2 3\n')
    assert main([str(tmp_path / 'bag'), '--ngsim-txt', str(bad)]) == 1
    assert str(bad) in capsys.readouterr().err
    assert not (tmp_path / 'bag').exists()


def test_recordings_are_played_one_after_another():
    a, b = _lane_changer(1, 30), _lane_changer(2, 30)
    both = one_after_another([a, b], pause_s=2.0)
    first, second = both.time_s[both.vehicle_id == 1], both.time_s[both.vehicle_id == 2]
    assert second.min() == first.max() + 2.0
    assert not set(both.frame[both.vehicle_id == 1]) & set(both.frame[both.vehicle_id == 2])

"""Tests of the NGSIM readers and writer."""

from lc_predictor.traffic.ngsim import (FEET_TO_M, NgsimFormatError, read_export_csv, read_txt,
                                        RECORDING_FRAME_STRIDE, SEGMENT_ID_STRIDE,
                                        source_vehicle_id, write_txt)
from lc_predictor.traffic.trajectories import Trajectories
import numpy as np
import pytest

LINE = '{vid} {frame} 3 {gt} {x} {y} 0 0 15.0 6.0 2 {v} {a} {lane} 0 0 0.00 0.00\n'


def txt_line(vid, frame, y, lane=2, x=18.0, v=30.0, a=1.0):
    """Return one 18-column NGSIM line (feet)."""
    return LINE.format(vid=vid, frame=frame, gt=1113433135300 + 100 * frame, x=x, y=y, v=v,
                       a=a, lane=lane)


def sample_table():
    """Return two vehicles over four frames, in SI units."""
    n = 8
    vid = np.repeat([3, 8], 4)
    frame = np.tile(np.arange(10, 14), 2)
    return Trajectories(
        vehicle_id=vid, frame=frame, time_s=frame * 0.1, s=np.linspace(5.0, 40.0, n),
        d=np.where(vid == 3, 1.83, 5.49), v=np.linspace(10.0, 12.0, n),
        a=np.linspace(-0.5, 0.5, n), length=np.full(n, 4.572), width=np.full(n, 1.8288),
        lane=np.where(vid == 3, 1, 2))


def test_read_txt_converts_feet_and_uses_frame_time(tmp_path):
    """Convert feet to metres and take time from the frame number."""
    path = tmp_path / 'a.txt'
    path.write_text(txt_line(7, 100, 10.0) + txt_line(7, 101, 13.0, v=31.0, a=-2.0))
    traj = read_txt(path, smooth=False)
    assert list(traj.vehicle_id) == [7, 7] and list(traj.frame) == [100, 101]
    np.testing.assert_allclose(traj.time_s, [10.0, 10.1])
    np.testing.assert_allclose(traj.s, [10.0 * FEET_TO_M, 13.0 * FEET_TO_M])
    np.testing.assert_allclose(traj.d, 18.0 * FEET_TO_M)
    np.testing.assert_allclose(traj.v, [30.0 * FEET_TO_M, 31.0 * FEET_TO_M])
    np.testing.assert_allclose(traj.a_raw, [FEET_TO_M, -2.0 * FEET_TO_M])
    np.testing.assert_allclose(traj.length, 15.0 * FEET_TO_M)
    np.testing.assert_allclose(traj.width, 6.0 * FEET_TO_M)
    assert list(traj.lane) == [2, 2]


def test_write_read_round_trip(tmp_path):
    """Read back what was written, to the printed precision."""
    table = sample_table()
    path = tmp_path / 'rt.txt'
    write_txt(table, path)
    back = read_txt(path, smooth=False)
    for name in ('vehicle_id', 'frame', 'lane'):
        np.testing.assert_array_equal(getattr(back, name), getattr(table, name))
    for name in ('time_s', 's', 'd', 'v', 'a', 'length', 'width'):
        np.testing.assert_allclose(getattr(back, name), getattr(table, name), atol=0.0005 * 0.3048)
    fields = path.read_text().splitlines()[0].split()
    assert len(fields) == 18
    assert fields[2] == '4'  # Total_Frames


def test_writer_fills_same_lane_leader_and_headways(tmp_path):
    """Write Preceding/Following and headways from the same-lane neighbours."""
    table = sample_table()
    table.lane[:] = 1
    path = tmp_path / 'lead.txt'
    write_txt(table, path)
    rows = [line.split() for line in path.read_text().splitlines()]
    # Vehicle 8 (rows 4..7) is ahead of vehicle 3 at every frame.
    first = rows[0]
    assert first[14] == '8' and first[15] == '0'
    space_ft = (table.s[4] - table.s[0]) / FEET_TO_M
    assert float(first[16]) == pytest.approx(space_ft, abs=1e-3)
    assert float(first[17]) == pytest.approx(space_ft / (table.v[0] / FEET_TO_M), abs=1e-3)
    assert rows[4][14] == '0' and rows[4][15] == '3' and rows[4][17] == '9999.990'


def test_frame_gap_splits_vehicle(tmp_path):
    """Split a vehicle at a frame gap into segments with new ids."""
    path = tmp_path / 'gap.txt'
    path.write_text(''.join(txt_line(5, f, f) for f in (1, 2, 3, 7, 8)) + txt_line(6, 1, 50))
    traj = read_txt(path, smooth=False)
    ids = traj.vehicle_id
    assert sorted(set(ids)) == [5, 6, 5 + SEGMENT_ID_STRIDE]
    assert list(traj.frame[ids == 5 + SEGMENT_ID_STRIDE]) == [7, 8]
    assert set(source_vehicle_id(ids)) == {5, 6}


@pytest.mark.parametrize('text, problem', [
    (txt_line(1, 1, 0.0) + '1 2 3\n', 'line 2: 3 columns'),
    (txt_line(1, 1, 0.0) + txt_line(1, 2, 0.0).replace(' 30.0 ', ' fast '),
     'line 2: v_Vel is not a number'),
    (txt_line(1, 1, 0.0) + txt_line(2, 1, 0.0) + txt_line(1, 1, 5.0),
     'line 3: duplicate row for vehicle 1 frame 1 (first at line 1)'),
    (txt_line(1, 1, 0.0, lane=2.5), 'line 1: Lane_ID is not an integer'),
])
def test_malformed_txt_names_file_line_and_problem(tmp_path, text, problem):
    """Name the file, the line and the problem of malformed input."""
    path = tmp_path / 'bad.txt'
    path.write_text(text)
    with pytest.raises(NgsimFormatError, match='bad.txt') as error:
        read_txt(path)
    assert problem in str(error.value)


def test_blank_lines_are_skipped_and_counted(tmp_path):
    """Skip blank lines but count them in line numbers."""
    path = tmp_path / 'blank.txt'
    path.write_text('\n' + txt_line(1, 1, 0.0) + '\n' + txt_line(1, 1, 0.0))
    with pytest.raises(NgsimFormatError, match='line 4: duplicate'):
        read_txt(path)


HEADER = ('\ufeffVehicle_ID,Frame_ID,Total_Frames,Global_Time,Local_X,Local_Y,Global_X,Global_Y,'
          'v_length,v_Width,v_Class,v_Vel,v_Acc,Lane_ID,O_Zone,D_Zone,Int_ID,Section_ID,'
          'Direction,Movement,Preceding,Following,Space_Headway,Time_Headway,Location\n')


def export_row(vid, frame, y, location, gt_start=1163018600000):
    """Return one export row with quoted thousands separators."""
    return (f'{vid},{frame},"1,156",{gt_start + 100 * frame},1.5,"{y:,.3f}",0,0,15,6,2,'
            f'10,0,1,0,0,0,0,0,0,0,0,0,"9,999.99",{location}\n')


def test_export_csv_filters_location_and_strips_thousands(tmp_path):
    """Keep one site, parse quoted thousands and list the sites present."""
    path = tmp_path / 'export.csv'
    path.write_text(HEADER + export_row(4, 2, 1200.0, 'us-101')
                    + export_row(4, 1, 1190.0, 'us-101') + export_row(9, 1, 5.0, 'peachtree'),
                    encoding='utf-8')
    traj = read_export_csv(path, location='us-101', smooth=False)
    assert list(traj.frame) == [1, 2]
    np.testing.assert_allclose(traj.s, np.array([1190.0, 1200.0]) * FEET_TO_M)
    present = r"'i-80' absent, present: \['peachtree', 'us-101'\]"
    with pytest.raises(NgsimFormatError, match=present):
        read_export_csv(path, location='i-80')
    with pytest.raises(NgsimFormatError, match='several locations'):
        read_export_csv(path)


def test_export_recordings_never_share_frames(tmp_path):
    """Offset the frames of a second recording period."""
    path = tmp_path / 'two.csv'
    path.write_text(HEADER + export_row(4, 1, 1.0, 'p')
                    + export_row(4, 1, 2.0, 'p', 1163030300000))
    traj = read_export_csv(path, smooth=False)
    assert sorted(traj.frame) == [1, 1 + RECORDING_FRAME_STRIDE]
    assert len(set(traj.vehicle_id)) == 2


def test_export_missing_column(tmp_path):
    """Reject an export without all 25 columns."""
    path = tmp_path / 'short.csv'
    path.write_text(HEADER.replace(',Location', '') + '1\n')
    missing = r"short.csv: line 1: missing columns \['Location'\]"
    with pytest.raises(NgsimFormatError, match=missing):
        read_export_csv(path)


def test_real_peachtree_export(shared_path):
    """Read the real Peachtree export fixture."""
    path = shared_path('ngsim', 'peachtree_export_first_10000_rows.csv')
    raw = read_export_csv(path, location='peachtree', smooth=False)
    assert len(raw) == 10000
    # Two recording periods in the file, ids reused across them become separate segments.
    assert (raw.frame >= RECORDING_FRAME_STRIDE).any()
    assert np.unique(raw.vehicle_id).size > np.unique(source_vehicle_id(raw.vehicle_id)).size
    # Row 2 of the file: vehicle 352, frame 3380 of the later recording, Local_Y 0 ft,
    # v_Vel 33.96 ft/s.
    row = np.flatnonzero((source_vehicle_id(raw.vehicle_id) == 352)
                         & (raw.frame == 3380 + RECORDING_FRAME_STRIDE))
    assert row.size == 1
    assert raw.s[row[0]] == 0.0 and raw.v[row[0]] == pytest.approx(33.96 * FEET_TO_M)
    assert np.all(np.diff(raw.frame)[np.diff(raw.vehicle_id) == 0] == 1)


def test_export_non_numeric_field_names_line(tmp_path):
    """Name the line and column of a non-numeric export field."""
    path = tmp_path / 'nan.csv'
    path.write_text(HEADER + export_row(4, 1, 1.0, 'p')
                    + export_row(4, 2, 2.0, 'p').replace(',10,0,1,', ',ten,0,1,'))
    with pytest.raises(NgsimFormatError, match=r"nan.csv: line 3: v_Vel is not a number: 'ten'"):
        read_export_csv(path)

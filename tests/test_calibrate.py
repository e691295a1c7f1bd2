"""Calibration (docs/robots.md, "Calibration"): synthetic tracker data with 0.25 mm of noise
(Gaussian, per coordinate, seeded) and 50 poses or pairs recover the tip offset and a base
pose within 0.5 mm and 0.2 deg; too little rotation, too few or collinear points are refused
with the reason; a damaged CSV is refused in one line naming the file, the line and the
column; `vfkit calibrate` writes a [workspace] table that the workspace reader loads."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from vfkit import calibrate as cal
from vfkit.cli import main
from vfkit.errors import ConfigError
from vfkit.quat import axis_angle, qmul, rotation_matrix
from vfkit.workspace import build_workspace, load_workspace

NOISE_M = 0.25e-3
N = 50
TIP = np.array([1.2e-3, -0.8e-3, 0.250])  # the tip in the tracked frame (m): 1.4 mm off axis
PIVOT = np.array([0.030, -0.020, 0.010])  # the divot in the tracker frame (m)


def pivot_data(seed, n=N, max_tilt_deg=30.0, tip=TIP, one_axis=False):
    """Poses of a frame whose z axis points down the shaft to the tip, tilted up to
    ``max_tilt_deg`` about the divot in every direction and turned +-45 deg about the shaft;
    positions with NOISE_M of tracker noise."""
    rng = np.random.default_rng(seed)
    down = axis_angle([1.0, 0.0, 0.0], math.pi)
    qs, ps = [], []
    for _ in range(n):
        if one_axis:
            q = qmul(down, axis_angle([1.0, 0.0, 0.0], math.radians(rng.uniform(-max_tilt_deg, max_tilt_deg))))
        else:
            phi = rng.uniform(0.0, 2 * math.pi)
            tilt = math.radians(max_tilt_deg) * math.sqrt(rng.uniform())
            q = qmul(qmul(down, axis_angle([math.cos(phi), math.sin(phi), 0.0], tilt)),
                     axis_angle([0.0, 0.0, 1.0], rng.uniform(-math.pi / 4, math.pi / 4)))
        qs.append(q)
        ps.append(PIVOT - rotation_matrix(q) @ tip + rng.normal(0.0, NOISE_M, 3))
    return np.array(ps), np.array(qs)


def pairs_data(seed, position, q, n=N):
    """Tooltip positions spread over a 300 x 300 x 300 mm box of the robot's workspace, and
    the same points in the tracker frame with NOISE_M of noise."""
    rng = np.random.default_rng(seed)
    R = rotation_matrix(q)
    P = np.column_stack([rng.uniform(0.3, 0.6, n), rng.uniform(-0.15, 0.15, n), rng.uniform(0.0, 0.3, n)])
    return P, P @ R.T + position + rng.normal(0.0, NOISE_M, (n, 3))


def angle_deg(Ra, Rb):
    return cal._angle_deg(Ra.T @ Rb)


def write_poses(path, ps, qs):
    lines = ["t,x_mm,y_mm,z_mm,qw,qx,qy,qz"]
    lines += [f"{0.1 * k:.1f}," + ",".join(f"{v:.6f}" for v in (*(p * 1e3), *q)) for k, (p, q) in enumerate(zip(ps, qs))]
    path.write_text("\n".join(lines) + "\n")
    return path


def write_pairs(path, P, Q):
    lines = [",".join(cal.PAIR_COLUMNS)]
    lines += [",".join(f"{v:.5f}" for v in (*(p * 1e3), *(q * 1e3))) for p, q in zip(P, Q)]
    path.write_text("\n".join(lines) + "\n")
    return path


# -- the numbers --------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", range(5))
def test_pivot_recovers_the_tip_offset_within_half_a_millimetre(seed):
    ps, qs = pivot_data(seed)
    r = cal.pivot_calibration(cal.TrackedPoses(ps, qs, np.arange(2, N + 2)))
    tip_err = np.linalg.norm(r.tip_offset - TIP) * 1e3
    pivot_err = np.linalg.norm(r.pivot_point - PIVOT) * 1e3
    print(f"seed {seed}: tip {tip_err:.3f} mm, pivot point {pivot_err:.3f} mm, RMS {r.rms * 1e3:.3f} mm, "
          f"spread {r.spread_deg:.1f} deg, tip standard error {r.tip_std * 1e3:.3f} mm")
    assert tip_err < 0.5 and pivot_err < 0.5
    assert r.spread_deg > cal.MIN_SPREAD_DEG and not r.warnings
    # 3D residual RMS of Gaussian noise: sqrt(3) x 0.25 mm, a little less (6 parameters fitted)
    assert 0.3e-3 < r.rms < 0.5e-3
    assert r.tip_std < 0.2e-3 and tip_err < 4 * r.tip_std * 1e3


@pytest.mark.parametrize("seed", range(5))
def test_base_recovers_the_pose_within_half_a_millimetre_and_a_fifth_of_a_degree(seed):
    position = np.array([0.6175, -0.1822, -0.400])
    q = qmul(axis_angle([0.0, 0.0, 1.0], math.radians(163.3)), axis_angle([1.0, 0.3, 0.0], math.radians(0.7)))
    P, Q = pairs_data(seed, position, q)
    r = cal.base_calibration(cal.PointPairs(P, Q, np.arange(2, N + 2)))
    pos_err = np.linalg.norm(r.position - position) * 1e3
    rot_err = angle_deg(r.rotation_matrix, rotation_matrix(q))
    print(f"seed {seed}: base position {pos_err:.3f} mm, rotation {rot_err:.4f} deg, RMS {r.rms * 1e3:.3f} mm")
    assert pos_err < 0.5 and rot_err < 0.2
    assert abs(r.tilt_deg - 0.7) < 0.2 and abs(r.yaw_deg - 163.3) < 0.2
    assert np.allclose(rotation_matrix(r.quaternion), r.rotation_matrix, atol=1e-12)


def test_an_outlier_pose_is_named_by_its_line():
    ps, qs = pivot_data(1)
    ps[17] += [0.0, 0.004, 0.0]  # the tip slipped 4 mm
    r = cal.pivot_calibration(cal.TrackedPoses(ps, qs, np.arange(2, N + 2)))
    assert r.worst[0] == 19
    assert any("line 19" in w for w in r.warnings)


# -- refusals ------------------------------------------------------------------------------------


def test_too_little_rotation_is_refused_with_the_spread_and_the_minimum():
    ps, qs = pivot_data(2, max_tilt_deg=3.0)
    with pytest.raises(ConfigError) as e:
        cal.pivot_calibration(cal.TrackedPoses(ps, qs, np.arange(2, N + 2), "tracked.csv"))
    msg = str(e.value)
    assert msg.startswith("tracked.csv")
    assert "at least 10 deg" in msg and "spread 2." in msg and "least-rotated axis" in msg


def test_a_pivot_about_one_axis_is_refused_as_such():
    ps, qs = pivot_data(3, max_tilt_deg=40.0, one_axis=True)
    with pytest.raises(ConfigError, match="about one axis only"):
        cal.pivot_calibration(cal.TrackedPoses(ps, qs, np.arange(2, N + 2)))


def test_too_few_poses_and_points_and_collinear_points_are_refused():
    ps, qs = pivot_data(4, n=5)
    with pytest.raises(ConfigError, match="at least 8 poses"):
        cal.pivot_calibration(cal.TrackedPoses(ps, qs, np.arange(2, 7)))
    P = np.array([[0.3, 0.0, 0.0], [0.4, 0.1, 0.0]])
    with pytest.raises(ConfigError, match="at least 3 pairs"):
        cal.base_calibration(cal.PointPairs(P, P, np.arange(2, 4)))
    line = np.outer(np.linspace(0.0, 0.2, 10), [1.0, 1.0, 0.0]) + 1e-5 * np.random.default_rng(0).normal(size=(10, 3))
    with pytest.raises(ConfigError, match="not all on one line"):
        cal.base_calibration(cal.PointPairs(line, line + 0.1, np.arange(2, 12)))
    P, Q = pairs_data(0, np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]))
    with pytest.raises(ConfigError, match="another unit"):
        cal.base_calibration(cal.PointPairs(P, Q * 1e-3, np.arange(2, N + 2)))


@pytest.mark.parametrize(
    "header, row, expected",
    [
        ("x_mm,y_mm,qw,qx,qy,qz", "1,2,1,0,0,0", "line 1: missing column 'z_mm'"),
        ("x_mm,y_mm,z_mm,qw,qx,qy,qz", "1,2,abc,1,0,0,0", "line 3: column 'z_mm' = 'abc' is not a number"),
        ("x_mm,y_mm,z_mm,qw,qx,qy,qz", "1,2,nan,1,0,0,0", "line 3: column 'z_mm' = 'nan' is not finite"),
        ("x_mm,y_mm,z_mm,qw,qx,qy,qz", "1,2,3,1,0.1,0,0", "line 3: columns 'qw', 'qx', 'qy', 'qz' have norm 1.00499"),
        ("x_mm,y_mm,z_mm,qw,qx,qy,qz", "1,2,3,1", "line 3: 4 fields, the header has 7"),
    ],
)
def test_a_bad_pose_file_is_refused_in_one_line(tmp_path, capsys, header, row, expected):
    f = tmp_path / "tracked.csv"
    f.write_text(f"{header}\n1,2,3,1,0,0,0\n{row}\n" if "z_mm" in header else f"{header}\n{row}\n")
    assert main(["calibrate", "pivot", str(f)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and f"{f}, {expected}" in err


def test_a_bad_pairs_file_is_refused_in_one_line(tmp_path, capsys):
    f = tmp_path / "pairs.csv"
    f.write_text("robot_x_mm,robot_y_mm,robot_z_mm,tracker_x_mm,tracker_y_mm\n1,2,3,4,5\n")
    assert main(["calibrate", "base", str(f), "--arm", "1"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"vfkit: error: {f}, line 1: missing column 'tracker_z_mm' (a paired-point file needs " \
        "robot_x_mm, robot_y_mm, robot_z_mm, tracker_x_mm, tracker_y_mm, tracker_z_mm)"


# -- the command line writes a workspace the reader loads -------------------------------------------


def test_the_cli_writes_workspace_files_the_workspace_reader_loads(tmp_path, capsys):
    # R2's true base: 3 mm and 0.5 deg of yaw from the default placement (so its start pose
    # is still reachable), its instrument 252 mm long
    r2 = build_workspace().robots[1]
    yaw = 2 * math.atan2(r2.base_rotation[3], r2.base_rotation[0]) + math.radians(0.5)
    position = r2.base_position + [0.003, -0.002, 0.001]
    q = axis_angle([0.0, 0.0, 1.0], yaw)
    P, Q = pairs_data(7, position, q)
    pairs = write_pairs(tmp_path / "pairs.csv", P, Q)
    tip = np.array([0.0, 0.0, 0.252])
    tracked = write_poses(tmp_path / "tracked.csv", *pivot_data(8, tip=tip))
    out = tmp_path / "ws.toml"

    assert main(["calibrate", "base", str(pairs), "--arm", "2", "--out", str(out)]) == 0
    text = capsys.readouterr()
    assert "worst pair: line" in text.out and f"wrote {out}" in text.out and text.err == ""
    ws = load_workspace(out)
    rb = ws.robots[1]
    assert np.linalg.norm(rb.base_position - position) < 0.5e-3
    assert angle_deg(rotation_matrix(rb.base_rotation), rotation_matrix(q)) < 0.2
    assert np.allclose(ws.robots[0].base_position, build_workspace().robots[0].base_position)

    # an existing file is refused without --update or --force; --update merges the tooltip in
    assert main(["calibrate", "pivot", str(tracked), "--arm", "2", "--out", str(out)]) == 2
    assert "rerun with --update to merge this calibration into it, --force to replace it" in capsys.readouterr().err
    assert main(["calibrate", "pivot", str(tracked), "--arm", "2", "--out", str(out), "--update",
                 "--instrument-length-mm", "252"]) == 0
    text = capsys.readouterr()
    assert "worst pose: line" in text.out and "against the nominal 252 mm" in text.out and text.err == ""
    ws = load_workspace(out)
    assert abs(ws.robots[1].instrument.length_m - 0.252) < 0.5e-3
    assert ws.robots[0].instrument.length_m == 0.25
    assert np.linalg.norm(ws.robots[1].base_position - position) < 0.5e-3  # kept
    assert out.read_text().count("# vfkit calibrate") == 2  # both calibrations' provenance

    # --force replaces; the tip 1.4 mm off axis is warned about (only the length is written)
    off = write_poses(tmp_path / "off.csv", *pivot_data(9))
    assert main(["calibrate", "pivot", str(off), "--out", str(out), "--force"]) == 0
    text = capsys.readouterr()
    assert "off the tracked frame's z axis" in text.err and "only the" in text.err
    ws = load_workspace(out)
    assert all(abs(r.instrument.length_m - 0.250) < 0.5e-3 for r in ws.robots)
    assert "base_position_mm" not in out.read_text()


def test_a_tilted_base_is_written_with_its_tilt_and_without_out_nothing_is_written(tmp_path, capsys):
    q = qmul(axis_angle([0.0, 0.0, 1.0], math.radians(163.3)), axis_angle([1.0, 0.0, 0.0], math.radians(2.0)))
    P, Q = pairs_data(5, np.array([0.6175, -0.1822, -0.400]), q)
    pairs = write_pairs(tmp_path / "pairs.csv", P, Q)
    assert main(["calibrate", "base", str(pairs), "--arm", "2"]) == 0
    text = capsys.readouterr()
    tilt = float(re.search(r"is tilted ([0-9.]+) deg", text.out).group(1))
    assert abs(tilt - 2.0) < 0.1 and "base_rotation" in text.out
    assert "[workspace.R2]" in text.out and "nothing written" in text.out
    assert sorted(p.name for p in tmp_path.iterdir()) == ["pairs.csv"]
    from vfkit.calibrate import base_calibration, base_table, read_point_pairs

    table = base_table(base_calibration(read_point_pairs(pairs)), arm=2)["R2"]
    assert angle_deg(rotation_matrix(np.array(table["base_rotation"])), rotation_matrix(q)) < 0.2


def test_a_base_from_which_the_start_pose_is_unreachable_is_written_with_a_warning(tmp_path, capsys):
    P, Q = pairs_data(6, np.array([1.5, -0.2, -0.4]), axis_angle([0.0, 0.0, 1.0], math.radians(163.3)))
    out = tmp_path / "far.toml"
    assert main(["calibrate", "base", str(write_pairs(tmp_path / "pairs.csv", P, Q)), "--arm", "2", "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert "does not load as a workspace yet" in err and "the start pose is not reachable" in err
    with pytest.raises(ConfigError, match="R2"):
        load_workspace(out)


def test_update_refuses_a_file_it_would_rewrite_with_losses(tmp_path, capsys):
    out = tmp_path / "mine.toml"
    out.write_text('[A3]\nr_guide_mm = 12.0\n\n[workspace.R2]\nbase_offset_mm = [0.0, 50.0, 0.0]\n')
    tracked = write_poses(tmp_path / "tracked.csv", *pivot_data(10, tip=np.array([0.0, 0.0, 0.25])))
    assert main(["calibrate", "pivot", str(tracked), "--out", str(out), "--update"]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "merge the printed table into this one by hand" in err
    assert out.read_text().startswith("[A3]")

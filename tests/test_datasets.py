"""Sonar datasets and ring mapping: CSV / npz / pt, headers, units, mirroring, bad rows."""

import os

import numpy as np
import pytest
import torch

from torch_garl import DatasetError
from torch_garl.cli import main
from torch_garl.perception.datasets import RingSpec, load_ring, load_sonar_dataset, map_ring, save_sonar_dataset

UCI = os.path.join(os.path.dirname(__file__), "..", "..", "shared", "data", "uci-wall-following",
                   "sensor_readings_24.data")
UCI_RING = os.path.join(os.path.dirname(__file__), "..", "configs", "rings", "scitos-g5-uci.yaml")


def test_nearest_mapping_of_a_24_sensor_ring_in_cm_with_header(tmp_path):
    # 24 sensors every 15 deg, the first straight ahead, counter-clockwise, in centimetres; each
    # sensor reads 100 + its index so the mapping is visible
    header = ",".join(f"s{k}" for k in range(24)) + ",label"
    rows = [",".join(str(100 + k) for k in range(24)) + ",wall"] * 3
    path = tmp_path / "ring24.csv"
    path.write_text(header + "\n" + "\n".join(rows) + "\n")
    ring = RingSpec(count=24, first_angle_deg=0.0, direction="ccw", units="cm")
    data = load_sonar_dataset(path, ring)
    assert data.sonar.shape == (3, 16) and data.labels == ["wall"] * 3
    # Nomad sonar 12 is at 270 deg = source sensor 18; sonar 11 at 247.5 deg -> nearest 15 deg step 16 or 17
    assert data.sonar[0, 12].item() == pytest.approx(1.18)
    assert data.sonar[0, 13].item() in (pytest.approx(1.19), pytest.approx(1.20))
    assert data.sonar[0, 0].item() == pytest.approx(1.00)
    assert data.sonar[0, 4].item() == pytest.approx(1.06)  # 90 deg = sensor 6


def test_cw_numbering_and_mirror_agree():
    x = np.arange(24, dtype=float)[None] + 1.0
    cw = map_ring(x, RingSpec(count=24, first_angle_deg=0.0, direction="cw"))
    mirrored = map_ring(x, RingSpec(count=24, first_angle_deg=0.0, direction="ccw", mirror=True))
    assert np.array_equal(cw, mirrored)
    assert cw[0, 12] == 7.0  # 270 deg CCW = 90 deg clockwise = the 7th sensor clockwise


def test_interpolation_between_neighbours():
    x = np.array([[1.0, 2.0, 3.0, 4.0]])  # 4 sensors at 0, 90, 180, 270 deg
    out = map_ring(x, RingSpec(count=4, mapping="interpolate"))
    assert out[0, 0] == 1.0 and out[0, 4] == 2.0 and out[0, 2] == pytest.approx(1.5)
    assert out[0, 14] == pytest.approx(2.5)  # 315 deg: halfway between 4 (270) and 1 (360)


def test_csv_npz_and_pt_round_trips(tmp_path):
    sonar = np.random.default_rng(0).uniform(0.2, 3.0, (20, 16)).astype(np.float32)
    pose = np.zeros((20, 3), dtype=np.float32)
    for suffix in (".csv", ".npz"):
        path = save_sonar_dataset(tmp_path / f"d{suffix}", sonar, pose)
        data = load_sonar_dataset(path)
        assert np.allclose(data.sonar.numpy(), sonar, atol=1e-4) and data.pose.shape == (20, 3)
    torch.save({"sonar": torch.as_tensor(sonar)}, tmp_path / "d.pt")
    assert torch.allclose(load_sonar_dataset(tmp_path / "d.pt").sonar, torch.as_tensor(sonar))
    (tmp_path / "plain.csv").write_text("\n".join(",".join(f"{v:.3f}" for v in r) for r in sonar))
    assert load_sonar_dataset(tmp_path / "plain.csv").sonar.shape == (20, 16)


@pytest.mark.parametrize("row, fault", [
    ("1,2,3", "line 3: expected 17 columns, found 3"),
    (",".join(["1"] * 15 + ["x"]) + ",a", "line 3: column 16: 'x' is not a number"),
    (",".join(["1"] * 15 + ["nan"]) + ",a", "line 3: column 16: nan is not a finite number"),
    (",".join(["1"] * 15 + ["-0.5"]) + ",a", "line 3: column 16: negative range -0.5"),
])
def test_bad_rows_name_file_and_line_or_are_skipped(tmp_path, row, fault):
    good = ",".join(["1.0"] * 16) + ",a"
    path = tmp_path / "bad.csv"
    path.write_text("\n".join([good, good, row, good]) + "\n")
    with pytest.raises(DatasetError) as err:
        load_sonar_dataset(path)
    assert str(path) in str(err.value) and fault.replace("line ", ":") .split(":", 1)[1] in str(err.value)
    assert f"{path}:3" in str(err.value)
    data = load_sonar_dataset(path, skip_bad=True)
    assert len(data) == 3 and data.skipped == 1


@pytest.mark.parametrize("cell, fault", [
    ("abc", "column 3: 'abc' is not a number"),
    ("x", "column 3: 'x' is not a number"),  # 'x' also names a pose column in a header: still data here
    ("nan", "column 3: nan is not a finite number"),
    ("-2", "column 3: negative range -2.0"),
])
def test_a_bad_first_row_of_a_headerless_csv_is_a_bad_row_not_a_header(tmp_path, cell, fault):
    good = ",".join(["1.0"] * 16)
    path = tmp_path / "first.csv"
    path.write_text("\n".join([",".join(["1.0", "1.0", cell] + ["1.0"] * 13), good, good, good]) + "\n")
    with pytest.raises(DatasetError) as err:
        load_sonar_dataset(path)
    assert str(err.value) == f"{path}:1: {fault}"
    data = load_sonar_dataset(path, skip_bad=True)
    assert len(data) == 3 and data.skipped == 1


def test_a_first_row_of_the_wrong_length_is_a_bad_row(tmp_path):
    good = ",".join(["1.0"] * 16) + ",a"
    path = tmp_path / "short.csv"
    path.write_text("\n".join(["1,2,3", good, good]) + "\n")
    with pytest.raises(DatasetError, match=r"short\.csv:1: expected 17 columns, found 3"):
        load_sonar_dataset(path)
    data = load_sonar_dataset(path, skip_bad=True)
    assert len(data) == 2 and data.skipped == 1 and data.labels == ["a", "a"]


def test_a_header_is_a_first_row_without_numbers(tmp_path):
    rows = [",".join(["1.5"] * 16) + ",wall"] * 2
    path = tmp_path / "header.csv"
    path.write_text("\n".join([",".join(f"s{k}" for k in range(16)) + ",label"] + rows) + "\n")
    data = load_sonar_dataset(path)
    assert len(data) == 2 and data.skipped == 0 and data.labels == ["wall", "wall"]
    # a header naming pose columns is still found; its sensor-count fault names the header's line
    path.write_text("\n".join(["x," + ",".join(f"s{k}" for k in range(16))] + rows) + "\n")
    with pytest.raises(DatasetError, match=r"header\.csv:1: expected 16 sensor columns"):
        load_sonar_dataset(path)


@pytest.mark.parametrize("suffix", [".npz", ".pt"])
def test_bad_rows_of_npz_and_pt_are_counted_from_one(tmp_path, suffix):
    sonar = np.ones((4, 16), dtype=np.float32)
    sonar[0, 5] = np.nan  # the first row
    sonar[2, 1] = -1.0  # the third row
    path = tmp_path / f"bad{suffix}"

    def write():
        if suffix == ".npz":
            np.savez(path, sonar=sonar)
        else:
            torch.save({"sonar": torch.as_tensor(sonar)}, path)

    write()
    with pytest.raises(DatasetError, match=r": row 1: a NaN, infinite or negative reading"):
        load_sonar_dataset(path)
    sonar[0, 5] = 1.0
    write()
    with pytest.raises(DatasetError, match=r": row 3: a NaN, infinite or negative reading"):
        load_sonar_dataset(path)
    data = load_sonar_dataset(path, skip_bad=True)
    assert len(data) == 3 and data.skipped == 1


def test_bad_ring_description_names_the_key(tmp_path):
    path = tmp_path / "ring.yaml"
    path.write_text("count: 24\ndirection: sideways\n")
    with pytest.raises(DatasetError, match=r"ring\.yaml:2 \(direction\).*'ccw' or 'cw'"):
        load_ring(path)
    path.write_text("count: 24\nangle: 3\n")
    with pytest.raises(DatasetError, match="unknown key 'angle'"):
        load_ring(path)


def test_npz_with_wrong_shape_is_refused(tmp_path):
    np.savez(tmp_path / "x.npz", sonar=np.zeros((5, 12)))
    with pytest.raises(DatasetError, match=r"shape \[N, 16\]"):
        load_sonar_dataset(tmp_path / "x.npz")


@pytest.mark.skipif(not os.path.exists(UCI), reason="the UCI wall-following dataset is not in ../shared/data")
def test_uci_dataset_trains_a_som_through_the_cli(tmp_path, capsys):
    out = tmp_path / "uci.pt"
    assert main(["som", "train", "--data", UCI, "--ring", UCI_RING, "--out", str(out), "epochs=3"]) == 0
    assert main(["som", "eval", "--som", str(out), "--data", UCI, "--ring", UCI_RING]) == 0
    text = capsys.readouterr().out
    assert "label purity of the states" in text and "5456" in text
    purity = float(text.split("label purity of the states")[-1].split()[0])
    assert 0.5 < purity <= 1.0
    assert main(["som", "plot", "--som", str(out), "--out", str(tmp_path / "som.png")]) == 0


def test_uci_ring_puts_the_followed_wall_on_the_right():
    if not os.path.exists(UCI):
        pytest.skip("the UCI wall-following dataset is not in ../shared/data")
    data = load_sonar_dataset(UCI, UCI_RING)
    right = data.sonar[:, [11, 12, 13]].amin(-1)
    left = data.sonar[:, [3, 4, 5]].amin(-1)
    assert right.median() < left.median()  # the followed wall is nearer on the (mirrored) right


def test_collect_sonar_writes_readings_with_poses(tmp_path):
    out = tmp_path / "sonar.csv"
    assert main(["collect-sonar", "--world", "corridor", "--steps", "64", "--robots", "4", "--out", str(out)]) == 0
    data = load_sonar_dataset(out)
    assert data.sonar.shape == (64, 16) and data.pose.shape == (64, 3)

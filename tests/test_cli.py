"""The command line: drive, render, worlds; errors are one line with exit code 2."""

import numpy as np

from torch_garl.cli import main
from torch_garl.trajectory import load_trajectory


def test_drive_records_and_renders(tmp_path, capsys):
    out, png = tmp_path / "drive.npz", tmp_path / "drive.png"
    assert main(["drive", "--world", "corridor", "--steps", "60", "--policy", "wall", "--out", str(out),
                 "--png", str(png)]) == 0
    traj, meta = load_trajectory(out)
    assert traj["pose"].shape == (60, 3) and traj["sonar"].shape == (60, 16)
    assert meta["world"] == "corridor" and meta["policy"] == "wall"
    assert png.stat().st_size > 10_000
    assert "60 steps" in capsys.readouterr().out


def test_render_a_recorded_trajectory(tmp_path):
    out = tmp_path / "d.npz"
    main(["drive", "--world", "training", "--steps", "30", "--policy", "random", "--out", str(out)])
    png = tmp_path / "r.png"
    assert main(["render", "--trajectory", str(out), "--out", str(png)]) == 0
    assert png.read_bytes()[:4] == b"\x89PNG"
    assert main(["render", "--world", "testing", "--out", str(tmp_path / "w.png")]) == 0


def test_drive_is_reproducible(tmp_path):
    for name in ("a", "b"):
        main(["drive", "--world", "training", "--steps", "40", "--policy", "random", "--seed", "5",
              "--out", str(tmp_path / f"{name}.npz")])
    a, _ = load_trajectory(tmp_path / "a.npz")
    b, _ = load_trajectory(tmp_path / "b.npz")
    assert all(np.array_equal(a[k], b[k]) for k in a)


def test_errors_are_one_line_and_exit_2(tmp_path, capsys):
    assert main(["drive", "--world", "atlantis", "--out", str(tmp_path / "x.npz")]) == 2
    err = capsys.readouterr().err
    assert "unknown world 'atlantis'" in err and "Traceback" not in err
    (tmp_path / "bad.npz").write_bytes(b"not a zip")
    assert main(["render", "--trajectory", str(tmp_path / "bad.npz"), "--out", str(tmp_path / "y.png")]) == 2


def test_worlds_lists_the_shipped_worlds(capsys):
    assert main(["worlds"]) == 0
    out = capsys.readouterr().out
    assert "training" in out and "testing" in out and "corridor" in out

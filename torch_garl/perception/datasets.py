"""Sonar datasets, the readings a state mapper (SOM) is trained and measured on.

Collected (protocol §2, §8): :func:`collect_sonar` drives robots close to the walls of a world with the
scripted wall follower, with bursts of random actions, and keeps every reading with its pose.

Read from files (protocol §8): CSV, ``.npz`` and ``.pt`` tables of range readings, and ring
descriptions that map any robot's sonar ring onto the 16-sonar Nomad 200 layout.

A ring description (YAML) says how the source ring is laid out::

    count: 24               # sensors in a row of the file
    first_angle_deg: -180   # angle of the first sensor column, 0 = straight ahead, CCW positive
    direction: ccw          # the order of the columns around the robot: ccw or cw
    units: m                # m, cm, mm or in
    mirror: false           # true for a robot that followed walls on its LEFT: left and right swap
    mapping: nearest        # nearest | interpolate (see map_ring)
    label_column: auto      # auto (a last non-numeric column), none, or a 0-based column index

Nomad sonar j sits at 22.5·j degrees (0 ahead, CCW). ``nearest`` gives it the reading of the
source sensor with the nearest angle; a Nomad sonar halfway between two source sensors takes the
one counter-clockwise of it (a rule on the angles, so the map does not depend on the order of the
columns). ``interpolate`` interpolates linearly in angle between the two source sensors either side
of it.
"""

from __future__ import annotations

import csv
import math
import sys
from collections import Counter
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np
import torch

from ..errors import DatasetError, load_fault, warnings_unless_it_fails
from ..rules.controllers import WallFollower
from ..rules.env import Nomad200Env, env_config
from ..rules.policy import ControllerPolicy
from ..sim.nomad import DEFAULT_PROFILE, INCH, SONARS
from ..yamlio import read_yaml

__all__ = ["collect_sonar", "RingSpec", "SonarDataset", "load_ring", "map_ring", "load_sonar_dataset",
           "save_sonar_dataset", "check_dataset_path", "NOMAD_RING"]

def collect_sonar(world: str | list[str] = "training", steps: int = 20000, robots: int = 16, perturb: float = 0.05,
                  burst: tuple[int, int] = (3, 8), profile: str = DEFAULT_PROFILE,
                  seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Return (sonar [N, 16] metres, pose [N, 3]) with N = ``steps`` readings from ``robots`` robots
    run side by side (each robot contributes ``ceil(steps / robots)`` consecutive readings). ``world``
    is a world, or a world set (a list, or a folder of world files): each robot starts in a room drawn
    at random and stays there.

    Each robot follows the wall with :class:`~torch_garl.rules.controllers.WallFollower`; with probability
    ``perturb`` per step it starts a burst of ``burst`` = (shortest, longest) steps of one random
    action, so the data also hold the situations just off the follower's line (heading away from or
    into the wall, corners taken badly) that a learner meets."""
    robots = max(1, min(robots, steps))
    env = Nomad200Env(env_config(world, profile), batch_size=(robots,) if robots > 1 else (), seed=seed)
    policy = ControllerPolicy(WallFollower(limit=env.omega_limit), env.action_values, perturb=perturb, burst=burst,
                              seed=seed)
    per_robot = -(-steps // robots)
    with torch.no_grad():
        td = env.rollout(per_robot, policy, break_when_any_done=False)
    sonar = td.get(("next", "sonar")).reshape(-1, SONARS)[:steps].numpy()
    pose = td.get(("next", "pose")).reshape(-1, 3)[:steps].numpy()
    return sonar, pose


# ---------------------------------------------------------------------------- files

_UNITS = {"m": 1.0, "cm": 0.01, "mm": 0.001, "in": INCH}


@dataclass(frozen=True)
class RingSpec:
    """How the columns of a dataset sit around the robot (see the module docstring)."""

    count: int = SONARS
    first_angle_deg: float = 0.0
    direction: str = "ccw"
    units: str = "m"
    mirror: bool = False
    mapping: str = "nearest"
    label_column: str | int = "auto"

    def angles_deg(self) -> np.ndarray:
        """[count] angle of each source column in the robot frame (after mirroring), degrees."""
        sign = 1.0 if self.direction == "ccw" else -1.0
        a = self.first_angle_deg + sign * (360.0 / self.count) * np.arange(self.count)
        return -a if self.mirror else a


NOMAD_RING = RingSpec()


def load_ring(path: str | Path) -> RingSpec:
    """Read and check a ring description YAML; faults raise :class:`DatasetError` naming file and key."""
    doc = read_yaml(path, DatasetError)
    data = doc.data
    if not isinstance(data, dict):
        raise DatasetError(f"{doc.where()}: a ring description must be a mapping, found {data!r}")
    names = {f.name for f in fields(RingSpec)}
    for key in data:
        if key not in names:
            raise DatasetError(f"{doc.where((key,))}: unknown key {key!r}; expected one of: {', '.join(sorted(names))}")
    kw = dict(data)

    def bad(key, expected):
        return DatasetError(f"{doc.where((key,))}: expected {expected}, found {data[key]!r}")

    if "count" in kw and (isinstance(kw["count"], bool) or not isinstance(kw["count"], int) or kw["count"] < 1):
        raise bad("count", "an integer >= 1")
    if "first_angle_deg" in kw:
        v = kw["first_angle_deg"]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not abs(v) <= sys.float_info.max:  # finite
            raise bad("first_angle_deg", "a number of degrees")
        kw["first_angle_deg"] = float(v)
    if "direction" in kw and kw["direction"] not in ("ccw", "cw"):
        raise bad("direction", "'ccw' or 'cw'")
    if "units" in kw and (not isinstance(kw["units"], str) or kw["units"] not in _UNITS):
        raise bad("units", "one of " + ", ".join(_UNITS))
    if "mirror" in kw and not isinstance(kw["mirror"], bool):
        raise bad("mirror", "true or false")
    if "mapping" in kw and kw["mapping"] not in ("nearest", "interpolate"):
        raise bad("mapping", "'nearest' or 'interpolate'")
    if "label_column" in kw:
        v = kw["label_column"]
        if not (v in ("auto", "none") or (isinstance(v, int) and not isinstance(v, bool) and v >= 0)):
            raise bad("label_column", "'auto', 'none' or a column index >= 0")
    return RingSpec(**kw)


def map_ring(readings: np.ndarray, ring: RingSpec, out_count: int = SONARS) -> np.ndarray:
    """Readings [N, ring.count] in the ring's units -> [N, out_count] metres on the Nomad layout."""
    x = np.asarray(readings, dtype=np.float64) * _UNITS[ring.units]
    src = np.mod(ring.angles_deg(), 360.0)
    dst = np.arange(out_count) * (360.0 / out_count)
    if ring.mapping == "nearest":
        ahead = (src[None, :] - dst[:, None] + 180.0) % 360.0 - 180.0  # [out, count] signed, CCW positive
        gap = np.abs(ahead)
        tied = gap <= gap.min(axis=1, keepdims=True) + 1e-6  # the nearest, or both of a halfway pair
        return x[:, np.where(tied, ahead, -np.inf).argmax(axis=1)]  # of a tie, the one counter-clockwise
    order = np.argsort(src)
    s = src[order]
    xs = x[:, order]
    s_ext = np.concatenate([s[-1:] - 360.0, s, s[:1] + 360.0])  # wrap around
    x_ext = np.concatenate([xs[:, -1:], xs, xs[:, :1]], axis=1)
    hi = np.searchsorted(s_ext, dst, side="right").clip(1, len(s_ext) - 1)
    lo = hi - 1
    w = ((dst - s_ext[lo]) / np.maximum(s_ext[hi] - s_ext[lo], 1e-9))[None, :]
    return (1 - w) * x_ext[:, lo] + w * x_ext[:, hi]


@dataclass
class SonarDataset:
    """Readings [N, 16] (float32, metres, Nomad layout); labels (one per row) or None; extra arrays."""

    sonar: torch.Tensor
    labels: list[str] | None
    source: str
    skipped: int = 0
    pose: torch.Tensor | None = None

    def __len__(self) -> int:
        return len(self.sonar)


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


_POSE_NAMES = ("x", "y", "heading")
_LABEL_NAMES = ("label", "class", "output")


def _read_csv(path: Path, ring: RingSpec, skip_bad: bool):
    """Rows of sensor readings; a header row (if any) may name pose columns x, y, heading and a
    label column (label, class or output)."""
    try:
        with path.open(newline="", encoding="utf-8") as fh:
            rows = list(csv.reader(fh))
    except UnicodeDecodeError:
        raise DatasetError(f"{path}: not a text CSV file") from None
    except csv.Error as exc:
        raise DatasetError(f"{path}: not a CSV file ({exc})") from None
    except OSError as exc:
        raise DatasetError(f"{path}: cannot read the file ({exc})") from None
    rows = [(i + 1, r) for i, r in enumerate(rows) if r and any(c.strip() for c in r)]
    if not rows:
        raise DatasetError(f"{path}: no data rows")
    header, header_line = None, 0
    # Row 1 is a header only when none of its cells is a number: a first data row with a bad cell
    # (a typo, a NaN, a stray letter) is still a data row, checked and reported (or skipped) below.
    if not any(_is_number(c) for c in rows[0][1]):
        header, header_line = [c.strip().lower() for c in rows[0][1]], rows[0][0]
        rows = rows[1:]
    if not rows:
        raise DatasetError(f"{path}: a header but no data rows")
    if header is not None:
        ncol, (ref_line, ref) = len(header), rows[0]
    else:  # the column count most rows have (the first such row on a tie), so a bad row 1 is just a bad row
        ncol = Counter(len(r) for _, r in rows).most_common(1)[0][0]
        ref_line, ref = next((i, r) for i, r in rows if len(r) == ncol)
    pose_cols = [header.index(n) for n in _POSE_NAMES if n in header] if header is not None else []
    if ring.label_column == "none":
        label_col = None
    elif ring.label_column != "auto":
        label_col = int(ring.label_column)
    elif header is not None and any(n in header for n in _LABEL_NAMES):
        label_col = next(header.index(n) for n in _LABEL_NAMES if n in header)
    else:
        label_col = ncol - 1 if ncol == ring.count + 1 and not _is_number(ref[-1]) else None
    if label_col is not None and label_col >= ncol:
        raise DatasetError(f"{path}: label column {label_col} (0-based) is beyond the {ncol} columns")
    sensor_cols = [j for j in range(ncol) if j != label_col and j not in pose_cols]
    if len(sensor_cols) != ring.count:
        where = header_line if header is not None else ref_line  # the row that set the columns
        raise DatasetError(f"{path}:{where}: expected {ring.count} sensor columns (the ring's count), "
                           f"found {len(sensor_cols)} of {ncol} columns")
    values, poses, labels, skipped = [], [], [], 0
    for line, row in rows:
        try:
            if len(row) != ncol:
                raise DatasetError(f"{path}:{line}: expected {ncol} columns, found {len(row)}")
            nums = []
            for k, j in enumerate(sensor_cols + pose_cols):
                c = row[j].strip()
                try:
                    v = float(c)
                except ValueError:
                    raise DatasetError(f"{path}:{line}: column {j + 1}: {c!r} is not a number") from None
                if not math.isfinite(v):
                    raise DatasetError(f"{path}:{line}: column {j + 1}: {c} is not a finite number")
                if k < ring.count and v < 0:
                    raise DatasetError(f"{path}:{line}: column {j + 1}: negative range {v}")
                nums.append(v)
        except DatasetError:
            if not skip_bad:
                raise
            skipped += 1
            continue
        values.append(nums[: ring.count])
        poses.append(nums[ring.count:])
        if label_col is not None:
            labels.append(row[label_col].strip())
    if not values:
        raise DatasetError(f"{path}: every row was bad ({skipped} skipped)")
    pose = np.asarray(poses) if len(pose_cols) == 3 else None
    return np.asarray(values), (labels if label_col is not None else None), skipped, pose


def _check_array(path: Path, x: np.ndarray, ring: RingSpec, skip_bad: bool) -> tuple[np.ndarray, np.ndarray]:
    if x.ndim != 2 or x.shape[1] != ring.count:
        raise DatasetError(f"{path}: expected readings of shape [N, {ring.count}], found {list(x.shape)}")
    bad = ~np.isfinite(x).all(axis=1) | (x < 0).any(axis=1)
    if bad.any() and not skip_bad:
        row = int(np.argmax(bad))  # reported counting from 1, as CSV lines are
        raise DatasetError(f"{path}: row {row + 1}: a NaN, infinite or negative reading: {x[row].tolist()}")
    return x[~bad], ~bad


@warnings_unless_it_fails()
def _read_tensors(path: Path, ring: RingSpec, skip_bad: bool):
    try:
        if path.suffix == ".npz":
            with np.load(path, allow_pickle=False) as z:
                data = {k: z[k] for k in z.files}
        else:
            obj = torch.load(path, map_location="cpu", weights_only=True)
            data = obj if isinstance(obj, dict) else {"sonar": obj}
            data = {k: (v.numpy() if isinstance(v, torch.Tensor) else v) for k, v in data.items()}
    except Exception as exc:  # numpy / torch fail in many ways on a damaged file
        raise DatasetError(f"{path}: cannot read the file ({load_fault(exc)})") from None
    key = next((k for k in ("sonar", "readings") if k in data), None)
    if key is None:
        raise DatasetError(f"{path}: no 'sonar' (or 'readings') array; found {', '.join(map(str, data)) or 'nothing'}")
    try:
        x = np.asarray(data[key])
        labels = data.get("labels", data.get("label"))
        labels = None if labels is None else np.asarray(labels).reshape(-1)
        pose = data.get("pose")
        pose = None if pose is None else np.asarray(pose)
    except Exception as exc:  # e.g. a ragged list
        raise DatasetError(f"{path}: not an array ({type(exc).__name__}: {str(exc)[:200]})") from None
    if x.dtype.kind not in "iuf":  # integers or floats; not bool, complex, text, dates or objects
        raise DatasetError(f"{path}: '{key}' is not numeric (dtype {x.dtype})")
    x, keep = _check_array(path, x.astype(np.float64), ring, skip_bad)
    if not keep.any():
        raise DatasetError(f"{path}: every row was bad ({len(keep)} skipped)" if len(keep) else f"{path}: no data rows")
    if labels is not None:
        if len(labels) != len(keep):
            raise DatasetError(f"{path}: {len(labels)} labels for {len(keep)} rows")
        labels = [str(v) for v in labels[keep]]
    if pose is not None:
        if pose.dtype.kind not in "iuf" or pose.shape != (len(keep), 3):
            raise DatasetError(f"{path}: expected 'pose' numbers of shape [{len(keep)}, 3], "
                               f"found {pose.dtype} {list(pose.shape)}")
        pose = pose[keep]
    return x, labels, int((~keep).sum()), pose


def load_sonar_dataset(path: str | Path, ring: RingSpec | str | Path | None = None,
                       skip_bad: bool = False) -> SonarDataset:
    """Read a dataset and map it onto the Nomad ring.

    ``ring``: a :class:`RingSpec`, a ring YAML path, or None for data already in the Nomad layout
    (16 columns, metres). Bad rows (column count, non-numbers, NaN, negative) raise
    :class:`DatasetError` naming file and line (CSV: ``FILE:LINE``; ``.npz`` / ``.pt``: ``row N``,
    both counted from 1), unless ``skip_bad``: then they are dropped and counted in ``skipped``.
    A CSV file's first row is a header only when none of its cells is a number; otherwise it is
    data and checked like every other row.
    """
    path = Path(path)
    if ring is None:
        ring = NOMAD_RING
    elif not isinstance(ring, RingSpec):
        ring = load_ring(ring)
    if not path.exists():
        raise DatasetError(f"{path}: file not found")
    pose = None
    if path.suffix in (".npz", ".pt", ".pth"):
        x, labels, skipped, pose = _read_tensors(path, ring, skip_bad)
    else:
        x, labels, skipped, pose = _read_csv(path, ring, skip_bad)
    sonar = torch.as_tensor(map_ring(x, ring), dtype=torch.float32)
    return SonarDataset(sonar=sonar, labels=labels, source=str(path), skipped=skipped,
                        pose=None if pose is None else torch.as_tensor(pose, dtype=torch.float32))


def check_dataset_path(path: str | Path) -> Path:
    """``path`` if its suffix names a format a dataset is written in (``.npz`` or ``.csv``), else a :class:`DatasetError`."""
    path = Path(path)
    if path.suffix not in (".npz", ".csv"):
        raise DatasetError(f"{path}: a sonar dataset is written as .npz or .csv (by the suffix); "
                           f"found the suffix {path.suffix or 'none'!r}")
    return path


def save_sonar_dataset(path: str | Path, sonar: np.ndarray, pose: np.ndarray | None = None) -> Path:
    """Write readings [N, 16] (and poses [N, 3]) as ``.npz`` or, by suffix, CSV with a header; any
    other suffix is a :class:`DatasetError` (see :func:`check_dataset_path`)."""
    path = check_dataset_path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix == ".csv":
        with path.open("w", newline="") as fh:
            w = csv.writer(fh)
            cols = [f"sonar{i}" for i in range(sonar.shape[1])] + (list(_POSE_NAMES) if pose is not None else [])
            w.writerow(cols)
            for i in range(len(sonar)):
                row = [f"{v:.4f}" for v in sonar[i]] + ([f"{v:.4f}" for v in pose[i]] if pose is not None else [])
                w.writerow(row)
    else:
        arrays = {"sonar": np.asarray(sonar, dtype=np.float32)}
        if pose is not None:
            arrays["pose"] = np.asarray(pose, dtype=np.float32)
        np.savez_compressed(path, **arrays)
    return path

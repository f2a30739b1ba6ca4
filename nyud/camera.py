"""Camera parameters of the Kinect rig: intrinsics, distortion, depth-to-RGB extrinsics.

The default, :meth:`CameraParams.nyu_v2`, is the published NYU Depth V2 calibration from the
toolbox's ``camera_params.m`` (nyu-formats.md section 2), reproduced literally, including its
quirks: the rotation is ``inv(-M_rows)`` (det -1, approximately -I), and the translation is
applied as ``[t_x, t_z, t_y]`` (y and z swapped) in ``P_rgb = R @ P_depth + T``.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from nyud.errors import InputFormatError


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics with OpenCV's distortion model ``(k1, k2, p1, p2, k3)``.

    Pixel coordinates are 0-based (OpenCV); note the NYU toolbox back-projects depth with
    1-based coordinates (see :mod:`nyud.capture.registration`).
    """

    fx: float
    fy: float
    cx: float
    cy: float
    k1: float = 0.0
    k2: float = 0.0
    p1: float = 0.0
    p2: float = 0.0
    k3: float = 0.0
    width: int = 640
    height: int = 480

    @property
    def matrix(self) -> np.ndarray:
        """The 3x3 camera matrix ``K``."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def distortion(self) -> np.ndarray:
        """Distortion coefficients in OpenCV order ``(k1, k2, p1, p2, k3)``."""
        return np.array([self.k1, self.k2, self.p1, self.p2, self.k3])


def _nyu_v2_rotation() -> np.ndarray:
    listed = np.array([
        9.9997798940829263e-01, 5.0518419386157446e-03, 4.3011152014118693e-03,
        -5.0359919480810989e-03, 9.9998051861143999e-01, -3.6879781309514218e-03,
        -4.3196624923060242e-03, 3.6662365748484798e-03, 9.9998394948385538e-01,
    ])
    # MATLAB: R = -[...]; R = reshape(R, [3 3]) (column-major); R = inv(R')
    m = (-listed).reshape(3, 3, order="F")
    return np.linalg.inv(m.T)


@dataclass(frozen=True)
class CameraParams:
    """Everything needed to turn raw Kinect frames into registered metric RGB-D.

    Attributes
    ----------
    rgb, depth
        Intrinsics of the RGB camera and of the depth (IR) camera.
    rotation, translation
        Depth-camera to RGB-camera transform, applied as ``P_rgb = rotation @ P_depth + translation``.
        For the NYU default ``translation`` is already in the toolbox's ``[t_x, t_z, t_y]`` order.
    depth_param1, depth_param2
        Raw-to-metres constants: ``metres = depth_param1 / (depth_param2 - raw)`` (section 3).
    max_depth
        Depths beyond this are clipped to it (10 m in the toolbox).
    """

    rgb: Intrinsics
    depth: Intrinsics
    rotation: np.ndarray = field(default_factory=lambda: np.eye(3))
    translation: np.ndarray = field(default_factory=lambda: np.zeros(3))
    depth_param1: float = 351.3
    depth_param2: float = 1092.5
    max_depth: float = 10.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "rotation", np.asarray(self.rotation, dtype=np.float64).reshape(3, 3))
        object.__setattr__(self, "translation", np.asarray(self.translation, dtype=np.float64).reshape(3))

    @classmethod
    def nyu_v2(cls) -> CameraParams:
        """The published NYU Depth V2 calibration (toolbox ``camera_params.m``)."""
        rgb = Intrinsics(
            fx=5.1885790117450188e02, fy=5.1946961112127485e02,
            cx=3.2558244941119034e02, cy=2.5373616633400465e02,
            k1=2.0796615318809061e-01, k2=-5.8613825163911781e-01,
            p1=7.2231363135888329e-04, p2=1.0479627195765181e-03, k3=4.9856986684705107e-01,
        )
        depth = Intrinsics(
            fx=5.8262448167737955e02, fy=5.8269103270988637e02,
            cx=3.1304475870804731e02, cy=2.3844389626620386e02,
            k1=-9.9897236553084481e-02, k2=3.9065324602765344e-01,
            p1=1.9290592870229277e-03, p2=-1.9422022475975055e-03, k3=-5.1031725053400578e-01,
        )
        t_x, t_y, t_z = 2.5031875059141302e-02, 6.6238747008330102e-04, -2.9342312935846411e-04
        return cls(rgb=rgb, depth=depth, rotation=_nyu_v2_rotation(),
                   translation=np.array([t_x, t_z, t_y]))

    def raw_to_metres(self, raw: np.ndarray) -> np.ndarray:
        """Raw Kinect depth to metres, NaN where invalid.

        ``d = depth_param1 / (depth_param2 - raw)``, clipped to ``max_depth`` as the toolbox's
        ``depth_rel2depth_abs`` does; values <= 0 (raw 2047, raw > 1092.5) become NaN.
        """
        with np.errstate(divide="ignore"):
            metres = self.depth_param1 / (self.depth_param2 - raw.astype(np.float64))
        metres = np.minimum(metres, self.max_depth)
        metres[~(metres > 0)] = np.nan
        return metres.astype(np.float32)

    # -- serialisation -------------------------------------------------------------------------
    def to_dict(self) -> dict:
        return {
            "rgb": asdict(self.rgb),
            "depth": asdict(self.depth),
            "rotation": self.rotation.tolist(),
            "translation": self.translation.tolist(),
            "depth_param1": self.depth_param1,
            "depth_param2": self.depth_param2,
            "max_depth": self.max_depth,
        }

    @classmethod
    def from_dict(cls, data: dict, *, path: str | Path | None = None) -> CameraParams:
        try:
            return cls(
                rgb=Intrinsics(**data["rgb"]),
                depth=Intrinsics(**data["depth"]),
                rotation=np.array(data["rotation"], dtype=np.float64),
                translation=np.array(data["translation"], dtype=np.float64),
                depth_param1=float(data.get("depth_param1", 351.3)),
                depth_param2=float(data.get("depth_param2", 1092.5)),
                max_depth=float(data.get("max_depth", 10.0)),
            )
        except KeyError as exc:
            raise InputFormatError("camera parameters lack a field", path=path, field=str(exc.args[0])) from None
        except (TypeError, ValueError) as exc:
            raise InputFormatError(f"camera parameters are malformed: {exc}", path=path) from None

    def save(self, path: str | Path) -> None:
        from nyud.io import atomic_write_text

        atomic_write_text(path, json.dumps(self.to_dict(), indent=2) + "\n")

    @classmethod
    def load(cls, path: str | Path) -> CameraParams:
        try:
            data = json.loads(Path(path).read_text())
        except FileNotFoundError:
            raise InputFormatError("camera-parameters file not found", path=path) from None
        except json.JSONDecodeError as exc:
            raise InputFormatError(f"not valid JSON ({exc.msg} at line {exc.lineno})", path=path) from None
        except RecursionError:
            raise InputFormatError("not valid JSON (nested too deeply)", path=path) from None
        return cls.from_dict(data, path=path)

"""The robot: Table I of the paper as a typed, read-only model.

Link indices follow the paper (0-based in arrays): 0 stance shank, 1 stance
thigh, 2 torso, 3 swing thigh, 4 swing shank. Angles are absolute, measured
from the vertical, positive when the link's upper end is ahead of (+x) its lower
end: the unit vector from a link's lower joint to its upper joint is
``e(theta) = (sin theta, cos theta)`` in the step frame (x forward, y up).
Lower joints: shank -> tip, thigh -> knee, torso -> hip.
"""

from dataclasses import dataclass
import math
from pathlib import Path
from typing import Optional, Union

import numpy as np
import yaml

from biped_gait.arrays import readonly
from biped_gait.exceptions import RobotModelError
from biped_gait.resources import config_path, share_dir

LINK_NAMES = ('stance_shank', 'stance_thigh', 'torso', 'swing_thigh', 'swing_shank')

#: Lateral distance of each hip from the body's mid-plane [m] when a robot file gives none
#: (not from the paper: its model is planar).
DEFAULT_HIP_HALF_WIDTH = 0.09


@dataclass(frozen=True)
class RobotModel:
    """Masses, inertias and geometry of the five links.

    Attributes:
        name: robot name.
        gravity: gravitational acceleration [m/s^2].
        mass: link masses [kg], shape (5,).
        inertia: moments of inertia about each link CoM [kg m^2], shape (5,).
        length: link lengths [m], shape (5,).
        com: CoM distance from the link's lower joint [m], shape (5,).
        hip_half_width: lateral distance of each hip from the mid-plane [m] (> 0; the
            hips of the URDF and the MuJoCo model sit at y = +/-hip_half_width, and
            the lateral ZMP of the two tips' normal forces uses it). Not part of the
            planar dynamics.
    """

    name: str
    gravity: float
    mass: np.ndarray
    inertia: np.ndarray
    length: np.ndarray
    com: np.ndarray
    hip_half_width: float = DEFAULT_HIP_HALF_WIDTH

    def __post_init__(self) -> None:
        for field in ('mass', 'inertia', 'length', 'com'):
            value = readonly(getattr(self, field), float)
            if value.shape != (5,):
                raise RobotModelError(field, f'{value.shape=} but 5 links')
            if not np.all(np.isfinite(value)):
                raise RobotModelError(field, 'must be finite')
            object.__setattr__(self, field, value)
        if not (np.all(self.mass > 0) and np.all(self.inertia >= 0) and np.all(self.length > 0)):
            raise RobotModelError('mass/inertia/length', 'must be positive')
        if np.any(self.com < 0) or np.any(self.com > self.length):
            raise RobotModelError('com', 'must lie on the link (0 <= com <= length)')
        if not self.gravity > 0:
            raise RobotModelError('gravity', 'must be positive')
        object.__setattr__(self, 'hip_half_width', float(self.hip_half_width))
        if not (math.isfinite(self.hip_half_width) and self.hip_half_width > 0):
            raise RobotModelError('hip_half_width',
                                  f'must be finite and > 0 m, got {self.hip_half_width}')

    # -- geometry -------------------------------------------------------------
    @property
    def shank(self) -> float:
        """Shank length l1 = l5 [m]."""
        return float(self.length[0])

    @property
    def thigh(self) -> float:
        """Thigh length l2 = l4 [m]."""
        return float(self.length[1])

    @property
    def leg_reach(self) -> float:
        """Largest hip-to-tip distance l1 + l2 [m]."""
        return self.shank + self.thigh

    @property
    def leg_min_reach(self) -> float:
        """Smallest hip-to-tip distance |l1 - l2| [m]."""
        return abs(self.shank - self.thigh)

    @property
    def total_mass(self) -> float:
        """Sum of the link masses [kg]."""
        return float(self.mass.sum())

    def com_coefficients(self) -> np.ndarray:
        """Matrix K (5x5): CoM of link i = sum_j K[i, j] e(theta_j), stance tip at 0."""
        ln, d = self.length, self.com
        k = np.zeros((5, 5))
        k[0, 0] = d[0]
        k[1, :2] = ln[0], d[1]
        k[2, :3] = ln[0], ln[1], d[2]
        k[3, :2] = ln[0], ln[1]
        k[3, 3] = -(ln[3] - d[3])
        k[4, :2] = ln[0], ln[1]
        k[4, 3] = -ln[3]
        k[4, 4] = -(ln[4] - d[4])
        return k

    def tip_coefficients(self) -> np.ndarray:
        """Vector k (5,): swing tip = sum_j k[j] e(theta_j), stance tip at 0."""
        ln = self.length
        return np.array([ln[0], ln[1], 0.0, -ln[3], -ln[4]])

    # -- loading --------------------------------------------------------------
    @classmethod
    def from_yaml(cls, path: Union[str, Path, None] = None) -> 'RobotModel':
        """Load a robot file (``config/robot.yaml`` layout) with a safe loader.

        Raises:
            RobotModelError: a missing or malformed field.
        """
        path = Path(path) if path is not None else config_path('robot.yaml')
        with open(path, encoding='utf-8') as stream:
            data = yaml.safe_load(stream)
        try:
            parts = [data['shank'], data['thigh'], data['torso'], data['thigh'], data['shank']]
            return cls(name=str(data.get('name', path.stem)), gravity=float(data['gravity']),
                       mass=[p['mass'] for p in parts], inertia=[p['inertia'] for p in parts],
                       length=[p['length'] for p in parts], com=[p['com'] for p in parts],
                       hip_half_width=float(data.get('hip_half_width', DEFAULT_HIP_HALF_WIDTH)))
        except (KeyError, TypeError, ValueError) as err:
            raise RobotModelError(str(err), 'missing or malformed', str(path)) from err


def robot_path(robot: Optional[str] = None) -> Path:
    """Resolve a robot name or path to its YAML file.

    None or 'paper' -> config/robot.yaml; another name -> config/robots/<name>.yaml;
    else an existing file path.
    """
    if robot is None or robot in ('', 'paper', 'paper_five_link'):
        return config_path('robot.yaml')
    candidate = share_dir() / 'config' / 'robots' / f'{robot}.yaml'
    if candidate.is_file():
        return candidate
    if Path(robot).is_file():
        return Path(robot)
    raise RobotModelError('robot', f'no robot named {robot!r} (looked for {candidate})')


#: Robot presets shipped in config/: name -> (robot YAML, URDF file name).
ROBOT_URDFS = {'paper_five_link': 'biped.urdf', 'rabbit': 'rabbit.urdf'}


def urdf_file(robot: RobotModel) -> Path:
    """The checked-in URDF of a preset robot (urdf/biped.urdf for the paper's)."""
    return share_dir() / 'urdf' / ROBOT_URDFS.get(robot.name, f'{robot.name}.urdf')


def load_robot(robot: Optional[str] = None) -> RobotModel:
    """Load a robot by name or path (see :func:`robot_path`)."""
    return RobotModel.from_yaml(robot_path(robot))

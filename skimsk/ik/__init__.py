"""Inverse kinematics: marker tracking on Pinocchio models, frame by frame or whole-trial smooth.

Per-frame weighted least squares with joint limits (Lu & O'Connor 1999, the method of OpenSim's
InverseKinematicsTool) solved by bounded Levenberg-Marquardt (Marquardt 1963; Bertsekas 1982)
on vectorized Pinocchio marker Jacobians, or on the same terms compiled to C where a C compiler
is available (``native``); an optional whole-trial smooth IK adds an acceleration penalty
(Gauss-Newton on the banded normal equations) for noisy video keypoints.

    from . import solve_ik, IKSettings
    result = solve_ik(model, trajectory, IKSettings(marker_weights={"RASI": 10.0}))

CLI: ``skimsk ik SETUP.toml`` (see ik/*.toml).
"""
from .checks import IKWarning
from .solver import IKResult, IKSettings, solve_ik
from .smooth import SmoothSettings, solve_ik_smooth

__all__ = ["solve_ik", "solve_ik_smooth", "IKSettings", "SmoothSettings", "IKResult", "IKWarning"]

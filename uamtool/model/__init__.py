"""The UAM model: vehicle description (TOML, with its arm from a DH table, a URDF or an MJCF file) and
arm kinematics on Pinocchio."""

from uamtool.model.description import (ArmDescription, LinkDescription, VehicleDescription, Visual,
                                       load_description)
from uamtool.model.kinematics import ArmCog, ArmKinematics, UamModel, UamState

__all__ = ["ArmCog", "ArmDescription", "ArmKinematics", "LinkDescription", "UamModel", "UamState",
           "VehicleDescription", "Visual", "load_description"]

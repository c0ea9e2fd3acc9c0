"""The UAM model: vehicle description (TOML) and arm kinematics on Pinocchio."""

from uamtool.model.description import VehicleDescription, load_description
from uamtool.model.kinematics import ArmCog, ArmKinematics, UamModel, UamState

__all__ = ["ArmCog", "ArmKinematics", "UamModel", "UamState", "VehicleDescription", "load_description"]

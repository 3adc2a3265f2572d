"""The simulated vehicle: rigid body, motors and sensors, for a batch of vehicles."""

from vsqp_link.plant.rigid_body import (
    ActuatorModel,
    Plant,
    PlantConfig,
    PlantState,
    Truth,
)
from vsqp_link.plant.sensors import Imu, ImuConfig

__all__ = [
    "ActuatorModel",
    "Imu",
    "ImuConfig",
    "Plant",
    "PlantConfig",
    "PlantState",
    "Truth",
]

"""Robot backends behind one protocol: the simulator, ROS 1 and ROS 2."""

from robot.backends.base import GpsReading, Intervention, Observation, RobotBackend

__all__ = ["GpsReading", "Intervention", "Observation", "RobotBackend"]

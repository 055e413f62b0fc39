"""The explorer loop and the robot backends (MuJoCo simulator, ROS)."""

"""Datasets: teleoperated demonstrations (LeRobot-like Parquet layout) and their collection."""

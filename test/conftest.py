"""Shared test set-up: every ROS test runs on localhost discovery only."""
import os

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

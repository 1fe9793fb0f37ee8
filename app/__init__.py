"""MotionScribe: crowd-sourced sentences for human motion, and a learner that describes motion."""

__version__ = "0.1.0"

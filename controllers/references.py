"""Old home of the reference trajectories, kept importable because callers name it
(testbench/running/run.py); the code lives in :mod:`controllers.common.references`."""

from controllers.common.references import *  # noqa: F403

__all__ = [  # noqa: F405 (the names come from the star import)
    "REFERENCES", "TWO_PI", "Lemniscate", "Sinusoid", "TrajectoryReference", "reference",
]

"""ctc-gym: computed-torque control of under-actuated systems in natural coordinates."""

__version__ = "0.1.0"

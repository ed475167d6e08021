"""The follower laws' gains as data: the thesis' v3 PID and the default ``ffpid`` law's designed gains.

The core reads its gains from here; :mod:`swarm_follow.design` (python-control, an offline tool) derives
:data:`DEFAULT_GAINS` from the loop model and a test checks that the design still gives these numbers, so a
follower node never loads a loop-design toolbox (or the plotting library it pulls in) for five constants.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class AxisGains:
    """PID gains of one axis: ``u = kp·e + ki∫e + kd·ė`` (1/s, 1/s², dimensionless)."""

    kp: float
    ki: float
    kd: float


@dataclass(frozen=True)
class FfpidGains:
    """Gains of the ``ffpid`` law: horizontal (N and E) and vertical (D) axes, and the lag inversion."""

    ne: AxisGains
    d: AxisGains
    accel_ff_h_s: float
    accel_ff_v_s: float
    lead_s: float = 0.0
    """Feed-forward lead (``design.shaping_lead_s``): ``v_ff = v_slot + (accel_ff + lead)·a_slot``."""


THESIS_GAINS_NE = AxisGains(kp=0.2, ki=0.0, kd=0.29)
"""The thesis' v3 gains, north and east."""
THESIS_GAINS_D = AxisGains(kp=0.15, ki=0.0, kd=0.15)
"""The thesis' v3 gains, down."""

DEFAULT_GAINS = FfpidGains(
    ne=AxisGains(kp=1.001493, ki=0.09438845, kd=0.2722008),
    d=AxisGains(kp=0.9845853, ki=0.09279498, kd=0.1778232),
    accel_ff_h_s=0.42,
    accel_ff_v_s=0.33,
    lead_s=0.52,
)
"""``design.design_default_gains()`` for the default loop models (crossover 0.15 Hz, 60° phase margin),
written out (tests/tune/test_design.py checks they agree)."""

__all__ = ["DEFAULT_GAINS", "THESIS_GAINS_D", "THESIS_GAINS_NE", "AxisGains", "FfpidGains"]

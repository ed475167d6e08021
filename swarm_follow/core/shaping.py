"""ArduPilot's shaping primitives (``AP_Math/control.cpp``): the simulator's copter model and FOLLOW mode, and
the formation frame's turn governor.

``sqrt_controller(e, p, L)`` is linear (``p·e``) for ``|e| ≤ L/p²`` and ``sqrt(2L(|e| − L/2p²))`` beyond: a
proportional approach that becomes a constant-deceleration one far from the target, and never steps past
the error within one ``dt_s``. The 2-D form applies it to the error vector's length.
"""

from __future__ import annotations

import math


def sqrt_controller(error: float, p: float, second_ord_lim: float, dt_s: float) -> float:
    """ArduPilot's ``sqrt_controller``: linear near zero, square-root (constant-deceleration) beyond."""
    if second_ord_lim <= 0.0:
        rate = error * p
    elif p == 0.0:
        rate = math.copysign(math.sqrt(2.0 * second_ord_lim * abs(error)), error)
    else:
        linear_dist = second_ord_lim / (p * p)
        if error > linear_dist:
            rate = math.sqrt(2.0 * second_ord_lim * (error - linear_dist / 2.0))
        elif error < -linear_dist:
            rate = -math.sqrt(2.0 * second_ord_lim * (-error - linear_dist / 2.0))
        else:
            rate = error * p
    if dt_s > 0.0:
        lim = abs(error) / dt_s
        rate = max(-lim, min(lim, rate))
    return rate


def saturating_error(rate: float, p: float, second_ord_lim: float) -> float:
    """The smallest error for which :func:`sqrt_controller` (without its ``dt_s`` clamp) asks for ``rate``
    (≥ 0): its inverse on the positive side."""
    if rate <= 0.0:
        return 0.0
    if second_ord_lim <= 0.0:
        return rate / p if p > 0.0 else math.inf
    if p == 0.0:
        return rate * rate / (2.0 * second_ord_lim)
    linear_dist = second_ord_lim / (p * p)
    if rate <= p * linear_dist:
        return rate / p
    return rate * rate / (2.0 * second_ord_lim) + linear_dist / 2.0


def sqrt_controller_2d(err_n: float, err_e: float, p: float, lim: float, dt_s: float) -> tuple[float, float]:
    """:func:`sqrt_controller` on the length of the horizontal error vector, along its direction."""
    length = math.hypot(err_n, err_e)
    if length <= 0.0:
        return 0.0, 0.0
    c = sqrt_controller(length, p, lim, dt_s) / length
    return err_n * c, err_e * c


__all__ = ["saturating_error", "sqrt_controller", "sqrt_controller_2d"]

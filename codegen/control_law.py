"""The closed-form continuous predictive law of the paper (eq. 10-12, 21-22), as SX expressions.

Each function builds one equation from SX (or float) arguments, so the same code serves the
symbolic Functions that are generated to C and the numeric checks in the tests.
"""

from __future__ import annotations

import casadi as ca

#: |u_unc| below this [N m] counts as zero in eq. 22, where kappa = u_cons / u_unc is 0/0.
KAPPA_ZERO_TORQUE = 1e-9


def unconstrained_torque(error, velocity_error, eta, ref_accel, prediction_time, b):
    """u_unc of eq. 12 (eq. 10 with kappa = 1).

    u = -(2 / (b h^2)) [e + h (x2 - x1d') + h^2/2 (eta - x1d'')]

    error = x1 - x1d [rad], velocity_error = x2 - x1d' [rad/s], eta and ref_accel [rad/s^2],
    prediction_time h [s], b the input gain [1/(kg m^2)].
    """
    h = prediction_time
    return -(2.0 / (b * h**2)) * (error + h * velocity_error + 0.5 * h**2 * (eta - ref_accel))


def weight_reduction_factor(control_weight, prediction_time, b):
    """kappa of eq. 11: 1 / (1 + 4 w / (h^4 b^2)), in (0, 1] for w >= 0."""
    return 1.0 / (1.0 + 4.0 * control_weight / (prediction_time**4 * b**2))


def weighted_torque(error, velocity_error, eta, ref_accel, prediction_time, b, control_weight):
    """u of eq. 10: the minimiser of J with weight w on u^2 (no bound)."""
    kappa_w = weight_reduction_factor(control_weight, prediction_time, b)
    return kappa_w * unconstrained_torque(error, velocity_error, eta, ref_accel, prediction_time, b)


def constrained_torque(u_unc, u_min, u_max):
    """u_cons of eq. 21: the KKT solution for one affine input is the clamp of u_unc."""
    return ca.fmin(ca.fmax(u_unc, u_min), u_max)


def reduction_factor(u_cons, u_unc, kappa_when_zero=1.0, names=None):
    """kappa of eq. 22: u_cons / u_unc, 1 (or the weight's kappa) where u_unc is zero.

    names: a codegen.sx_ops.Names that marks the intermediate quantities for the generated C
    (u_unc_magnitude, u_unc_nonzero, u_unc_safe, kappa_ratio); the expression is the same without it."""
    mark = names if names is not None else (lambda name, value, first=False: value)
    nonzero = mark("u_unc_nonzero", mark("u_unc_magnitude", ca.fabs(u_unc)) > KAPPA_ZERO_TORQUE)
    safe = mark("u_unc_safe", ca.if_else(nonzero, u_unc, 1.0))
    return ca.if_else(ca.fabs(u_unc) > KAPPA_ZERO_TORQUE, mark("kappa_ratio", u_cons / safe), kappa_when_zero)

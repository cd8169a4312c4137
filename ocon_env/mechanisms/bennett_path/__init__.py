"""Bennett's path kernel: the closed-form coupler curve that :mod:`ocon_env.path`'s fast scorer reads.

``mechanisms.get("bennett").path_kernel`` is this package (:attr:`Mechanism.path_kernel`): every
Bennett formula of path synthesis lives here or in :mod:`ocon_env.mechanisms.bennett`, and the scorer's
algorithm (the dense search, the vertex of the interpolant, the ordered dynamic program, the Newton loop
and its stopping rule, the sample check, the world transform and the Jacobian's assembly) stays in
:mod:`ocon_env.path`, which reads the family only through the mechanism and this kernel.

What a kernel supplies (numpy, batched over designs, each with a scalar ``_one`` twin that makes the same
operations in the same order, for the one-design hot path):

    SHAPE_ROWS, N_CURVE, CURVE_OUT    names of the per-design constants (the first N_CURVE: what a curve
                                      point and a Newton step read) and of the curve rows
    shape(a12, alpha12, q) -> Rows    the per-design constants (shape_one: a tuple)
    curve(theta, c, trig) -> (12, ...)  the base-frame curve point p = Rz(theta1) m and its intermediates
                                      (point_one)
    newton_sums(theta, c)             (r.p', p'.p' + r.p'', p'.p') toward waypoints y (newton_sums_one)
    sample_setup, sample_block, sample_bound   the dense search's sample matrices and their round-off
                                      bound (sample_matrix_one, sample_bound_one)
    jacobian_local(shape, n, pts)     the shape, scale, point and theta1 columns in the rotating frame
                                      (jacobian_constants_one, columns_one: in the base frame)
    excess, all_feasible, excess_one  the graded infeasibility of shapes (0 exactly on feasible ones)
    FEASIBLE_SHAPE                    a shape evaluated in place of an infeasible one
    SYMMETRY_POSES                    the symmetry group's generators on a placed design, by the names of
                                      the mechanism's :class:`Symmetry` elements
    torch_twist, torch_coupler        the torch twin (differentiable in every design number)

A family without a kernel (``path_kernel`` None) would be traced through its link frames
(:meth:`Mechanism.trace`).
"""

from .curve import CURVE_OUT, N_CURVE, SHAPE_ROWS, curve, newton_sums, newton_sums_one, point_one, shape, shape_one
from .design import (
    EXCESS_CAP,
    FEASIBLE_SHAPE,
    OUT_OF_DOMAIN,
    SYMMETRY_POSES,
    all_feasible,
    axes_flipped_pose,
    excess,
    excess_one,
    reversed_pose,
    torch_coupler,
    torch_twist,
)
from .jacobian import COS_MIN, JAC_ROWS, columns_one, jacobian_constants_one, jacobian_local, jacobian_rows
from .samples import sample_block, sample_bound, sample_bound_one, sample_matrix_one, sample_setup, sample_tables

__all__ = [
    "COS_MIN",
    "CURVE_OUT",
    "EXCESS_CAP",
    "FEASIBLE_SHAPE",
    "JAC_ROWS",
    "N_CURVE",
    "OUT_OF_DOMAIN",
    "SHAPE_ROWS",
    "SYMMETRY_POSES",
    "all_feasible",
    "axes_flipped_pose",
    "columns_one",
    "curve",
    "excess",
    "excess_one",
    "jacobian_constants_one",
    "jacobian_local",
    "jacobian_rows",
    "newton_sums",
    "newton_sums_one",
    "point_one",
    "reversed_pose",
    "sample_block",
    "sample_bound",
    "sample_bound_one",
    "sample_matrix_one",
    "sample_setup",
    "sample_tables",
    "shape",
    "shape_one",
    "torch_coupler",
    "torch_twist",
]

# the Gate-1-safe coordinates path synthesis's LM and searches work in (``agents.path_coordinates``)
from . import coordinates as coordinates  # noqa: E402

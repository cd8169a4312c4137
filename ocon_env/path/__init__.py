"""Path synthesis (DESIGN.md section 8): a Bennett coupler point in the world, and the one scorer.

A :class:`Design` is 12 numbers: the shape (a12 in (0, 1), alpha12; a12 + a23 = 1), a scale s > 0,
a point q fixed in the coupler frame and the base pose (R, t); its traced point is
w(theta1) = s R p(theta1; a12, alpha12, q) + t. Its flat form (what optimizers and :func:`fit` take)
is x = [a12, alpha12, log s, q0, q1, q2, r0, r1, r2, t0, t1, t2] with r the rotation vector of R.
:func:`fit` scores designs against waypoints (the relative RMS distance to the nearest curve points);
:func:`canonicalize` puts a waypoint set in the frame amortized models see.

The modules, each importing only those listed before it:

    constants   public constants (INFEASIBLE_FIT, N_SAMPLES, NEWTON_STEPS, TIMINGS, FRAMES)
    kernel      the family, read through the Mechanism interface: MECHANISM (the Bennett member) and
                KERNEL, its path kernel (ocon_env.mechanisms.bennett_path), where every formula of the
                linkage lives (curve constants, curve points, their theta and shape derivatives, the
                scalar twins, the graded Gate-1 excess, the symmetry group on poses)
    rotations   rotation vectors and matrices, batched and scalar
    design      Design, as_vectors, equivalent_designs, feasibility
    canonical   Canonical, canonicalize
    curve       the base-frame curve (the kernel's closed form under the scorer's names; base_positions)
    samples     the dense search on a grid of theta1 (and the ordered-timing dynamic program)
    nearest     the nearest point: the dense start, then Newton on theta1 (free, ordered, timed)
    jacobian    the analytic Jacobian of the residuals (the kernel's columns, taken into the world)
    scalar      the scorer of one design in scalar arithmetic
    scorer      fit, fit_one, PathFit, waypoint_radius (batched, or design by design in scalar)

Every public name lives here; import from ``ocon_env.path``, not from its modules.
"""

# The redundant aliases (``_name as _name``) re-export private names that other modules still read
# from ``ocon_env.path``, until their owners move to public ones: ocon_env/path_env.py: _canonicalize,
# _rotvec_one; tests/test_path.py: _rotvec_one, _ordered_indices (and it patches scorer._SCALAR_SIZE);
# benchmarks/bench_path.py (timing the Jacobian alone): _shape, _curve, _Rows, _SHAPE_ROWS, _N_CURVE,
# _rotations, _jacobian.
from .canonical import Canonical, canonicalize
from .canonical import _canonicalize as _canonicalize
from .constants import FRAMES, INFEASIBLE_FIT, N_SAMPLES, NEWTON_STEPS, TIMINGS
from .curve import _N_CURVE as _N_CURVE
from .curve import _SHAPE_ROWS as _SHAPE_ROWS
from .curve import _curve as _curve
from .curve import _Rows as _Rows
from .curve import _shape as _shape
from .curve import base_positions
from .design import SCHEMA, SCHEMA_VERSION, Design, as_vectors, equivalent_designs, feasibility
from .jacobian import _jacobian as _jacobian
from .rotations import _rotations as _rotations
from .rotations import _rotvec_one as _rotvec_one
from .rotations import quaternion_rotation_vector, rotation_matrix, rotation_vector
from .samples import _ordered_indices as _ordered_indices
from .scorer import PathFit, fit, fit_one, waypoint_radius

__all__ = [
    "FRAMES",
    "INFEASIBLE_FIT",
    "N_SAMPLES",
    "NEWTON_STEPS",
    "SCHEMA",
    "SCHEMA_VERSION",
    "TIMINGS",
    "Canonical",
    "Design",
    "PathFit",
    "as_vectors",
    "base_positions",
    "canonicalize",
    "equivalent_designs",
    "feasibility",
    "fit",
    "fit_one",
    "quaternion_rotation_vector",
    "rotation_matrix",
    "rotation_vector",
    "waypoint_radius",
]
